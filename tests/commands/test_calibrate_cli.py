"""``egopose calibrate``: prints and saves the calibration of a TUM stand-then-squat trajectory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from egopose.camera.rig import head_camera
from egopose.cli import app
from egopose.device import Calibration, Trajectory, calibrate_squat, tilt_rotation
from egopose.motion import ActionSpec, generate_script
from egopose.skeleton.body import body_poses

runner = CliRunner()


def _write_tum(
    path: Path, seed: int = 3, scale: float = 0.4, tilt_deg: float = 0.0
) -> tuple[Trajectory, float]:
    """A stand-then-squat head camera in a rotated, scaled, shifted world (of a camera tilted
    ``tilt_deg`` down from the head camera)."""
    motion = generate_script([ActionSpec("idle", 3.0), ActionSpec("squat", 4.0)], seed=seed)
    cam = head_camera(body_poses(motion))
    R = Rotation.from_euler("xyz", [30.0, -50.0, 110.0], degrees=True).as_matrix()
    Ts = cam.Ts_world_cam.copy()
    Ts[:, :3, :3] = Ts[:, :3, :3] @ tilt_rotation(tilt_deg)  # T_world_cam = T_world_head_cam @ R
    Ts[:, :3, :3] = R @ Ts[:, :3, :3]
    Ts[:, :3, 3] = scale * Ts[:, :3, 3] @ R.T + [1.0, -2.0, 0.5]
    t = 100.0 + np.arange(cam.num_frames) / cam.fps
    q = Rotation.from_matrix(Ts[:, :3, :3]).as_quat()
    rows = [" ".join(f"{v:.12f}" for v in (t[k], *Ts[k, :3, 3], *q[k])) for k in range(len(t))]
    path.write_text("# t tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n")
    return Trajectory(t, Ts), R[:, 1]


def test_calibrate_prints_and_saves(tmp_path: Path) -> None:
    traj, up_true = _write_tum(tmp_path / "cam.txt")
    out = tmp_path / "cal" / "calibration.json"
    args = ["calibrate", "--trajectory", str(tmp_path / "cam.txt"), "--format", "tum"]
    res = runner.invoke(app, [*args, "--segment", "100", "107", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "up_world:" in res.output and "height_m: 1.7000 (assumed)" in res.output
    cal = Calibration.from_json(out.read_text())
    expected = calibrate_squat(traj, 100.0, 107.0)
    np.testing.assert_allclose(cal.up_world, expected.up_world, atol=1e-9)
    assert cal.scale == np.float64(expected.scale) or abs(cal.scale / expected.scale - 1) < 1e-9
    assert np.degrees(np.arccos(cal.up_world @ up_true)) < 4.0
    assert json.loads(out.read_text())["height_source"] == "assumed"


def test_calibrate_reports_bad_input(tmp_path: Path) -> None:
    _write_tum(tmp_path / "cam.txt")
    cam = ["calibrate", "--trajectory", str(tmp_path / "cam.txt")]
    res = runner.invoke(app, [*cam, "--format", "kitti", "--segment", "0", "1"])
    assert res.exit_code == 2 and "invalid value for '--format'" in res.output
    res = runner.invoke(app, [*cam, "--format", "tum", "--segment", "104.5", "107"])
    assert res.exit_code == 1 and "does not start standing" in res.output
    (tmp_path / "bad.txt").write_text("0 0 0 0 0 0 0 1\n1 0 0\n")
    bad = ["calibrate", "--trajectory", str(tmp_path / "bad.txt"), "--format", "tum"]
    res = runner.invoke(app, [*bad, "--segment", "0", "1"])
    assert res.exit_code == 1 and "bad.txt:2: expected 8 values" in res.output


def test_floor_only_on_an_aria_trajectory(tmp_path: Path) -> None:
    header = (
        "graph_uid,tracking_timestamp_us,utc_timestamp_ns,tx_world_device,ty_world_device,"
        "tz_world_device,qx_world_device,qy_world_device,qz_world_device,qw_world_device,"
        "gravity_x_world,gravity_y_world,gravity_z_world"
    )
    # Standing still 1.60 m above an Aria world's z = 0.5 plane, looking along world +x.
    R_zup_look_x = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    q = Rotation.from_matrix(R_zup_look_x).as_quat()
    rows = [
        f"g,{k * 33333},-1,0.2,0.1,{0.5 + 1.6 + 0.001 * (k % 3)},"
        f"{q[0]},{q[1]},{q[2]},{q[3]},0,0,-9.81"
        for k in range(40)
    ]
    path = tmp_path / "closed_loop_trajectory.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    out = tmp_path / "floor.json"
    res = runner.invoke(
        app,
        [
            "calibrate", "--trajectory", str(path), "--format", "aria", "--segment", "0", "1",
            "--floor-only", "--height-m", "1.716", "--out", str(out),
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    cal = Calibration.from_json(out.read_text())
    assert cal.height_source == "standing"
    assert cal.standing_cam_height_m == pytest.approx(1.6, abs=1e-3)  # 1.716 * 1.585 / 1.70
    assert cal.floor_point_world[1] == pytest.approx(0.501, abs=1e-3)  # Aria z -> our y


def test_calibrate_undoes_a_tilted_camera(tmp_path: Path) -> None:
    """The camera's image-up is an up cue: a camera pitched 30 deg down biases it, unless the
    tilt is given (--camera-tilt-deg, or R_train_cam in --camera)."""
    _, up_true = _write_tum(tmp_path / "level.txt")
    _write_tum(tmp_path / "tilted.txt", tilt_deg=30.0)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"model": "equidistant", "width": 64, "height": 64, "fx": 20.0,
                               "fy": 20.0, "cx": 31.5, "cy": 31.5,
                               "R_train_cam": tilt_rotation(30.0).tolist()}))  # fmt: skip
    ups = {}
    for name, file, extra in (("level", "level.txt", []),
                              ("tilted", "tilted.txt", []),
                              ("option", "tilted.txt", ["--camera-tilt-deg", "30"]),
                              ("file", "tilted.txt", ["--camera", str(cam)])):  # fmt: skip
        out = tmp_path / f"{name}.json"
        args = ["calibrate", "--trajectory", str(tmp_path / file), "--format", "tum"]
        res = runner.invoke(app, [*args, "--segment", "100", "107", "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        ups[name] = Calibration.from_json(out.read_text()).up_world
    np.testing.assert_allclose(ups["option"], ups["level"], atol=1e-6)
    np.testing.assert_allclose(ups["file"], ups["level"], atol=1e-6)
    assert np.degrees(np.arccos(ups["level"] @ up_true)) < 4.0
    assert np.degrees(np.arccos(np.clip(ups["tilted"] @ ups["level"], -1, 1))) > 5.0
