"""Tilted cameras: one motion rendered through an untilted and a 30°-tilted camera gives the same
training-camera images after the remap and the same motion history images."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egopose.camera import FisheyeCamera, head_camera
from egopose.device import (
    LensRemap,
    Trajectory,
    tilt_rotation,
    training_camera_poses,
    training_camera_trajectory,
)
from egopose.device.mount import rotation_matrix, tilt_deg
from egopose.features import motion_history_image
from egopose.motion.procedural import generate_sequence
from egopose.skeleton.body import body_poses
from egopose.synthesis.body_model import build_primitives
from egopose.synthesis.body_shape import BodyShape
from egopose.synthesis.render import render_self_view

TRAIN = FisheyeCamera.from_fov(64, 64, 180.0)
REAL = FisheyeCamera.from_fov(160, 160, 220.0)  # another lens, wide enough to see most of it
FRAMES = np.array([12, 40])


def render_scene(prims, Ts_world_cam: np.ndarray, camera: FisheyeCamera) -> np.ndarray:
    """Grey ``(B, H, W, 3)`` float32 frames: the shaded body over a sky fixed to world
    directions (so every camera sees the same scene), black outside the image circle."""
    out = render_self_view(prims, Ts_world_cam, camera, frames=FRAMES)
    d_cam = camera.pixel_rays()
    frames = []
    for k in range(len(FRAMES)):
        d_world = d_cam @ Ts_world_cam[k, :3, :3].T
        sky = 90.0 - 60.0 * d_world[..., 1] + 30.0 * d_world[..., 0]
        lit = 120.0 + 100.0 * np.clip(-(out.normals_cam[k].numpy() * d_cam).sum(-1), 0.0, 1.0)
        grey = np.where(out.mask[k].numpy(), lit, sky) * camera.valid_mask()
        frames.append(np.repeat(grey[..., None], 3, axis=-1).astype(np.float32))
    return np.stack(frames)


@pytest.fixture(scope="module")
def motion() -> tuple:
    body = body_poses(generate_sequence(3, 2.0, 30.0))
    return body, build_primitives(body, BodyShape()), head_camera(body)


def test_a_tilted_camera_remapped_sees_what_the_training_camera_sees(motion: tuple) -> None:
    body, prims, rig = motion
    R = tilt_rotation(30.0)  # the real camera looks 30 degrees down
    Ts_train = rig.Ts_world_cam[FRAMES]
    Ts_real = Ts_train.copy()
    Ts_real[:, :3, :3] = Ts_train[:, :3, :3] @ R  # T_world_real = T_world_train @ T_train_real
    level = render_scene(prims, Ts_train, REAL)
    tilted = render_scene(prims, Ts_real, REAL)
    remap_level, remap_tilted = LensRemap.between(REAL, TRAIN), LensRemap.between(REAL, TRAIN, R)
    both = (remap_level.map_x >= 0) & (remap_tilted.map_x >= 0)
    assert both.sum() > 0.9 * TRAIN.valid_mask().sum()
    naive = LensRemap.between(REAL, TRAIN)  # what infer did before: the tilt ignored
    for k in range(len(FRAMES)):
        a, b = remap_level(level[k]), remap_tilted(tilted[k])
        assert np.abs(a - b)[both].mean() <= 2.0  # grey levels
        assert np.abs(a - naive(tilted[k]))[both].mean() > 10.0
    # The motion history image of the real camera's trajectory, turned into the training
    # camera's, is the one of the training camera.
    Ts_real_all = rig.Ts_world_cam.copy()
    Ts_real_all[:, :3, :3] = rig.Ts_world_cam[:, :3, :3] @ R
    mhi_train = motion_history_image(rig.Ts_world_cam, body.height_m, rig.standing_cam_height_m)
    mhi_real = motion_history_image(
        training_camera_poses(Ts_real_all, R), body.height_m, rig.standing_cam_height_m
    )
    assert np.abs(mhi_real - mhi_train).max() <= 1e-5
    untouched = motion_history_image(Ts_real_all, body.height_m, rig.standing_cam_height_m)
    assert np.abs(untouched - mhi_train).max() > 1e-3  # the tilt matters to the motion rows


def test_tilt_rotation_and_the_training_trajectory() -> None:
    R = tilt_rotation(30.0)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.5, math.sqrt(3) / 2], atol=1e-15)  # looks down
    np.testing.assert_allclose(R[:, 0], [1.0, 0.0, 0.0], atol=1e-15)  # about the image x axis
    assert tilt_deg(R) == pytest.approx(30.0) and tilt_deg(tilt_rotation(-12.0)) == pytest.approx(
        12.0
    )
    # Interpolating the turned trajectory equals turning the interpolated one.
    rng = np.random.default_rng(4)
    Ts = np.tile(np.eye(4), (3, 1, 1))
    Ts[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(3, 3))).as_matrix()
    Ts[:, :3, 3] = rng.normal(size=(3, 3))
    traj = Trajectory(np.array([0.0, 1.0, 2.0]), Ts, source="t")
    turned = training_camera_trajectory(traj, R)
    q = np.array([0.3, 1.7])
    np.testing.assert_allclose(
        turned.interpolate(q).Ts_world_cam,
        training_camera_poses(traj.interpolate(q).Ts_world_cam, R),
        atol=1e-12,
    )
    np.testing.assert_allclose(turned.p_world_cam, traj.p_world_cam)
    assert "tilt 30 deg" in turned.notes
    assert training_camera_trajectory(traj, np.eye(3)) is traj


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([[1, 0, 0], [0, 1, 0]], r"R_train_cam must be a 3x3 matrix"),
        ([[1, 0, 0], [0, 1, 0], [0, 0, -1]], r"not a rotation matrix .* det = -1"),
        ([[1, 0, 0], [0, 1.01, 0], [0, 0, 1]], r"not a rotation matrix"),
        ("abc", r"must be a 3x3 matrix"),
    ],
)
def test_bad_rotations_are_refused(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        rotation_matrix(value)
