"""Stand-then-squat calibration on procedural head-camera trajectories under similarities."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from egopose.camera.rig import CameraTrajectory, head_camera
from egopose.device import (
    SQUAT_DROP_RATIO,
    SQUAT_DROP_RATIO_STD,
    STANDING_CAM_HEIGHT_RATIO,
    Calibration,
    CalibrationError,
    Trajectory,
    calibrate_squat,
    floor_from_standing,
)
from egopose.geometry import make_transform
from egopose.motion import ActionSpec, generate_script
from egopose.skeleton.body import body_poses

SEEDS = tuple(range(200, 208))  # held out: the ratio and the lean were measured on seeds 0-149
STAND_S = 3.0


@cache
def _camera(seed: int) -> tuple[CameraTrajectory, float]:
    motion = generate_script([ActionSpec("idle", STAND_S), ActionSpec("squat", 4.0)], seed=seed)
    body = body_poses(motion, height_m=None)  # keep the subject's own height (1.50-1.95 m)
    return head_camera(body), body.height_m


def _truth(seed: int) -> tuple[Trajectory, float]:
    cam, height_m = _camera(seed)
    t = np.arange(cam.num_frames) / cam.fps
    return Trajectory(t, cam.Ts_world_cam, metric=True, gravity_aligned=True), height_m


def _as_slam(traj: Trajectory, seed: int) -> tuple[Trajectory, np.ndarray, float]:
    """An arbitrary similarity plus per-frame noise (5 mm, 0.3 deg, scaled with the map)."""
    rng = np.random.default_rng(seed + 1)
    R = Rotation.random(random_state=seed).as_matrix()
    s = float(np.exp(rng.uniform(np.log(0.2), np.log(5.0))))
    t = rng.normal(0.0, 3.0, 3)
    n = traj.num_frames
    Ts = traj.Ts_world_cam.copy()
    R_noise = Rotation.from_rotvec(rng.normal(0.0, np.radians(0.3), (n, 3))).as_matrix()
    Ts[:, :3, :3] = R @ traj.Ts_world_cam[:, :3, :3] @ R_noise
    Ts[:, :3, 3] = s * (traj.p_world_cam + rng.normal(0.0, 0.005, (n, 3))) @ R.T + t
    return Trajectory(traj.timestamps_s, Ts, source="slam"), R @ np.array([0.0, 1.0, 0.0]), s


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def _own_ratio(seed: int) -> float:
    """The subject's own drop ratio, from its metric ground truth and known height."""
    traj, height_m = _truth(seed)
    cal = calibrate_squat(traj, 0.0, traj.timestamps_s[-1], up_method="camera")
    return cal.height_traj * SQUAT_DROP_RATIO / height_m


@pytest.mark.parametrize("seed", SEEDS)
def test_height_and_up_under_similarity_and_noise(seed: int) -> None:
    truth, height_m = _truth(seed)
    slam, up_true, s = _as_slam(truth, seed)
    end_s = float(truth.timestamps_s[-1])
    # The estimator itself: with the wearer's own squat ratio, height to 3 % in map units.
    cal = calibrate_squat(slam, 0.0, end_s, squat_drop_ratio=_own_ratio(seed))
    assert abs(cal.height_traj / (s * height_m) - 1.0) < 0.03
    assert cal.height_source == "assumed" and cal.height_m == pytest.approx(1.70)
    # Up is equivariant: the same as on the clean metric trajectory, mapped through the similarity.
    clean = calibrate_squat(truth, 0.0, end_s)
    assert _angle_deg(cal.up_world, up_true) == pytest.approx(
        _angle_deg(clean.up_world, np.array([0.0, 1.0, 0.0])), abs=1.0
    )
    assert _angle_deg(cal.up_world, up_true) < 4.0


def test_up_and_height_over_subjects_with_the_default_ratio() -> None:
    up_err_deg, height_err = [], []
    for seed in SEEDS:
        truth, height_m = _truth(seed)
        slam, up_true, s = _as_slam(truth, seed)
        cal = calibrate_squat(slam, 0.0, float(truth.timestamps_s[-1]))
        up_err_deg.append(_angle_deg(cal.up_world, up_true))
        height_err.append(cal.height_traj / (s * height_m) - 1.0)
    up_err_deg, height_err = np.array(up_err_deg), np.array(height_err)
    assert np.median(up_err_deg) < 2.0
    # The population spread of the squat depth bounds the height (module docstring: 4.2 % 1-sigma).
    spread = SQUAT_DROP_RATIO_STD / SQUAT_DROP_RATIO
    assert np.all(np.abs(height_err) < 3 * spread)
    assert np.sqrt(np.mean(height_err**2)) < 1.5 * spread


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_apply_with_known_height_gives_metric_floor_at_zero(seed: int) -> None:
    truth, height_m = _truth(seed)
    slam, _, s = _as_slam(truth, seed)
    ratio = _own_ratio(seed)
    cal = calibrate_squat(
        slam, 0.0, float(truth.timestamps_s[-1]), height_m=height_m, squat_drop_ratio=ratio
    )
    assert cal.height_source == "given"
    ours = cal.apply(slam)
    assert ours.metric and ours.gravity_aligned
    # Camera heights above the floor match the ground truth to 3 cm: the floor is placed from the
    # rig's nominal standing camera height, and the procedural wearer stands ~1 % lower (posture).
    err_m = ours.p_world_cam[:, 1] - truth.p_world_cam[:, 1]
    assert abs(np.median(err_m)) < 0.03
    assert np.abs(err_m - np.median(err_m)).max() < 0.02
    R = ours.Ts_world_cam[:, :3, :3]
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    # The standing camera sits above the origin, looking along +z.
    stand = ours.timestamps_s < 2.0
    np.testing.assert_allclose(ours.p_world_cam[stand][:, [0, 2]].mean(0), 0.0, atol=0.02)
    assert ours.Ts_world_cam[stand, 2, 2].mean() > 0.95
    # The similarity's scale is the one applied to the map, inverted.
    assert cal.scale * s == pytest.approx(1.0, rel=0.01)


def test_json_round_trip(tmp_path) -> None:
    truth, _ = _truth(SEEDS[0])
    slam, _, _ = _as_slam(truth, SEEDS[0])
    cal = calibrate_squat(slam, 0.0, float(truth.timestamps_s[-1]))
    back = Calibration.from_json(cal.to_json())
    for name in ("up_world", "floor_point_world", "floor_normal_world", "T_ours_slam"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name))
    assert back.scale == cal.scale and back.segment_s == cal.segment_s
    np.testing.assert_allclose(back.apply(slam).Ts_world_cam, cal.apply(slam).Ts_world_cam)


def test_floor_from_standing_on_a_metric_trajectory() -> None:
    truth, height_m = _truth(SEEDS[1])
    shifted = Trajectory(
        truth.timestamps_s,
        truth.Ts_world_cam
        + np.pad(np.array([[0.0, 0.0, 0.0, 0.0]] * 3 + [[0, 0, 0, 0]]), 0) * 0
        + np.array([[0, 0, 0, 0.3], [0, 0, 0, 7.0], [0, 0, 0, -1.0], [0, 0, 0, 0]]),
        metric=True,
        gravity_aligned=True,
    )
    cal = floor_from_standing(shifted, 0.0, 2.0, height_m=height_m)
    assert cal.standing_cam_height_m == pytest.approx(STANDING_CAM_HEIGHT_RATIO * height_m)
    assert cal.floor_point_world[1] == pytest.approx(7.0, abs=0.03)  # the floor moved up by 7 m
    ours = cal.apply(shifted)
    np.testing.assert_allclose(ours.p_world_cam[:, 1], truth.p_world_cam[:, 1], atol=0.03)
    with pytest.raises(CalibrationError, match="metric, gravity-aligned"):
        floor_from_standing(Trajectory(truth.timestamps_s, truth.Ts_world_cam), 0.0, 2.0)


def test_segment_without_a_squat_is_refused() -> None:
    truth, _ = _truth(SEEDS[0])
    with pytest.raises(CalibrationError, match=r"\[4\.5, 7\.0\] s does not start standing"):
        calibrate_squat(truth, 4.5, 7.0)  # starts in the squat
    rng = np.random.default_rng(0)
    still = Trajectory(
        truth.timestamps_s,
        make_transform(truth.Ts_world_cam[:, :3, :3], rng.normal(0.0, 0.01, (truth.num_frames, 3))),
    )
    with pytest.raises(CalibrationError, match="no dominant vertical motion"):
        calibrate_squat(still, 0.0, 7.0)  # isotropic jitter, no squat
    with pytest.raises(CalibrationError, match="holds 0 frames"):
        calibrate_squat(truth, 100.0, 110.0)
