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


@pytest.mark.parametrize("design", ["paper", "crops"])
def test_stage2_learns_a_correction_and_gradients_flow(design: str) -> None:
    torch.manual_seed(0)
    net = Stage2(ModelConfig.preset("cpu", stage2_design=design)).train()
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


# ---- the crops design (beyond the paper) ---------------------------------------------------

CROPS = ModelConfig.preset("cpu", stage2_design="crops")


def test_keypoint_crops_are_the_volume_around_each_keypoint() -> None:
    """Each crop is the (2r+1)³ block of the zero-padded volume around the keypoint's nearest
    voxel (clamped to the cube), and the offset is the keypoint's place in voxels from it."""
    from egopose.models.keypoint_crops import keypoint_crops

    n, r, extent = 41, 3, 2.0
    g = torch.Generator().manual_seed(3)
    volume = torch.rand(2, 1, n, n, n, generator=g)
    kp = torch.cat([0.5 * torch.randn(2, 14, 3, generator=g), torch.full((2, 3, 3), 1.4)], 1)
    kp[0, 0] = torch.tensor([0.0, 0.0, 0.0])  # the hip centre: the middle voxel
    kp[0, 1] = torch.tensor([-1.0, 1.0, 0.512])  # on two faces; z between voxels 30 and 31
    crops, offset = keypoint_crops(volume, kp, extent_m=extent, radius=r)
    assert crops.shape == (2, 17, 7, 7, 7) and offset.shape == (2, 17, 3)
    padded = torch.nn.functional.pad(volume, (r,) * 6)
    pitch = extent / (n - 1)
    for b in range(2):
        for k in range(17):
            c = torch.clamp(torch.round(kp[b, k] / pitch + (n - 1) / 2), 0, n - 1).long()
            want = padded[b, 0, c[0] : c[0] + 7, c[1] : c[1] + 7, c[2] : c[2] + 7]
            assert torch.equal(crops[b, k], want), (b, k)
            torch.testing.assert_close(offset[b, k], kp[b, k] / pitch + (n - 1) / 2 - c)
    assert torch.equal(crops[0, 0], volume[0, 0, 17:24, 17:24, 17:24])
    torch.testing.assert_close(offset[0, 1], torch.tensor([0.0, 0.0, 0.24]))
    # 1.4 m is 8 voxels beyond the face: centred on the last voxel, 3 of 7 planes are padding.
    assert float(crops[0, -1, 4:].abs().sum()) == 0.0 and float(crops[0, -1, :4].sum()) > 0
    torch.testing.assert_close(offset[0, -1], torch.full((3,), 8.0))


def test_untrained_crops_stage2_returns_stage1_pose() -> None:
    net = Stage2(CROPS).eval()
    assert net.regressor is None and net.crops is not None
    volume, feature, kp = _inputs(4)
    assert torch.equal(net(volume, feature, kp), kp)


def test_crops_stage2_sees_the_volume_near_each_keypoint_only() -> None:
    """Voxels far from every keypoint change the crops design's output only through the global
    volume feature: with that feature's net frozen to a constant, they change nothing."""
    torch.manual_seed(1)
    net = Stage2(CROPS).eval()
    assert net.crops is not None
    torch.nn.init.normal_(net.crops.head[-1].weight, std=0.1)
    for p in net.volume_net.parameters():
        torch.nn.init.zeros_(p)
    volume, feature, kp = _inputs(2)
    kp = torch.clamp(kp, -0.3, 0.3)  # all within ±6 voxels of the middle
    far = volume.clone()
    far[:, :, :5] = 1.0 - far[:, :, :5]  # x < -0.75 m, more than 4 voxels from every keypoint
    near = volume.clone()
    near[:, :, 18:23, 18:23, 18:23] = 1.0 - near[:, :, 18:23, 18:23, 18:23]
    with torch.no_grad():
        base = net(volume, feature, kp)
        assert torch.equal(net(far, feature, kp), base)
        assert float((net(near, feature, kp) - base).abs().max()) > 1e-4
