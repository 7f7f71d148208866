"""Stage1 / Stage1RNN: variants, gradients, determinism, causality, a tiny overfit."""

from __future__ import annotations

import pytest
import torch
from jaxtyping import TypeCheckError

from egopose.models import (
    VARIANTS,
    ModelConfig,
    Stage1,
    Stage1Output,
    Stage1RNN,
    build_stage1,
)

CPU = ModelConfig.preset("cpu")
# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong shape is caught at the
# call (TypeCheckError, naming the parameter) before the network's own ValueError.
REJECTED = (ValueError, TypeCheckError)


def _inputs(cfg: ModelConfig, b: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mhi = 0.3 * torch.randn(b, cfg.mhi_rows, cfg.mhi_window, generator=g)
    s = cfg.mask_size
    shape = (torch.rand(b, cfg.shape_input_channels, s, s, generator=g) > 0.7).float()
    return mhi, shape


@pytest.mark.parametrize("variant", [v for v in VARIANTS if v != "stage1_rnn"])
def test_stage1_variants(variant: str) -> None:
    cfg = ModelConfig.preset("cpu", variant=variant)
    net = Stage1(cfg).eval()
    mhi, shape = _inputs(cfg, 3)
    out = net(None if variant == "shape_only" else mhi, None if variant == "motion_only" else shape)
    assert isinstance(out, Stage1Output)
    assert out.keypoints.shape == (3, 17, 3)
    assert out.f.shape == out.u.shape == (3, 3)
    if variant == "shape_only":
        assert out.motion_feature is None
        assert net.features.out_dim == 16
    else:
        assert out.motion_feature is not None and out.motion_feature.shape == (3, 512)
        assert net.features.out_dim == (512 if variant == "motion_only" else 528)
    # A branch the variant drops has no parameters and ignores its input.
    if variant == "motion_only":
        assert net.features.shape_net is None
        torch.testing.assert_close(net(mhi, shape).keypoints, out.keypoints)


def test_missing_input_is_named() -> None:
    net = Stage1(CPU)
    mhi, _ = _inputs(CPU, 2)
    with pytest.raises(ValueError, match="shape_input"):
        net(mhi, None)
    with pytest.raises(ValueError, match="Stage1RNN"):
        Stage1(ModelConfig.preset("cpu", variant="stage1_rnn"))


@pytest.mark.parametrize("variant", ["full", "motion_only", "shape_only", "hand_map"])
def test_gradients_reach_every_parameter(variant: str) -> None:
    cfg = ModelConfig.preset("cpu", variant=variant)
    torch.manual_seed(0)
    net = Stage1(cfg).train()
    out = net(*_inputs(cfg, 4))
    loss = out.keypoints.abs().sum() + out.f.abs().sum() + out.u.abs().sum()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert float(p.grad.abs().max()) > 0.0, name


def test_construction_is_deterministic_given_the_seed() -> None:
    mhi, shape = _inputs(CPU, 2)

    def run(seed: int) -> torch.Tensor:
        torch.manual_seed(seed)
        with torch.no_grad():
            return Stage1(CPU).eval()(mhi, shape).keypoints

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_stage1_overfits_eight_samples() -> None:
    torch.manual_seed(0)
    net = Stage1(CPU).train()
    mhi, shape = _inputs(CPU, 8, seed=1)
    g = torch.Generator().manual_seed(2)
    kp = 0.4 * torch.randn(8, 17, 3, generator=g)
    f = torch.nn.functional.normalize(torch.randn(8, 3, generator=g), dim=1)
    u = torch.nn.functional.normalize(torch.randn(8, 3, generator=g), dim=1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(300):
        out = net(mhi, shape)
        loss = (
            (out.keypoints - kp).abs().mean() + (out.f - f).abs().mean() + (out.u - u).abs().mean()
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


def _rnn() -> Stage1RNN:
    torch.manual_seed(0)
    return Stage1RNN(ModelConfig.preset("cpu", variant="stage1_rnn")).eval()


def _seq(b: int, length: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    mhi, shape = _inputs(CPU, b * length, seed)
    return mhi.reshape(b, length, *mhi.shape[1:]), shape.reshape(b, length, *shape.shape[1:])


def test_rnn_shapes_and_factory() -> None:
    net = _rnn()
    assert isinstance(build_stage1(net.cfg), Stage1RNN)
    assert isinstance(build_stage1(CPU), Stage1)
    out = net(*_seq(2, 5))
    assert out.keypoints.shape == (2, 5, 17, 3)
    assert out.f.shape == out.u.shape == (2, 5, 3)
    assert out.motion_feature is not None and out.motion_feature.shape == (2, 5, 512)
    with pytest.raises(REJECTED, match="shape_input"):
        net(_seq(2, 5)[0], _seq(2, 4)[1])


def test_rnn_is_causal_and_streams() -> None:
    net = _rnn()
    mhi, shape = _seq(2, 6)
    with torch.no_grad():
        whole = net(mhi, shape)
        mhi2, shape2 = mhi.clone(), shape.clone()
        mhi2[:, 4:] += 1.0
        changed = net(mhi2, shape2)
        torch.testing.assert_close(changed.keypoints[:, :4], whole.keypoints[:, :4])
        assert not torch.allclose(changed.keypoints[:, 4:], whole.keypoints[:, 4:])
        first, h = net.forward_with_state(mhi[:, :3], shape[:, :3], None)
        second, _ = net.forward_with_state(mhi[:, 3:], shape[:, 3:], h)
    torch.testing.assert_close(
        torch.cat((first.keypoints, second.keypoints), dim=1), whole.keypoints
    )
    torch.testing.assert_close(torch.cat((first.f, second.f), dim=1), whole.f)


def test_where_the_attitude_goes() -> None:
    """``"head"``: only f and u see the attitude rows (the keypoints do not move when they
    change); ``"window"``: the motion net sees them, so everything moves; ``"off"``: 13 rows."""
    assert ModelConfig.preset("cpu").mhi_rows == 13
    for mode in ("head", "window"):
        cfg = ModelConfig.preset("cpu", attitude=mode)
        assert cfg.mhi_rows == 16 and cfg.motion_net_rows == (13 if mode == "head" else 16)
        torch.manual_seed(0)
        net = Stage1(cfg).eval()
        mhi, shape = _inputs(cfg, 4)
        other = mhi.clone()
        other[:, 13:16] = torch.nn.functional.normalize(torch.randn(4, 3, 1), dim=1)
        with torch.no_grad():
            a, b = net(mhi, shape), net(other, shape)
        moved_kp = float((a.keypoints - b.keypoints).abs().max())
        moved_f = float((a.f - b.f).abs().max())
        assert moved_f > 1e-4, mode
        assert (moved_kp == 0.0) if mode == "head" else (moved_kp > 1e-5), (mode, moved_kp)
    # The RNN variant reads the current attitude of every frame of its clips.
    cfg = ModelConfig.preset("cpu", variant="stage1_rnn", attitude="head")
    mhi = 0.3 * torch.randn(2, 5, 16, cfg.mhi_window)
    out = Stage1RNN(cfg).eval()(mhi, torch.rand(2, 5, 1, cfg.mask_size, cfg.mask_size))
    assert out.f.shape == (2, 5, 3)
    with pytest.raises(ValueError, match="reads the attitude from the motion window"):
        ModelConfig.preset("cpu", variant="shape_only", attitude="head")
    with pytest.raises(REJECTED, match="attitude"):
        ModelConfig.preset("cpu", attitude="yes")
