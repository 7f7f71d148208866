"""Stage2: identity at initialisation, residual refinement, gradients, variants."""

from __future__ import annotations

import pytest
import torch

from egopose.models import ModelConfig, Stage2

CPU = ModelConfig.preset("cpu")


def _inputs(b: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    volume = (torch.rand(b, 1, 41, 41, 41, generator=g) > 0.9).float()
    return volume, torch.rand(b, 512, generator=g), 0.4 * torch.randn(b, 17, 3, generator=g)


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_untrained_stage2_returns_stage1_pose(preset: str) -> None:
    net = Stage2(ModelConfig.preset(preset)).eval()
    volume, feature, kp = _inputs(2)
    out = net(volume, feature, kp)
    assert out.shape == (2, 17, 3)
    assert torch.equal(out, kp)
    # The (B, n, n, n) volume E's pose_volume returns is accepted as is.
    assert torch.equal(net(volume[:, 0], feature, kp), kp)


def test_stage2_learns_a_correction_and_gradients_flow() -> None:
    torch.manual_seed(0)
    net = Stage2(CPU).train()
    volume, feature, kp = _inputs(4)
    target = kp + 0.1
    opt = torch.optim.SGD(net.parameters(), lr=0.05)
    errors = []
    for step in range(3):
        out = net(volume, feature, kp)
        loss = (out - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        if step == 1:  # after one step the zero-initialised last layer passes gradient back
            for name, p in net.named_parameters():
                assert p.grad is not None and torch.isfinite(p.grad).all(), name
                assert float(p.grad.abs().max()) > 0.0, name
        opt.step()
        errors.append(float(loss.detach()))
    assert errors[0] == pytest.approx(0.1, rel=1e-6)
    assert errors[-1] < errors[0]


def test_shape_only_stage2_has_no_motion_input() -> None:
    cfg = ModelConfig.preset("cpu", variant="shape_only")
    net = Stage2(cfg).eval()
    volume, _, kp = _inputs(2)
    assert net.regressor[0].in_features == cfg.volume_feature_dim + 51
    assert net(volume, None, kp).shape == (2, 17, 3)
    with pytest.raises(ValueError, match="motion_feature"):
        Stage2(CPU)(volume, None, kp)
    with pytest.raises(ValueError, match=r"Stage2 volume"):
        net(torch.zeros(2, 1, 40, 40, 40), None, kp)
