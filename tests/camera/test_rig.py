"""Tests for the head camera rig on synthetic bodies (standing, walking, turning, squatting)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.camera.rig import (
    CameraTrajectory,
    HeadRigConfig,
    head_camera,
    sample_mount_jitter,
)
from egopose.geometry import make_transform, rot_x, rot_y, transform_points
from egopose.motion.bvh_loading import load_body_poses
from egopose.skeleton.keypoints import NUM_KEYPOINTS
from egopose.skeleton.types import BodyPoses

HEIGHT_M = 1.70
HIP_Y_M = 0.95
HEAD_PIVOT_ABOVE_HIP_M = 0.58  # head joint at 1.53 m standing
VERTEX_ABOVE_PIVOT_M = 0.17  # vertex at 1.70 m


def synthetic_body(
    hip_world_m: np.ndarray,
    body_yaw: np.ndarray,
    head_yaw_rel: np.ndarray | float = 0.0,
    head_pitch: np.ndarray | float = 0.0,
    fps: float = 30.0,
) -> BodyPoses:
    """An upright trunk over ``hip_world_m`` (N, 3) facing ``body_yaw`` (rad about +y), its head
    turned by ``head_yaw_rel`` (left positive) and pitched by ``head_pitch`` (down positive)."""
    hip = np.asarray(hip_world_m, dtype=np.float64)
    N = hip.shape[0]
    yaw = np.broadcast_to(np.asarray(body_yaw, dtype=np.float64), (N,))
    R_world_body = rot_y(yaw)
    Ts_world_body = make_transform(R_world_body, hip)
    R_body_head = rot_y(np.broadcast_to(head_yaw_rel, (N,))) @ rot_x(
        np.broadcast_to(head_pitch, (N,))
    )
    Rs_world_head = R_world_body @ R_body_head
    p_head = hip + np.einsum("nij,j->ni", R_world_body, [0.0, HEAD_PIVOT_ABOVE_HIP_M, 0.0])
    p_top = p_head + np.einsum("nij,j->ni", Rs_world_head, [0.0, VERTEX_ABOVE_PIVOT_M, 0.0])
    kp_body = np.zeros((N, NUM_KEYPOINTS, 3))
    kp_body[:, 0] = [0.0, HEAD_PIVOT_ABOVE_HIP_M, 0.0]
    kp_world = transform_points(Ts_world_body[:, None], kp_body)
    return BodyPoses(
        keypoints_world_m=kp_world,
        Ts_world_body=Ts_world_body,
        keypoints_body_m=kp_body,
        Rs_world_head=Rs_world_head,
        p_world_head_m=p_head,
        p_world_head_top_m=p_top,
        height_m=HEIGHT_M,
        fps=fps,
    )


def standing(N: int = 5, yaw: float = 0.0) -> BodyPoses:
    hip = np.tile([0.3, HIP_Y_M, -1.2], (N, 1))
    return synthetic_body(hip, np.full(N, yaw))


def assert_rigid(Ts: np.ndarray) -> None:
    R = Ts[:, :3, :3]
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(Ts[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(Ts), 4)), atol=0)


def test_standing_rest_pose() -> None:
    traj = head_camera(standing())
    assert isinstance(traj, CameraTrajectory)
    assert_rigid(traj.Ts_world_cam)
    np.testing.assert_allclose(traj.f_body, np.tile([0, 0, 1.0], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(traj.u_body, np.tile([0, 1.0, 0], (5, 1)), atol=1e-12)
    # 1.70 - 0.115 = 1.585 m, between the eyes, 8.5 cm in front of the head's vertical axis.
    np.testing.assert_allclose(traj.cam_height_m, 1.585, atol=1e-12)
    assert traj.standing_cam_height_m == pytest.approx(1.585, abs=1e-12)
    np.testing.assert_allclose(
        traj.Ts_world_cam[:, :3, 3], np.tile([0.3, 1.585, -1.2 + 0.085], (5, 1))
    )
    # OpenCV camera axes in the world: x = wearer's right (-x world here), y = down, z = forward.
    np.testing.assert_allclose(traj.Ts_world_cam[0, :3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(traj.f_world, np.tile([0, 0, 1.0], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(traj.u_world, np.tile([0, 1.0, 0], (5, 1)), atol=1e-12)
    assert traj.fps == 30.0


@given(yaw=st.floats(-math.pi, math.pi))
@settings(max_examples=25, deadline=None)
def test_body_facing_any_direction(yaw: float) -> None:
    traj = head_camera(standing(2, yaw))
    np.testing.assert_allclose(traj.f_body, [[0, 0, 1.0]] * 2, atol=1e-12)
    np.testing.assert_allclose(traj.f_world[0], [math.sin(yaw), 0.0, math.cos(yaw)], atol=1e-12)
    # x_cam = f x u (the wearer's right) in the world.
    np.testing.assert_allclose(
        traj.Ts_world_cam[0, :3, 0], np.cross(traj.f_world[0], traj.u_world[0]), atol=1e-12
    )
    assert_rigid(traj.Ts_world_cam)


def test_head_turn_and_pitch_relative_to_body() -> None:
    N = 3
    hip = np.tile([0.0, HIP_Y_M, 0.0], (N, 1))
    left = head_camera(synthetic_body(hip, 0.7, head_yaw_rel=math.radians(30)))
    np.testing.assert_allclose(left.f_body, [[0.5, 0.0, math.sqrt(3) / 2]] * N, atol=1e-12)
    np.testing.assert_allclose(left.u_body, [[0, 1.0, 0]] * N, atol=1e-12)

    th = math.radians(20)
    down = head_camera(synthetic_body(hip, 0.0, head_pitch=th))
    np.testing.assert_allclose(down.f_body, [[0, -math.sin(th), math.cos(th)]] * N, atol=1e-12)
    np.testing.assert_allclose(down.u_body, [[0, math.cos(th), math.sin(th)]] * N, atol=1e-12)
    # the camera swings about the pivot (1.53 m): offset (0, 0.055, 0.085) in the head frame.
    y = 1.53 + 0.055 * math.cos(th) - 0.085 * math.sin(th)
    np.testing.assert_allclose(down.cam_height_m, y, atol=1e-12)
    assert down.standing_cam_height_m == pytest.approx(1.585)


def test_straight_walk_and_yaw_turn() -> None:
    N, v, fps = 31, 1.4, 30.0
    t = np.arange(N) / fps
    walk = head_camera(synthetic_body(np.stack([0 * t, 0 * t + HIP_Y_M, v * t], 1), 0.0))
    np.testing.assert_allclose(np.diff(walk.Ts_world_cam[:, 2, 3]), v / fps, atol=1e-12)
    np.testing.assert_allclose(walk.cam_height_m, 1.585, atol=1e-12)

    yaw = np.linspace(0, math.pi / 2, N)
    turn = head_camera(synthetic_body(np.tile([0, HIP_Y_M, 0], (N, 1)), yaw))
    np.testing.assert_allclose(turn.f_body, [[0, 0, 1.0]] * N, atol=1e-12)
    np.testing.assert_allclose(turn.f_world[-1], [1.0, 0, 0], atol=1e-12)
    # the camera circles the head's vertical axis at the 8.5 cm forward offset.
    r = np.hypot(turn.Ts_world_cam[:, 0, 3], turn.Ts_world_cam[:, 2, 3])
    np.testing.assert_allclose(r, 0.085, atol=1e-12)


def test_squat_lowers_the_camera() -> None:
    N = 20
    drop = np.linspace(0, 0.5, N)
    hip = np.stack([np.zeros(N), HIP_Y_M - drop, np.zeros(N)], 1)
    traj = head_camera(synthetic_body(hip, 0.0))
    np.testing.assert_allclose(traj.cam_height_m, 1.585 - drop, atol=1e-12)
    # the standing height is the body's, not the sequence's
    assert traj.standing_cam_height_m == pytest.approx(1.585)
    seated = head_camera(synthetic_body(hip[-1:], 0.0))
    assert seated.standing_cam_height_m == pytest.approx(1.585)


def test_offsets_scale_with_body_height() -> None:
    body = standing(2)
    tall = BodyPoses(
        keypoints_world_m=body.keypoints_world_m,
        Ts_world_body=body.Ts_world_body,
        keypoints_body_m=body.keypoints_body_m,
        Rs_world_head=body.Rs_world_head,
        p_world_head_m=body.p_world_head_m,
        p_world_head_top_m=body.p_world_head_top_m,
        height_m=2.0 * HEIGHT_M,
        fps=body.fps,
    )
    traj = head_camera(tall)
    assert traj.standing_cam_height_m == pytest.approx(3.40 - 0.23)
    np.testing.assert_allclose(traj.T_head_cam[:3, 3], [0.0, 0.17 - 0.23, 0.17], atol=1e-12)


def test_mount_angles_tilt_the_camera() -> None:
    cfg = HeadRigConfig(mount_pitch_deg=10.0, mount_yaw_deg=-5.0, mount_roll_deg=3.0)
    traj = head_camera(standing(2), cfg)
    assert_rigid(traj.Ts_world_cam)
    p, y = math.radians(10), math.radians(-5)
    # f = Ry(yaw) Rx(pitch) (0,0,1): down by the pitch, to the left by a positive yaw.
    expected_f = [math.cos(p) * math.sin(y), -math.sin(p), math.cos(p) * math.cos(y)]
    np.testing.assert_allclose(traj.f_body[0], expected_f, atol=1e-12)
    assert float(traj.u_body[0] @ traj.f_body[0]) == pytest.approx(0.0, abs=1e-12)
    # mount angles move no position, so the standing height is unchanged
    np.testing.assert_allclose(traj.cam_height_m, 1.585, atol=1e-12)
    assert traj.standing_cam_height_m == pytest.approx(1.585)
    # a positive roll tilts u towards the wearer's right (-x body)
    roll = head_camera(standing(1), HeadRigConfig(mount_roll_deg=10.0))
    r = math.radians(10)
    np.testing.assert_allclose(roll.u_body[0], [-math.sin(r), math.cos(r), 0.0], atol=1e-12)


def test_sample_mount_jitter_is_seeded_and_sized() -> None:
    a, b = sample_mount_jitter(7), sample_mount_jitter(7)
    assert a == b
    assert sample_mount_jitter(8) != a
    rng = np.random.default_rng(0)
    draws = [sample_mount_jitter(rng, pitch_std_deg=4.0, offset_std_m=0.004) for _ in range(2000)]
    pitch = np.array([d.mount_pitch_deg for d in draws])
    fwd = np.array([d.eye_forward_m for d in draws])
    assert abs(pitch.mean()) < 0.3
    assert pitch.std() == pytest.approx(4.0, rel=0.08)
    assert np.abs(pitch).max() <= 12.0 + 1e-9  # truncated at 3 sigma
    assert fwd.mean() == pytest.approx(0.085, abs=3e-4)
    assert fwd.std() == pytest.approx(0.004, rel=0.08)
    none = sample_mount_jitter(
        3, pitch_std_deg=0.0, yaw_std_deg=0.0, roll_std_deg=0.0, offset_std_m=0.0
    )
    assert none == HeadRigConfig()


def test_jitter_angle_matches_camera_tilt() -> None:
    cfg = sample_mount_jitter(11, yaw_std_deg=0.0, roll_std_deg=0.0)
    traj = head_camera(standing(1), cfg)
    angle = math.degrees(math.acos(np.clip(traj.f_body[0] @ [0, 0, 1.0], -1, 1)))
    assert angle == pytest.approx(abs(cfg.mount_pitch_deg), abs=1e-9)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("eye_below_vertex_m", 0.5),
        ("eye_forward_m", -0.01),
        ("eye_lateral_m", 0.2),
        ("mount_pitch_deg", 60.0),
        ("mount_roll_deg", float("nan")),
        ("reference_height_m", 0.0),
    ],
)
def test_config_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        HeadRigConfig(**{field: value})


def test_data_body_if_loader_ready(data_root) -> None:
    path = data_root / "cmu_mocap" / "08" / "08_01.bvh"  # a short walk, head near level
    if not path.is_file():
        pytest.skip(f"{path} not found")
    body = load_body_poses(path, target_fps=30.0)
    traj = head_camera(body)
    assert_rigid(traj.Ts_world_cam)
    assert traj.standing_cam_height_m == pytest.approx(body.height_m - 0.115 * body.height_m / 1.70)
    # unit axes, orthogonal, and the camera stays within a head's reach of the head top
    np.testing.assert_allclose(np.linalg.norm(traj.f_body, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ni,ni->n", traj.f_body, traj.u_body), 0.0, atol=1e-9)
    dist = np.linalg.norm(traj.Ts_world_cam[:, :3, 3] - body.p_world_head_top_m, axis=1)
    assert dist.max() < 0.25
    # the camera is eye_below_vertex_m below the head top along u, in every frame
    below = np.einsum(
        "ni,ni->n", body.p_world_head_top_m - traj.Ts_world_cam[:, :3, 3], body.u_world
    )
    np.testing.assert_allclose(below, 0.115 * body.height_m / 1.70, atol=1e-6)
    # walking upright with the head near level: close to the standing camera height
    gap_m = traj.standing_cam_height_m - traj.cam_height_m
    assert abs(np.median(gap_m)) < 0.05
    assert np.abs(gap_m).max() < 0.12
