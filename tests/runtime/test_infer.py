"""The real-video path: camera files, lens remap, tick scheduling, and ``egopose infer`` end to
end on a video the project renders itself along a known trajectory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egopose.camera import FisheyeCamera
from egopose.cli import app
from egopose.features.pose_volume import camera_pose_from_head
from egopose.runtime.calibration import Calibration
from egopose.runtime.infer import schedule_ticks
from egopose.runtime.streaming import head_heading
from egopose.runtime.video import CameraFileError, LensRemap, iter_video, read_camera_json
from egopose.skeleton.keypoints import keypoint_index
from egopose.synthesis.video import render_self_video, write_tum

runner = CliRunner()
HEAD = keypoint_index("head")


# -- camera files -----------------------------------------------------------------------------


def test_camera_json_in_three_spellings(tmp_path: Path) -> None:
    cam = FisheyeCamera(640, 480, 200.0, 201.0, 319.5, 239.0, (0.01, -0.002, 0.0, 0.0), 190.0)
    ours = tmp_path / "ours.json"
    ours.write_text(json.dumps(cam.to_dict()))
    K, D = cam.to_opencv()
    ocv = tmp_path / "opencv.json"
    ocv.write_text(json.dumps({"model": "opencv_fisheye", "width": 640, "height": 480,
                               "K": K.tolist(), "D": D.tolist(), "fov_deg": 190.0}))  # fmt: skip
    for path in (ours, ocv):
        got = read_camera_json(path)
        assert got.to_dict() == cam.to_dict()
    eq = tmp_path / "eq.json"
    eq.write_text(json.dumps({"model": "equidistant", "width": 256, "height": 256, "fx": 81.5,
                              "fy": 81.5, "cx": 127.5, "cy": 127.5}))  # fmt: skip
    got = read_camera_json(eq)
    assert got.k == (0.0, 0.0, 0.0, 0.0) and got.fov_deg == 180.0 and got.fx == 81.5


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", r"bad\.json:1: not JSON"),
        ('{"model": "pinhole"}', r"bad\.json: field 'model' is 'pinhole'"),
        ('{"model": "opencv_fisheye", "width": 4, "height": 4, "K": [[1,0,0],[0,1,0],[0,0,1]]}',
         r"bad\.json: missing field\(s\) \['D'\]"),
        ('{"model": "equidistant", "width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1,'
         ' "skew": 0}', r"bad\.json: unknown field\(s\) \['skew'\]"),
    ],
)  # fmt: skip
def test_camera_json_errors_name_the_file_and_field(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(CameraFileError, match=match):
        read_camera_json(path)


# -- lens remap -------------------------------------------------------------------------------


def _sphere_image(camera: FisheyeCamera) -> np.ndarray:
    """An image of a smooth pattern fixed to ray directions (so any lens sees the same scene)."""
    d = camera.pixel_rays()
    img = np.stack([np.sin(2.0 * d[..., 0]), np.cos(3.0 * d[..., 1]), d[..., 2]], -1)
    img = (0.5 + 0.4 * img) * camera.valid_mask()[..., None]
    return (255.0 * img).astype(np.float32)


@pytest.mark.parametrize(
    "source",
    [
        FisheyeCamera.from_fov(384, 384, 200.0),
        FisheyeCamera(640, 480, 150.0, 150.0, 321.0, 238.5, (0.02, -0.01, 0.003, 0.0), 200.0),
        FisheyeCamera.from_fov(1024, 1024, 190.0),  # dense: area-averaged first
    ],
)
def test_remap_shows_the_same_scene_as_the_target_lens(source: FisheyeCamera) -> None:
    target = FisheyeCamera.from_fov(256, 256, 180.0)
    remap = LensRemap.between(source, target)
    assert remap.coverage == pytest.approx(1.0, abs=2e-3)
    assert remap.prescale == (3 if source.width == 1024 else 1)  # floor(308.8 / 81.5)
    got = remap(_sphere_image(source))
    want = _sphere_image(target)
    inner = target.theta_of_pixels() < np.radians(85.0)
    err = np.abs(got - want)[inner]
    assert err.mean() < 1.0 and np.percentile(err, 99) < 4.0  # of 255
    outside = ~target.valid_mask()
    assert np.all(got[outside] == 0)
    with pytest.raises(ValueError, match="source camera is"):
        remap(np.zeros((10, 10, 3), np.uint8))


def test_remap_of_a_narrow_lens_leaves_the_unseen_rim_black() -> None:
    source = FisheyeCamera.from_fov(300, 300, 120.0)
    target = FisheyeCamera.from_fov(128, 128, 180.0)
    remap = LensRemap.between(source, target)
    # The 120 deg lens sees the cap theta <= 60 deg of the target's hemisphere.
    theta = target.theta_of_pixels()[target.valid_mask()]
    assert remap.coverage == pytest.approx(float(np.mean(theta <= np.radians(60.0))), abs=0.01)
    out = remap(np.full((300, 300, 3), 200, np.uint8))
    assert out[64, 64].tolist() == [200, 200, 200] and out[64, 2].tolist() == [0, 0, 0]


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


def test_infer_end_to_end_on_a_self_rendered_video(bundle: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    r = _infer(bundle, out, *traj, "--time-offset", "1000")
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
                                        "reset_gap": 0, "tracking_lost": 0}  # fmt: skip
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
    r = _infer(bundle, a, "--trajectory", str(tmp_path / "slam.txt"), "--time-offset", "1000",
               "--calibration", str(tmp_path / "cal.json"), "--no-overlay")  # fmt: skip
    assert r.exit_code == 0, r.output
    r = _infer(bundle, b, "--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y",
               "--time-offset", "1000", "--no-overlay", "--max-frames", "45")  # fmt: skip
    assert r.exit_code == 0, r.output
    pa, pb = np.load(a / "poses.npz"), np.load(b / "poses.npz")
    np.testing.assert_allclose(pa["T_world_cam"][:, :3, 3], gt["Ts_world_cam"][:, :3, 3], atol=1e-5)
    np.testing.assert_allclose(pa["keypoints_world_m"], pb["keypoints_world_m"], atol=1e-4)
    # Without the calibration that world is refused with a pointer to egopose calibrate.
    r = _infer(bundle, tmp_path / "c", "--trajectory", str(tmp_path / "slam.txt"),
               "--time-offset", "1000")  # fmt: skip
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


def test_rerun_recording(bundle: dict[str, Path], tmp_path: Path) -> None:
    """The optional Rerun recording (the viz extra): a readable .rrd with the entities."""
    pytest.importorskip("rerun")
    import shutil
    import subprocess

    traj = ["--trajectory", str(bundle["trajectory"]), "--metric", "--up-axis", "y"]
    rrd = tmp_path / "rec.rrd"
    r = _infer(bundle, tmp_path / "o", *traj, "--time-offset", "1000", "--max-frames", "35",
               "--rerun", str(rrd))  # fmt: skip
    assert r.exit_code == 0, r.output
    assert rrd.stat().st_size > 10_000
    exe = shutil.which("rerun") or str(Path(__import__("sys").executable).parent / "rerun")
    if Path(exe).exists():
        text = subprocess.run([exe, "rrd", "print", str(rrd)], capture_output=True, text=True)
        if text.returncode == 0:
            for entity in ("world/camera", "world/skeleton", "world/path", "overlay"):
                assert entity in text.stdout, entity
