"""Tests for egopose.models.attitude_snap: the head pose snapped to the attitude's pitch and roll,
measured against poses whose gravity is known."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from jaxtyping import TypeCheckError
from scipy.spatial.transform import Rotation

from egopose.features.attitude import ATTITUDE_ROWS
from egopose.models import ModelConfig, Stage1
from egopose.models.attitude_snap import snap_head_to_gravity

REJECTED = (ValueError, TypeCheckError)


def head_poses(n: int, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Random camera orientations in a y-up body frame: (R_body_cam, f, u, gravity in camera).
    Pitch within ±80°, roll within ±40°, any yaw (the head's range and more)."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi, n)
    pitch = rng.uniform(-1.4, 1.4, n)
    roll = rng.uniform(-0.7, 0.7, n)
    # Camera (OpenCV: x right, y down, z forward) of a level head looking along body +z.
    level = np.diag([-1.0, -1.0, 1.0])
    turn = Rotation.from_euler("YXZ", np.stack([yaw, -pitch, roll], 1)).as_matrix()
    R = torch.tensor(turn @ level)
    f, u = R[..., :, 2], -R[..., :, 1]
    down_body = torch.tensor([0.0, -1.0, 0.0], dtype=R.dtype)
    g = R.transpose(-1, -2) @ down_body  # gravity in the camera frame: R_body_camᵀ (0, −1, 0)
    return R, f, u, g


def angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = torch.nn.functional.normalize(a, dim=-1), torch.nn.functional.normalize(b, dim=-1)
    return torch.rad2deg(torch.acos((a * b).sum(-1).clamp(-1.0, 1.0)))


def test_a_pose_with_the_attitudes_pitch_and_roll_comes_back_unchanged() -> None:
    _, f, u, g = head_poses(500)
    f2, u2 = snap_head_to_gravity(3.0 * f, 0.5 * u, 2.0 * g)  # lengths do not matter
    torch.testing.assert_close(f2, f, atol=1e-9, rtol=0)
    torch.testing.assert_close(u2, u, atol=1e-9, rtol=0)
    # A turn about the vertical keeps pitch and roll: it stays, whatever its size.
    turn = torch.tensor(Rotation.from_euler("y", 0.7).as_matrix())
    f3, u3 = snap_head_to_gravity(f @ turn.T, u @ turn.T, g)
    torch.testing.assert_close(f3, f @ turn.T, atol=1e-9, rtol=0)
    torch.testing.assert_close(u3, u @ turn.T, atol=1e-9, rtol=0)


def test_a_perturbed_pose_gets_the_exact_pitch_and_roll_and_keeps_its_heading() -> None:
    _, f, u, g = head_poses(2000, seed=1)
    noise = torch.tensor(
        Rotation.from_rotvec(np.random.default_rng(2).normal(scale=0.2, size=(2000, 3))).as_matrix()
    )
    fp, up = (noise @ f[..., None])[..., 0], (noise @ u[..., None])[..., 0]
    f2, u2 = snap_head_to_gravity(fp, up, g)
    # Unit, orthogonal, and the heights of the camera's axes are gravity's: f_y = −ĝ_z, u_y = ĝ_y.
    torch.testing.assert_close(f2.norm(dim=-1), torch.ones(2000, dtype=f2.dtype))
    torch.testing.assert_close(u2.norm(dim=-1), torch.ones(2000, dtype=f2.dtype))
    assert float((f2 * u2).sum(-1).abs().max()) < 1e-12
    assert float((f2[:, 1] + g[:, 2]).abs().max()) < 1e-12
    assert float((u2[:, 1] - g[:, 1]).abs().max()) < 1e-12
    # Rotation errors of ~14° (mean) fall to what the yaw alone leaves: about a third.
    before, after = angle_deg(fp, f).mean(), angle_deg(f2, f).mean()
    assert 12.0 < before < 17.0 and after < 0.45 * before, (before, after)
    assert angle_deg(u2, u).mean() < 0.45 * angle_deg(up, u).mean()


def test_any_batch_shape_float32_and_gradients() -> None:
    _, f, u, g = head_poses(24, seed=3)
    fp = (f + 0.1 * torch.randn(24, 3, dtype=f.dtype)).float().reshape(2, 12, 3).requires_grad_()
    up = (u + 0.1 * torch.randn(24, 3, dtype=f.dtype)).float().reshape(2, 12, 3).requires_grad_()
    f2, u2 = snap_head_to_gravity(fp, up, g.float().reshape(2, 12, 3))
    assert f2.shape == (2, 12, 3) and f2.dtype == torch.float32
    assert float((f2.detach()[..., 1] + g.float().reshape(2, 12, 3)[..., 2]).abs().max()) < 1e-5
    (f2.sum() + u2.sum()).backward()
    assert fp.grad is not None and up.grad is not None
    assert torch.isfinite(fp.grad).all() and torch.isfinite(up.grad).all()
    assert float(fp.grad.abs().sum()) > 0.0 and float(up.grad.abs().sum()) > 0.0
    # Looking straight down or up (gravity along the optical axis) is no singularity.
    down = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    f3, u3 = snap_head_to_gravity(
        torch.tensor([[0.1, -0.9, 0.1]] * 2), torch.tensor([[0, 0, 1.0]] * 2), down
    )
    assert torch.isfinite(f3).all() and torch.isfinite(u3).all()
    torch.testing.assert_close(f3[:, 1], -down[:, 2])


def test_stage1_snaps_its_head_to_the_attitude_rows_only_when_asked() -> None:
    _, f, u, g = head_poses(4, seed=4)
    outputs = {}
    for snap in (False, True):
        cfg = ModelConfig.preset("cpu", attitude="head", attitude_snap=snap)
        torch.manual_seed(0)
        net = Stage1(cfg).eval()
        mhi = 0.3 * torch.randn(4, cfg.mhi_rows, cfg.mhi_window)
        mhi[:, ATTITUDE_ROWS] = g.float()[:, :, None]
        shape = torch.rand(4, 1, cfg.mask_size, cfg.mask_size)
        torch.manual_seed(1)
        with torch.no_grad():
            outputs[snap] = net(mhi, shape)
    raw, snapped = outputs[False], outputs[True]
    torch.testing.assert_close(snapped.keypoints, raw.keypoints)  # the same weights elsewhere
    want_f, want_u = snap_head_to_gravity(raw.f, raw.u, g.float())
    torch.testing.assert_close(snapped.f, want_f)
    torch.testing.assert_close(snapped.u, want_u)
    assert float((raw.f[:, 1] + g.float()[:, 2]).abs().max()) > 1e-3  # untrained: not level


def test_config_needs_the_attitude_and_a_bool() -> None:
    assert ModelConfig.preset("cpu").attitude_snap is False
    with pytest.raises(ValueError, match="attitude_snap .* needs attitude"):
        ModelConfig.preset("cpu", attitude_snap=True)
    with pytest.raises(REJECTED, match="attitude_snap"):
        ModelConfig.preset("cpu", attitude="head", attitude_snap="yes")
    cfg = ModelConfig.preset("cpu", attitude="window", attitude_snap=True)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
