"""The real-video path: tick scheduling, and ``egopose infer`` end to end on a video the project
renders itself along a known trajectory (camera files and the lens remap: tests/device)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egopose.camera import FisheyeCamera
from egopose.cli import app
from egopose.device import (
    Calibration,
    VideoWriter,
    iter_video,
    tilt_rotation,
    training_camera_poses,
)
from egopose.device.trajectory import Trajectory
from egopose.features.pose_volume import camera_pose_from_head
from egopose.runtime.infer import attitude_note, schedule_ticks
from egopose.runtime.reposition import head_heading
from egopose.skeleton.keypoints import keypoint_index
from egopose.synthesis.video import render_self_video, write_tum

runner = CliRunner()
HEAD = keypoint_index("head")


# -- ticks ------------------------------------------------------------------------------------


def _frames(times: np.ndarray) -> list[tuple[int, float, int]]:
    return [(i, float(t), i) for i, t in enumerate(times)]


def test_ticks_resample_any_frame_rate_to_the_models() -> None:
    sixty = list(schedule_ticks(iter(_frames(np.arange(120) / 60.0)), fps=30.0, start_s=0.0,
                                end_s=10.0))  # fmt: skip
    assert [s[1] for s in sixty] == list(range(0, 120, 2))
    np.testing.assert_allclose([s[0] for s in sixty], np.arange(60) / 30.0, atol=1e-12)
    twenty_five = list(schedule_ticks(iter(_frames(np.arange(50) / 25.0)), fps=30.0,
                                      start_s=0.0, end_s=10.0))  # fmt: skip
    ticks = np.array([s[0] for s in twenty_five])
    assert len(ticks) == 59 and np.all(
        np.abs(np.array([s[2] for s in twenty_five]) - ticks) <= 0.02 + 1e-9
    )
    # Start inside the video, end before its end; a dropped second of frames skips its ticks.
    times = np.delete(np.arange(150) / 30.0, np.arange(60, 90))
    got = list(schedule_ticks(iter(_frames(times)), fps=30.0, start_s=0.5, end_s=4.0))
    assert got[0][0] == pytest.approx(0.5) and got[-1][0] == pytest.approx(4.0)
    assert not any(2.0 + 1e-9 < s[0] < 3.0 - 1e-9 for s in got)
    assert len(got) == 106 - 30
    assert list(schedule_ticks(iter(_frames(times)), fps=30.0, start_s=9.0, end_s=12.0)) == []


# -- end to end -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bundle(
    tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path, tiny_trainer
) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("infer")
    tiny_trainer(tiny_dataset, "shape", root / "shape")
    tiny_trainer(tiny_dataset, "stage1", root / "s1", "--shape-run", str(root / "shape"))
    tiny_trainer(tiny_dataset, "stage2", root / "s2", "--stage1-run", str(root / "s1"))
    v = render_self_video(root / "video", seed=7, max_frames=45, image_size=160, fov_deg=200.0)
    return {"run": root / "s2", "video": v.video, "camera": v.camera,
            "trajectory": v.trajectory, "gt": v.ground_truth, "root": root}  # fmt: skip


def _infer(b: dict[str, Path], out: Path, *extra: str) -> object:
    args = ["infer", "--video", str(b["video"]), "--camera", str(b["camera"]),
            "--run", str(b["run"]), "--out", str(out), "--no-progress", *extra]  # fmt: skip
    return runner.invoke(app, args)


def test_the_bundle_truth_holds_the_wearers_mask_in_the_videos_pixels(
    bundle: dict[str, Path],
) -> None:
    """ground_truth.npz's mask_bits: one packed (H, W) mask per frame, in the video's lens."""
    from egopose.synthesis.storage import unpack_masks

    camera = FisheyeCamera.from_dict(json.loads(bundle["camera"].read_text()))
    gt = np.load(bundle["gt"])
    assert gt["mask_bits"].shape == (45, (160 * 160 + 7) // 8)
    masks = unpack_masks(gt["mask_bits"], camera.height, camera.width)
    assert not (masks & ~camera.valid_mask()).any()  # only inside the image circle
    fg = masks.mean(axis=(1, 2))
    assert 0.01 < fg.mean() < 0.6, fg.mean()
    # The wearer's body is below the eyes: most of it in the lower half of the frame.
    lower = masks[:, camera.height // 2 :].sum()
    assert lower > 3 * masks[:, : camera.height // 2].sum()


def test_infer_end_to_end_on_a_self_rendered_video(bundle: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    r = _infer(bundle, out, *traj, "--time-offset-s", "1000")
    assert r.exit_code == 0, r.output
    gt = np.load(bundle["gt"])
    rows = [json.loads(line) for line in (out / "poses.jsonl").read_text().splitlines()]
    npz = np.load(out / "poses.npz")
    n = len(gt["timestamps_s"])
    assert len(rows) == n == len(npz["timestamps_s"]) == 45
    np.testing.assert_allclose(npz["timestamps_s"], gt["timestamps_s"], atol=1e-9)
    assert npz["video_frame"].tolist() == list(range(n))
    # The pose at each tick is the ground-truth camera (TUM at 90 Hz, 9 decimals).
    np.testing.assert_allclose(npz["T_world_cam"], gt["Ts_world_cam"], atol=2e-6)
    # Statuses: warming up until the 30-frame window is full, then ok.
    status = npz["status"].tolist()
    assert status[:29] == ["warming_up"] * 29 and set(status[29:]) == {"ok"}
    assert rows[0]["status"] == "warming_up" and rows[-1]["valid"] is True
    last = np.array(rows[-1]["keypoints_world_m"])
    np.testing.assert_allclose(last, npz["keypoints_world_m"][-1], atol=1e-6)
    # Global repositioning: world keypoints are the body pose under T_world_body; the predicted
    # eye point lands on the tracked camera; the predicted heading is the camera's.
    Tb = npz["T_world_body"]
    kp_w = np.einsum("nij,nkj->nki", Tb[:, :3, :3], npz["keypoints_body_m"]) + Tb[:, None, :3, 3]
    np.testing.assert_allclose(kp_w, npz["keypoints_world_m"], atol=1e-9)
    offsets = json.loads((bundle["run"] / "config.json").read_text())
    s1 = json.loads((bundle["root"] / "s1" / "config.json").read_text())
    h2c = torch.tensor(s1["dataset"]["head_to_camera_m"], dtype=torch.float64)
    R, p = camera_pose_from_head(torch.from_numpy(npz["keypoints_body_m"][:, HEAD]),
                                 torch.from_numpy(npz["f_body"]), torch.from_numpy(npz["u_body"]),
                                 h2c)  # fmt: skip
    eye = np.einsum("nij,nj->ni", Tb[:, :3, :3], p.numpy()) + Tb[:, :3, 3]
    # The estimator places the eye from stage 1's head keypoint; stage 2 refines the keypoints
    # (here by well under a centimetre), so the refined head gives the eye to that accuracy.
    np.testing.assert_allclose(eye, gt["Ts_world_cam"][:, :3, 3], atol=0.01)
    f_world = np.einsum("nij,nj->ni", Tb[:, :3, :3], npz["f_body"])
    u_world = np.einsum("nij,nj->ni", Tb[:, :3, :3], npz["u_body"])
    for k in range(n):
        T = gt["Ts_world_cam"][k]
        assert head_heading(f_world[k], u_world[k]) == pytest.approx(
            head_heading(T[:3, 2], -T[:3, 1]), abs=1e-6
        )
    assert offsets["stage"] == "stage2"
    # Outputs a person looks at.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == n and summary["remap"]["coverage"] > 0.99
    assert summary["status_counts"] == {"ok": n - 29, "warming_up": 29, "reset_jump": 0,
                                        "reset_gap": 0, "tracking_lost": 0, "trajectory_gap": 0,
                                        "video_missing": 0}  # fmt: skip
    assert summary["warnings"] == [] and "warning:" not in r.output
    assert summary["stream_config"]["smoothing"]["latency_frames"] == 1  # the lookahead
    assert summary["attitude"] == {
        "used": False,
        "why": "the run was trained without the attitude input",
    }
    assert "attitude off (the run was trained without the attitude input)" in r.output
    overlay = list(iter_video(out / "overlay.mp4"))
    assert len(overlay) == n and overlay[0][2].shape == (64, 128, 3)
    assert len(list((out / "preview").glob("overlay_*.png"))) == 6
    assert (out / "trajectory.png").stat().st_size > 10_000


def test_infer_with_a_calibration_equals_infer_in_our_world(
    bundle: dict[str, Path], tmp_path: Path
) -> None:
    """A monocular-SLAM-like world (rotated, scaled, shifted) plus the calibration that undoes
    it gives the same poses as the metric +y-up trajectory."""
    gt = np.load(bundle["gt"])
    Ts = gt["Ts_world_cam"]
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    s, t = 0.37, np.array([1.5, -2.0, 0.7])
    S = np.eye(4)
    S[:3, :3], S[:3, 3] = s * R, t  # p_slam = s R p_ours + t
    slam = Ts.copy()
    slam[:, :3, :3] = R @ Ts[:, :3, :3]
    slam[:, :3, 3] = Ts[:, :3, 3] @ (s * R).T + t
    write_tum(tmp_path / "slam.txt", gt["timestamps_s"], slam)
    cal = Calibration(
        up_world=R[:, 1], scale=1.0 / s, height_m=1.70, height_traj=1.70 * s,
        standing_cam_height_m=1.585, floor_point_world=t, floor_normal_world=R[:, 1],
        T_ours_slam=np.linalg.inv(S), height_source="given", squat_drop_ratio=0.4019,
        segment_s=(1000.0, 1001.0),
    )  # fmt: skip
    (tmp_path / "cal.json").write_text(cal.to_json())
    a, b = tmp_path / "a", tmp_path / "b"
    r = _infer(bundle, a, "--trajectory", str(tmp_path / "slam.txt"), "--time-offset-s", "1000",
               "--calibration", str(tmp_path / "cal.json"), "--no-overlay")  # fmt: skip
    assert r.exit_code == 0, r.output
    r = _infer(bundle, b, "--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y",
               "--time-offset-s", "1000", "--no-overlay", "--max-frames", "45")  # fmt: skip
    assert r.exit_code == 0, r.output
    pa, pb = np.load(a / "poses.npz"), np.load(b / "poses.npz")
    np.testing.assert_allclose(pa["T_world_cam"][:, :3, 3], gt["Ts_world_cam"][:, :3, 3], atol=1e-5)
    np.testing.assert_allclose(pa["keypoints_world_m"], pb["keypoints_world_m"], atol=1e-4)
    # Without the calibration that world is refused with a pointer to egopose calibrate.
    r = _infer(bundle, tmp_path / "c", "--trajectory", str(tmp_path / "slam.txt"),
               "--time-offset-s", "1000")  # fmt: skip
    assert r.exit_code == 1 and "egopose calibrate" in r.output


def test_infer_errors(bundle: dict[str, Path], tmp_path: Path) -> None:
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    r = _infer(bundle, tmp_path / "a", *traj)  # video at 0 s, trajectory at 1000 s
    assert r.exit_code == 1 and "do not overlap" in r.output and "1000" in r.output
    wrong = tmp_path / "cam.json"
    wrong.write_text(json.dumps(FisheyeCamera.from_fov(200, 200, 180.0).to_dict()))
    args = ["infer", "--video", str(bundle["video"]), "--camera", str(wrong),
            "--run", str(bundle["run"]), "--out", str(tmp_path / "b"), *traj]  # fmt: skip
    r = runner.invoke(app, args)
    assert r.exit_code == 1 and "160x160" in r.output and "200x200" in r.output
    assert not (tmp_path / "b" / "poses.jsonl").exists()


def test_infer_with_a_tilted_camera_estimates_in_the_training_camera(
    bundle: dict[str, Path], tmp_path: Path
) -> None:
    """A camera JSON with R_train_cam: the remap turns the rays and the poses are the training
    camera's, ``T_world_cam @ T_cam_train`` (--camera-tilt-deg too: tests/commands)."""
    R = tilt_rotation(15.0)
    tilted = tmp_path / "tilted.json"
    tilted.write_text(json.dumps({**json.loads(bundle["camera"].read_text()),
                                  "R_train_cam": R.tolist()}))  # fmt: skip
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y",
            "--time-offset-s", "1000", "--max-frames", "2", "--no-overlay"]  # fmt: skip
    args = ["infer", "--video", str(bundle["video"]), "--run", str(bundle["run"]), *traj]
    r = runner.invoke(app, [*args, "--camera", str(tilted), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    npz, gt = np.load(tmp_path / "a" / "poses.npz"), np.load(bundle["gt"])
    want = training_camera_poses(gt["Ts_world_cam"][:2], R)
    np.testing.assert_allclose(npz["T_world_cam"], want, atol=2e-6)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    np.testing.assert_allclose(summary["R_train_cam"], R, atol=1e-6)
    assert 0.5 < summary["remap"]["coverage"] < 0.99  # the 200 deg lens, turned 15 deg, sees less
    r = runner.invoke(app, [*args, "--camera", str(tilted), "--out", str(tmp_path / "c"),
                            "--camera-tilt-deg", "15"])  # fmt: skip
    assert r.exit_code == 2 and "already gives R_train_cam" in r.output


def test_rerun_recording(bundle: dict[str, Path], tmp_path: Path) -> None:
    """The optional Rerun recording (the viz extra): a readable .rrd with the entities."""
    pytest.importorskip("rerun")
    import shutil
    import subprocess

    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    rrd = tmp_path / "rec.rrd"
    r = _infer(bundle, tmp_path / "o", *traj, "--time-offset-s", "1000", "--max-frames", "35",
               "--rerun", str(rrd))  # fmt: skip
    assert r.exit_code == 0, r.output
    assert rrd.stat().st_size > 10_000
    exe = shutil.which("rerun") or str(Path(__import__("sys").executable).parent / "rerun")
    if Path(exe).exists():
        text = subprocess.run([exe, "rrd", "print", str(rrd)], capture_output=True, text=True)
        if text.returncode == 0:
            for entity in ("world/camera", "world/skeleton", "world/path", "overlay"):
                assert entity in text.stdout, entity


# -- faults are flagged, per frame (docs/reliability.md, "The real-video path") ----------------


def test_a_trajectory_hole_is_flagged_not_interpolated(
    bundle: dict[str, Path], tmp_path: Path
) -> None:
    """A 4 s video and a 30 Hz trajectory with no sample strictly between 1001 s and 1003 s:
    the 59 ticks inside are trajectory_gap (no pose), the estimator restarts after the hole."""
    n = 120
    rng = np.random.default_rng(0)
    with VideoWriter(tmp_path / "v.mkv", 30.0, (160, 160)) as w:
        for _ in range(n):
            w.write(rng.integers(0, 255, (160, 160, 3), dtype=np.uint8))
    T0 = np.load(bundle["gt"])["Ts_world_cam"][0]
    t = 1000.0 + np.arange(n) / 30.0
    Ts = np.repeat(T0[None], n, 0)
    Ts[:, 0, 3] += 0.1 * (t - 1000.0)  # walking slowly along x
    keep = (t <= 1001.0 + 1e-9) | (t >= 1003.0 - 1e-9)
    write_tum(tmp_path / "hole.txt", t[keep], Ts[keep])
    # The stage-1 run: the statuses do not depend on the stage, and it is 3x cheaper per frame.
    b = {**bundle, "video": tmp_path / "v.mkv", "run": bundle["root"] / "s1"}
    out = tmp_path / "out"
    r = _infer(b, out, "--trajectory", str(tmp_path / "hole.txt"), "--metric", "--up-axis", "y",
               "--time-offset-s", "1000", "--no-overlay")  # fmt: skip
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    npz = np.load(out / "poses.npz")
    rows = [json.loads(line) for line in (out / "poses.jsonl").read_text().splitlines()]
    gap = npz["status"] == "trajectory_gap"
    assert summary["status_counts"]["trajectory_gap"] == int(gap.sum()) == 59
    assert npz["video_frame"][gap].tolist() == list(range(31, 90))
    assert np.isnan(npz["T_world_cam"][gap]).all() and np.isnan(npz["keypoints_world_m"][gap]).all()
    assert all(rows[k]["T_world_cam"] == [[None] * 4] * 4 for k in np.flatnonzero(gap))
    assert np.isfinite(npz["T_world_cam"][~gap]).all()
    assert npz["status"][90] == "reset_gap" and summary["status_counts"]["reset_gap"] >= 1
    assert summary["trajectory"]["holes_s"] == [[1001.0, 1003.0]]
    assert summary["trajectory"]["max_gap_s"] == pytest.approx(1.0)
    assert "warning: the trajectory has 1 hole(s) longer than 1 s" in r.output
    assert "59 frame(s) marked trajectory_gap" in r.output
    # A threshold above the hole interpolates across it, as before.
    r = _infer(b, tmp_path / "o2", "--trajectory", str(tmp_path / "hole.txt"), "--metric",
               "--up-axis", "y", "--time-offset-s", "1000", "--no-overlay", "--max-frames", "40",
               "--max-trajectory-gap-s", "3")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "trajectory_gap" not in set(np.load(tmp_path / "o2" / "poses.npz")["status"].tolist())


def test_a_video_that_ends_before_the_trajectory(bundle: dict[str, Path], tmp_path: Path) -> None:
    gt = np.load(bundle["gt"])
    t = np.concatenate([gt["timestamps_s"], gt["timestamps_s"][-1] + np.arange(1, 16) / 30.0])
    Ts = np.concatenate([gt["Ts_world_cam"], np.repeat(gt["Ts_world_cam"][-1:], 15, 0)])
    write_tum(tmp_path / "long.txt", t, Ts)
    out = tmp_path / "out"
    r = _infer(bundle, out, "--trajectory", str(tmp_path / "long.txt"), "--metric", "--up-axis",
               "y", "--time-offset-s", "1000")  # fmt: skip
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    npz = np.load(out / "poses.npz")
    assert summary["status_counts"]["video_missing"] == 15 and summary["ticks"] == 60
    assert npz["status"][45:].tolist() == ["video_missing"] * 15
    assert npz["video_frame"][45:].tolist() == [-1] * 15
    np.testing.assert_allclose(npz["timestamps_s"][45:], t[45:], atol=1e-6)
    assert np.isnan(npz["keypoints_world_m"][45:]).all()
    assert "warning: the video ends" in r.output and "15 frame(s) marked video_missing" in r.output
    assert len(list(iter_video(out / "overlay.mp4"))) == 45


def test_a_lens_that_covers_little_is_warned_none_refused(
    bundle: dict[str, Path], tmp_path: Path
) -> None:
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y",
            "--time-offset-s", "1000", "--no-overlay", "--max-frames", "3"]  # fmt: skip
    narrow = FisheyeCamera.from_fov(160, 160, 90.0).to_dict()
    (tmp_path / "narrow.json").write_text(json.dumps(narrow))
    r = _infer({**bundle, "camera": tmp_path / "narrow.json"}, tmp_path / "a", *traj)
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["remap"]["coverage"] < 0.5
    assert "warning: the video's lens fills only" in r.output
    off = {**narrow, "cx": 5000.0}
    (tmp_path / "off.json").write_text(json.dumps(off))
    r = _infer({**bundle, "camera": tmp_path / "off.json"}, tmp_path / "b", *traj)
    assert r.exit_code == 1 and "error:" in r.output and "sees none" in r.output


def test_stream_warnings_name_a_video_shorter_than_its_header() -> None:
    from egopose.runtime.stream_config import STATUSES
    from egopose.runtime.video_faults import missing_ticks, stream_warnings

    counts = dict.fromkeys(STATUSES, 0)
    lines = stream_warnings(counts, np.zeros((0, 2)), 1.0, [40, 0.0, 1.3, 0],
                            {"frames": 45}, False, 0.0)  # fmt: skip
    assert lines == ["the video decoded 40 of the 45 frames its header says "
                     "(a truncated or damaged file?)"]  # fmt: skip
    np.testing.assert_allclose(missing_ticks(1.0, 1.1, 30.0, None), 1.0 + np.arange(1, 4) / 30)
    assert len(missing_ticks(1.0, 2.0, 30.0, 5)) == 5


def test_the_summary_says_where_gravity_comes_from() -> None:
    traj = Trajectory(
        np.arange(3.0), np.tile(np.eye(4), (3, 1, 1)), source="aria:x.csv", metric=True,
        gravity_aligned=True,
    )  # fmt: skip
    assert attitude_note(False, traj, None)["used"] is False
    note = attitude_note(True, traj, None)
    assert note == {
        "used": True,
        "gravity_from": "the trajectory's own gravity-aligned world (aria:x.csv)",
    }


def test_infer_without_the_smoothers_lookahead(bundle: dict[str, Path], tmp_path: Path) -> None:
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    common = [*traj, "--time-offset-s", "1000", "--no-overlay", "--max-frames", "12"]
    a, b = tmp_path / "lookahead", tmp_path / "none"
    assert _infer(bundle, a, *common).exit_code == 0
    r = _infer(bundle, b, *common, "--smooth-latency-frames", "0")
    assert r.exit_code == 0, r.output
    assert "latency_frames=0" in r.output
    ka, kb = (np.load(d / "poses.npz")["keypoints_body_m"] for d in (a, b))
    assert ka.shape == kb.shape == (12, 17, 3)
    np.testing.assert_array_equal(ka[0] == kb[0], np.zeros_like(ka[0], bool))  # (3 x0 + x1) / 4
    np.testing.assert_allclose(ka[1:-1], (kb[:-2] + 2 * kb[1:-1] + kb[2:]) / 4, atol=1e-9)
    bad = _infer(bundle, tmp_path / "bad", *common, "--smooth-latency-frames", "2")
    assert bad.exit_code == 2 and "--smooth-latency-frames" in bad.output
