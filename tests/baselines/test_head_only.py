"""HeadOnly's conditioning: invariant to a world yaw and a horizontal translation (to 1e-9),
keeps the height above the floor, and the mirror in any vertical plane gives the same features."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egopose.baselines import HeadOnly, HeadOnlyConfig, canonical_frames, head_trajectory_features
from egopose.training import augment

UPRIGHT_R = np.diag([-1.0, -1.0, 1.0])  # camera facing world +z, x to the right (-x), y down


def _trajectory(seed: int, w: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    Ts = np.tile(np.eye(4), (w, 1, 1))
    tilt = Rotation.from_rotvec(rng.normal(0, 0.4, (w, 3))).as_matrix()
    yaw = Rotation.from_euler("y", rng.uniform(-np.pi, np.pi, (w, 1))).as_matrix()
    Ts[:, :3, :3] = yaw @ tilt @ UPRIGHT_R
    Ts[:, :3, 3] = rng.normal(0, 1.0, (w, 3)) + [0.0, 1.5, 0.0]
    return Ts


def _world_motion(yaw_rad: float, dx: float, dz: float, dy: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw_rad).as_matrix()
    T[:3, 3] = [dx, dy, dz]
    return T


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    yaw=st.floats(-np.pi, np.pi),
    dx=st.floats(-50, 50),
    dz=st.floats(-50, 50),
)
def test_features_are_yaw_and_horizontal_translation_invariant(seed, yaw, dx, dz) -> None:
    Ts = _trajectory(seed)
    moved = _world_motion(yaw, dx, dz) @ Ts
    np.testing.assert_allclose(
        head_trajectory_features(moved), head_trajectory_features(Ts), atol=1e-9, rtol=0
    )


def test_features_keep_height_and_tilt() -> None:
    Ts = _trajectory(3)
    feats = head_trajectory_features(Ts).reshape(-1, 12)
    # the current camera sits at (0, h, 0) of its canonical frame
    np.testing.assert_allclose(feats[-1, 9:], [0.0, Ts[-1, 1, 3], 0.0], atol=1e-12)
    lifted = head_trajectory_features(_world_motion(0.0, 0.0, 0.0, dy=0.3) @ Ts).reshape(-1, 12)
    np.testing.assert_allclose(lifted[:, 10] - feats[:, 10], 0.3, atol=1e-12)
    np.testing.assert_allclose(lifted[:, :9], feats[:, :9], atol=1e-12)
    pitched = Ts.copy()
    pitched[:, :3, :3] = Rotation.from_euler("x", 0.3).as_matrix() @ Ts[:, :3, :3]
    assert np.abs(head_trajectory_features(pitched) - head_trajectory_features(Ts)).max() > 0.1


def test_upright_camera_has_no_rotation_left_whatever_its_heading() -> None:
    Ts = np.tile(np.eye(4), (5, 1, 1))
    yaws = np.linspace(-3, 3, 5)
    Ts[:, :3, :3] = Rotation.from_euler("y", yaws[:, None]).as_matrix() @ UPRIGHT_R
    canon = canonical_frames(Ts)
    yaw_R = Rotation.from_euler("y", yaws[:, None]).as_matrix()
    np.testing.assert_allclose(canon[:, :3, :3], yaw_R, atol=1e-12)
    feats = head_trajectory_features(Ts[None]).reshape(5, 12)
    np.testing.assert_allclose(feats[-1, :9], UPRIGHT_R.reshape(-1), atol=1e-12)
    # looking straight down still has a heading (the camera's up vector)
    down = np.eye(4)
    down[:3, :3] = Rotation.from_euler("x", np.pi / 2).as_matrix() @ UPRIGHT_R
    assert np.isfinite(canonical_frames(down)).all()


def test_mirror_in_any_vertical_plane_gives_the_same_features() -> None:
    Ts = _trajectory(7)
    a = head_trajectory_features(augment.mirror_trajectory(Ts))
    # mirror in the vertical plane through (2, ·, -1) at 40° instead of the plane x = 0
    R = _world_motion(np.deg2rad(40), 2.0, -1.0)
    b = head_trajectory_features(R @ augment.mirror_trajectory(np.linalg.inv(R) @ Ts))
    np.testing.assert_allclose(a, b, atol=1e-9, rtol=0)
    assert np.abs(a - head_trajectory_features(Ts)).max() > 1e-3


def test_network_and_config() -> None:
    net = HeadOnly(HeadOnlyConfig(window=12, hidden=32, layers=2))
    x = torch.from_numpy(head_trajectory_features(np.stack([_trajectory(0), _trajectory(1)])))
    out = net(x.float())
    assert out.keypoints.shape == (2, 17, 3) and out.u.shape == (2, 3)
    with pytest.raises(ValueError, match="HeadOnly features"):
        net(torch.zeros(2, 10))
    with pytest.raises(ValueError, match="window"):
        HeadOnlyConfig(window=0)
