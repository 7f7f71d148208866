"""Trajectory readers: round trips through each format, axis conversions, errors with lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from jaxtyping import TypeCheckError
from scipy.spatial.transform import Rotation

from egopose.device import (
    Trajectory,
    TrajectoryError,
    read_aria_mps,
    read_colmap_images,
    read_euroc,
    read_trajectory,
    read_tum,
)
from egopose.geometry import invert_transform, make_transform

# A camera in a z-up world looking along the file's +x, image up = file +z (upright).
# In the file's world its axes are x_cam = -y_file, y_cam = -z_file, z_cam = +x_file.
R_ZUP_LOOK_X = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _poses(n: int = 7, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.1, n)) + 1000.0
    Rs = Rotation.random(n, random_state=seed).as_matrix()
    return t, make_transform(Rs, rng.normal(0, 2, (n, 3)))


def _quat_xyzw(Ts: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(Ts[:, :3, :3]).as_quat()


def test_tum_round_trip(tmp_path: Path) -> None:
    t, Ts = _poses()
    q = _quat_xyzw(Ts)
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(len(t)):
        vals = [t[k], *Ts[k, :3, 3], *q[k]]
        lines.append(" ".join(repr(float(v)) for v in vals))
    (tmp_path / "traj.txt").write_text("\n".join(lines) + "\n")
    traj = read_tum(tmp_path / "traj.txt")
    np.testing.assert_allclose(traj.timestamps_s, t, atol=1e-9)
    np.testing.assert_allclose(traj.Ts_world_cam, Ts, atol=1e-9)
    assert not traj.metric and not traj.gravity_aligned


def test_tum_up_axis_z_camera_looking_along_x(tmp_path: Path) -> None:
    q = Rotation.from_matrix(R_ZUP_LOOK_X).as_quat()
    (tmp_path / "t.txt").write_text(f"0.0 1 2 3 {q[0]} {q[1]} {q[2]} {q[3]}\n")
    traj = read_tum(tmp_path / "t.txt", up_axis="z")
    T = traj.Ts_world_cam[0]
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # still looks along +x
    np.testing.assert_allclose(-T[:3, 1], [0, 1, 0], atol=1e-12)  # image up is our +y
    np.testing.assert_allclose(T[:3, 3], [1, 3, -2], atol=1e-12)  # (x, y, z) -> (x, z, -y)


def test_tum_ns_timestamps_and_T_device_cam(tmp_path: Path) -> None:
    (tmp_path / "t.txt").write_text("1500000000 0 0 0 0 0 0 1\n2500000000 1 0 0 0 0 0 1\n")
    T_dc = make_transform(np.eye(3), np.array([0.0, 0.0, 0.1]))
    traj = read_tum(tmp_path / "t.txt", timestamp_unit="ns", T_device_cam=T_dc)
    np.testing.assert_allclose(traj.timestamps_s, [1.5, 2.5])
    np.testing.assert_allclose(traj.p_world_cam, [[0, 0, 0.1], [1, 0, 0.1]], atol=1e-12)


@pytest.mark.parametrize(
    ("content", "line", "fragment"),
    [
        ("0 0 0 0 0 0 0 1\n# c\n1 0 0 0 0 0 1\n", 3, "expected 8 values"),
        ("0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n", 2, "not a number"),
        ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 2\n", 2, "quaternion norm"),
        ("0 0 0 0 0 0 0 1\n\n0 1 0 0 0 0 0 1\n", 3, "repeats .* with another pose"),
        ("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", 3, "goes back from .*line 2"),
    ],
)
def test_tum_malformed_lines(tmp_path: Path, content: str, line: int, fragment: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(TrajectoryError, match=rf"bad\.txt:{line}: .*{fragment}"):
        read_tum(path)


def test_tum_repeated_rows_are_dropped_with_a_warning(tmp_path: Path) -> None:
    rows = [
        "0 0 0 0 0 0 0 1",
        "1 1 0 0 0 0 0 1",
        "1 1 0 0 0 0 0 1",
        "1 1 0 0 0 0 0 1",
        "2 2 0 0 0 0 0 1",
    ]
    (tmp_path / "t.txt").write_text("\n".join(rows) + "\n")
    traj = read_tum(tmp_path / "t.txt")
    np.testing.assert_allclose(traj.timestamps_s, [0.0, 1.0, 2.0])
    assert len(traj.warnings) == 1 and "t.txt:3: 2 row(s) repeat" in traj.warnings[0]
    assert read_tum(tmp_path / "t.txt").interpolate([0.5]).warnings == traj.warnings


def test_holes_are_not_bridged() -> None:
    t = np.array([0.0, 0.1, 0.2, 5.2, 5.3, 9.0])
    traj = Trajectory(t, np.repeat(np.eye(4)[None], len(t), 0))
    np.testing.assert_allclose(traj.holes(1.0), [[0.2, 5.2], [5.3, 9.0]])
    assert traj.holes(10.0).shape == (0, 2)
    q = np.array([0.2, 0.2000001, 3.0, 5.2, 5.25, 6.0, 9.0])
    assert traj.in_hole(q, 1.0).tolist() == [False, False, True, False, False, True, False]
    with pytest.raises(ValueError, match="max_gap_s"):
        traj.holes(0.0)


ARIA_HEADER = (
    "graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,"
    "tz_world_device,qx_world_device,qy_world_device,qz_world_device,qw_world_device,"
    "device_linear_velocity_x_device,device_linear_velocity_y_device,"
    "device_linear_velocity_z_device,angular_velocity_x_device,angular_velocity_y_device,"
    "angular_velocity_z_device,gravity_x_world,gravity_y_world,gravity_z_world,quality_score"
)


def _aria_row(t_us: int, T: np.ndarray, g: tuple[float, float, float]) -> str:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    vals = [*T[:3, 3], *q]
    return ",".join(
        ["g0", str(t_us), "-1", *(repr(float(v)) for v in vals), "0,0,0,0,0,0", *map(str, g), "1"]
    )


def test_aria_round_trip_and_axes(tmp_path: Path) -> None:
    t, Ts = _poses()
    t_us = np.round(t * 1e6).astype(np.int64)
    rows = [_aria_row(int(tu), T, (0.0, 0.0, -9.81)) for tu, T in zip(t_us, Ts, strict=True)]
    (tmp_path / "closed_loop_trajectory.csv").write_text("\n".join([ARIA_HEADER, *rows]) + "\n")
    traj = read_aria_mps(tmp_path / "closed_loop_trajectory.csv")
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    T_ours_file = make_transform(R, np.zeros(3))
    np.testing.assert_allclose(traj.timestamps_s, t_us * 1e-6, atol=1e-12)
    np.testing.assert_allclose(traj.Ts_world_cam, T_ours_file @ Ts, atol=1e-9)
    assert traj.metric and traj.gravity_aligned


def test_aria_uses_the_files_gravity(tmp_path: Path) -> None:
    # A world whose gravity is along -y_file: up is already +y, nothing should rotate.
    T = make_transform(R_ZUP_LOOK_X, np.array([1.0, 2.0, 3.0]))
    (tmp_path / "c.csv").write_text(ARIA_HEADER + "\n" + _aria_row(5, T, (0.0, -9.81, 0.0)) + "\n")
    traj = read_aria_mps(tmp_path / "c.csv")
    np.testing.assert_allclose(traj.Ts_world_cam[0], T, atol=1e-12)


def test_aria_camera_looking_along_x_with_T_device_cam(tmp_path: Path) -> None:
    T_dev = make_transform(R_ZUP_LOOK_X, np.array([0.0, 0.0, 1.6]))
    T_device_rgb = make_transform(
        np.eye(3), np.array([0.0, 0.05, 0.0])
    )  # 5 cm below the device origin
    (tmp_path / "c.csv").write_text(
        ARIA_HEADER + "\n" + _aria_row(0, T_dev, (0.0, 0.0, -9.81)) + "\n"
    )
    T = read_aria_mps(tmp_path / "c.csv", T_device_cam=T_device_rgb).Ts_world_cam[0]
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0, 1.55, 0], atol=1e-12)


def test_aria_malformed(tmp_path: Path) -> None:
    T = np.eye(4)
    good = _aria_row(0, T, (0, 0, -9.81))
    (tmp_path / "c.csv").write_text(f"{ARIA_HEADER}\n{good}\n{good.rsplit(',', 3)[0]}\n")
    with pytest.raises(TrajectoryError, match=r"c\.csv:3: .*columns"):
        read_aria_mps(tmp_path / "c.csv")
    (tmp_path / "h.csv").write_text("tracking_timestamp_us,tx_world_device\n0,1\n")
    with pytest.raises(TrajectoryError, match=r"h\.csv:1: .*qw_world_device"):
        read_aria_mps(tmp_path / "h.csv")


def test_euroc_round_trip_scalar_first(tmp_path: Path) -> None:
    t, Ts = _poses()
    t_ns = np.round(t * 1e9).astype(np.int64)
    q = _quat_xyzw(Ts)
    lines = [
        "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], "
        "q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1]"
    ]
    for k in range(len(t)):
        vals = [*Ts[k, :3, 3], q[k, 3], q[k, 0], q[k, 1], q[k, 2], 0.0]
        lines.append(",".join([str(t_ns[k]), *(repr(float(v)) for v in vals)]))
    (tmp_path / "data.csv").write_text("\n".join(lines) + "\n")
    traj = read_euroc(tmp_path / "data.csv", up_axis=None)
    np.testing.assert_allclose(traj.timestamps_s, t_ns * 1e-9, rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.Ts_world_cam, Ts, atol=1e-9)
    z_up = read_euroc(tmp_path / "data.csv")
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    np.testing.assert_allclose(z_up.Ts_world_cam[:, :3, :3], R @ Ts[:, :3, :3], atol=1e-9)
    assert z_up.gravity_aligned and z_up.metric


def test_euroc_malformed(tmp_path: Path) -> None:
    (tmp_path / "d.csv").write_text("#timestamp\n100,0,0,0,1,0,0,0\n1.5,0,0,0,1,0,0,0\n")
    with pytest.raises(TrajectoryError, match=r"d\.csv:3: .*integer of ns"):
        read_euroc(tmp_path / "d.csv")


def _colmap_file(path: Path, names: list[str], Ts_world_cam: np.ndarray) -> None:
    T_cw = invert_transform(Ts_world_cam)
    q = Rotation.from_matrix(T_cw[:, :3, :3]).as_quat()
    lines = ["# Image list with two lines of data per image:", "#   IMAGE_ID, QW, ..."]
    # Written out of order: the reader sorts by name or timestamp.
    for k in reversed(range(len(names))):
        vals = [q[k, 3], q[k, 0], q[k, 1], q[k, 2], *T_cw[k, :3, 3]]
        lines.append(" ".join([str(k + 1), *(repr(float(v)) for v in vals), "1", names[k]]))
        lines.append("" if k % 2 else "12.5 40.0 -1 13.0 41.5 7")
    path.write_text("\n".join(lines) + "\n\n")


def test_colmap_round_trip_regex_and_fps(tmp_path: Path) -> None:
    t, Ts = _poses()
    t_ns = np.round(t * 1e9).astype(np.int64)
    names = [f"frame_{v}.png" for v in t_ns]
    _colmap_file(tmp_path / "images.txt", names, Ts)
    traj = read_colmap_images(
        tmp_path / "images.txt", timestamp_regex=r"frame_(\d+)\.png", timestamp_unit="ns"
    )
    np.testing.assert_allclose(traj.timestamps_s, t_ns * 1e-9, atol=1e-9)
    np.testing.assert_allclose(traj.Ts_world_cam, Ts, atol=1e-9)
    names = [f"img_{k:04d}.jpg" for k in range(len(t))]
    _colmap_file(tmp_path / "images.txt", names, Ts)
    by_order = read_colmap_images(tmp_path / "images.txt", fps=30.0)
    np.testing.assert_allclose(by_order.timestamps_s, np.arange(len(t)) / 30.0)
    np.testing.assert_allclose(by_order.Ts_world_cam, Ts, atol=1e-9)


def test_colmap_malformed(tmp_path: Path) -> None:
    (tmp_path / "images.txt").write_text("# c\n1 1 0 0 0 0 0 0 1 a.png\n\n2 1 0 0 0 0 0\n\n")
    with pytest.raises(TrajectoryError, match=r"images\.txt:4: expected 10 fields"):
        read_colmap_images(tmp_path / "images.txt", fps=10.0)


def test_read_trajectory_dispatch(tmp_path: Path) -> None:
    (tmp_path / "t.txt").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    assert read_trajectory(tmp_path / "t.txt", "tum").num_frames == 2
    # Under the jaxtyping import hook the Literal annotation rejects it first (TypeCheckError).
    with pytest.raises((ValueError, TypeCheckError), match="'kitti'"):
        read_trajectory(tmp_path / "t.txt", "kitti")


def test_interpolate_slerp_lerp_and_range_error() -> None:
    R1 = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    traj = Trajectory(
        np.array([0.0, 2.0]),
        np.stack([np.eye(4), make_transform(R1, np.array([2.0, 0.0, 0.0]))]),
        source="mem",
    )
    mid = traj.interpolate([0.5])
    np.testing.assert_allclose(mid.p_world_cam[0], [0.5, 0, 0], atol=1e-12)
    angle = Rotation.from_matrix(mid.Ts_world_cam[0, :3, :3]).as_rotvec()
    np.testing.assert_allclose(angle, [0, 0, np.pi / 8], atol=1e-12)
    np.testing.assert_allclose(traj.interpolate([0.0, 2.0]).Ts_world_cam, traj.Ts_world_cam)
    with pytest.raises(TrajectoryError, match=r"\[2\.5, 2\.5\] s are outside .*\[0\.0, 2\.0\]"):
        traj.interpolate([2.5])


def test_non_monotonic_timestamps_rejected() -> None:
    with pytest.raises(TrajectoryError, match="increase strictly"):
        Trajectory(np.array([0.0, 1.0, 1.0]), np.broadcast_to(np.eye(4), (3, 4, 4)).copy())
