"""``egopose show mask``: a user's frame (an image, or a frame of a video) from an OCamCalib lens,
tilted, remapped into the training camera; the saved mask is the shape net's on that frame."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from egopose.cli import app
from egopose.device import LensRemap, VideoWriter, read_camera_json, tilt_rotation
from egopose.runs import CONFIG_NAME, MODEL_NAME, load_run_shape_net, read_tensors, sha256_file
from egopose.runs.inputs import resize_rgb
from egopose.runs.tensors import save_tensors_atomic
from egopose.runtime.frame_mask import shape_net_mask
from egopose.runtime.streaming import image_to_tensor

runner = CliRunner()
W, H = 96, 80
OCAM = {
    "model": "ocamcalib",
    "width": W,
    "height": H,
    "cx": 47.5,
    "cy": 39.5,
    "poly": [-30.0, 0.0, 0.01875],
    "fov_deg": 190.0,
}  # fmt: skip  (θ = 90° at ρ = 40 px)


def _frame(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    img = [128 + 100 * np.sin(u / (5 + 3 * rng.random()) + v / (7 + rng.random())) for _ in "rgb"]
    return np.clip(np.stack(img, -1), 0, 255).astype(np.uint8)


def _centre_the_logits(run: Path, camera: Path) -> None:
    """Shift the shape net's last bias so that half of the test frame's pixels are foreground
    (a net trained one step predicts none), and record the new weights' sha256 in the run."""
    shape = load_run_shape_net(run)
    remap = LensRemap.between(read_camera_json(camera), shape.camera, tilt_rotation(20.0))
    rgb = image_to_tensor(remap(_frame(0)), shape.camera.height, shape.camera.width)
    with torch.no_grad():
        median = float(shape.net(resize_rgb(rgb, shape.net.cfg.image_size)).median())
    last = [name for name, m in shape.net.named_modules()
            if isinstance(m, torch.nn.Conv2d) and m.out_channels == 1][-1]  # fmt: skip
    weights = read_tensors(run / MODEL_NAME)
    weights[f"{last}.bias"] = weights[f"{last}.bias"] - median
    save_tensors_atomic(run / MODEL_NAME, weights, step=1)
    config = json.loads((run / CONFIG_NAME).read_text())
    config["weights_sha256"] = sha256_file(run / MODEL_NAME)
    (run / CONFIG_NAME).write_text(json.dumps(config))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path, tiny_trainer) -> dict:
    root = tmp_path_factory.mktemp("show_mask")
    cam = root / "cam.json"
    cam.write_text(json.dumps(OCAM))
    tiny_trainer(tiny_dataset, "shape", root / "shape", steps=1)
    _centre_the_logits(root / "shape", cam)
    tiny_trainer(tiny_dataset, "stage1", root / "s1", "--shape-run", str(root / "shape"), steps=1)
    image = root / "frame.png"
    cv2.imwrite(str(image), cv2.cvtColor(_frame(0), cv2.COLOR_RGB2BGR))
    return {"shape": root / "shape", "stage1": root / "s1", "camera": cam, "image": image}


def _expected_mask(run: Path, camera: Path, frame: np.ndarray, tilt_deg: float) -> np.ndarray:
    shape = load_run_shape_net(run)
    remap = LensRemap.between(read_camera_json(camera), shape.camera, tilt_rotation(tilt_deg))
    return np.where(shape_net_mask(shape.net, remap(frame), shape.camera), 255, 0)


def _show(runs: dict, source: Path, out: Path, *extra: str, run: str = "shape") -> object:
    args = ["show", "mask", str(source), "--camera", str(runs["camera"]), "--run",
            str(runs[run]), "--out", str(out), *extra]  # fmt: skip
    return runner.invoke(app, args)


def test_show_mask_saves_the_shape_nets_mask_of_the_remapped_frame(
    runs: dict, tmp_path: Path
) -> None:
    out, mask_png = tmp_path / "fig.png", tmp_path / "masks" / "mask.png"
    r = _show(runs, runs["image"], out, "--save-mask", str(mask_png), "--camera-tilt-deg", "20")
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "remap coverage" in r.output
    saved = cv2.imread(str(mask_png), cv2.IMREAD_UNCHANGED)
    image_size = json.loads((runs["shape"] / "config.json").read_text())["model"]["image_size"]
    assert saved.shape == (image_size, image_size) == (128, 128) and saved.dtype == np.uint8
    assert set(np.unique(saved)) == {0, 255} and 0.3 < (saved > 0).mean() < 0.7
    np.testing.assert_array_equal(saved, _expected_mask(runs["shape"], runs["camera"],
                                                        _frame(0), 20.0))  # fmt: skip
    # A tilt changes what the net sees; a stage-1 run gives its shape run's mask.
    level = _expected_mask(runs["shape"], runs["camera"], _frame(0), 0.0)
    assert np.mean(level != saved) > 0.01
    via_stage1 = tmp_path / "s1.png"
    r = _show(runs, runs["image"], tmp_path / "fig1.png", "--save-mask", str(via_stage1),
              "--camera-tilt-deg", "20", run="stage1")  # fmt: skip
    assert r.exit_code == 0, r.output
    np.testing.assert_array_equal(cv2.imread(str(via_stage1), cv2.IMREAD_UNCHANGED), saved)
    fig = cv2.imread(str(out))
    assert fig.shape == (560, 1100, 3) and fig.std() > 10


def test_show_mask_of_a_video_frame_and_a_missing_one(runs: dict, tmp_path: Path) -> None:
    video = tmp_path / "clip.mkv"
    with VideoWriter(video, 30.0, (W, H)) as writer:
        for k in range(3):
            writer.write(_frame(k))
    mask_png = tmp_path / "m2.png"
    r = _show(runs, video, tmp_path / "f.png", "--frame-index", "2", "--save-mask", str(mask_png))
    assert r.exit_code == 0, r.output
    want = _expected_mask(runs["shape"], runs["camera"], _frame(2), 0.0)
    np.testing.assert_array_equal(cv2.imread(str(mask_png), cv2.IMREAD_UNCHANGED), want)
    r = _show(runs, video, tmp_path / "g.png", "--frame-index", "5")
    assert r.exit_code == 1
    assert "clip.mkv: no frame 5; the video has 3 frame(s) (0..2)" in r.output
    assert not (tmp_path / "g.png").exists()
    r = _show(runs, runs["image"], tmp_path / "g.png", "--frame-index", "1")
    assert r.exit_code == 1 and "an image has one frame, 0" in r.output


def test_show_mask_errors(runs: dict, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**OCAM, "poly": [30.0, 0.0, -0.01875]}))
    args = ["show", "mask", str(runs["image"]), "--run", str(runs["shape"])]
    r = runner.invoke(app, [*args, "--camera", str(bad), "--out", str(tmp_path / "x.png")])
    assert r.exit_code == 1 and "bad.json: poly[0] must be < 0" in r.output
    tilted = tmp_path / "tilted.json"
    tilted.write_text(json.dumps({**OCAM, "R_train_cam": tilt_rotation(10.0).tolist()}))
    r = runner.invoke(app, [*args, "--camera", str(tilted), "--out", str(tmp_path / "x.png"),
                            "--camera-tilt-deg", "5"])  # fmt: skip
    assert r.exit_code == 2 and "already gives R_train_cam" in r.output
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 12, 3), np.uint8))
    r = _show(runs, small, tmp_path / "x.png")
    assert r.exit_code == 1 and "the frame is 12x10 but the camera calibration is 96x80" in r.output
    r = _show(runs, tmp_path / "nope.png", tmp_path / "x.png")
    assert r.exit_code == 2 and "no such file" in r.output
    assert not (tmp_path / "x.png").exists()
