"""benchmarks/video_iou.py's scoring through another lens, with fake shape nets whose IoU is
known from the bundle's own truth."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import video_iou  # noqa: E402
from egopose.camera import FisheyeCamera  # noqa: E402
from egopose.device.lens import LensRemap  # noqa: E402
from egopose.models import ModelConfig, ShapeNet  # noqa: E402
from egopose.runs import RunShapeNet  # noqa: E402
from egopose.runs.inputs import resize_mask  # noqa: E402
from egopose.synthesis.storage import unpack_masks  # noqa: E402

SIZE = 64  # the fake nets' input and mask size


class _Constant(ShapeNet):
    """A shape net that marks the same pixels of every frame: all, none, or the lower half."""

    def __init__(self, marks: str) -> None:
        super().__init__(dataclasses.replace(ModelConfig.preset("cpu"), image_size=SIZE))
        self.marks = marks

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        logits = torch.full((rgb.shape[0], 1, SIZE, SIZE), -5.0)
        if self.marks == "all":
            logits[:] = 5.0
        elif self.marks == "lower":
            logits[..., SIZE // 2 :, :] = 5.0
        return logits


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("video_iou")
    return video_iou.bundle(work, seed=11, frames=12, image_size=96, fov_deg=200.0)


def test_iou_of_constant_nets_is_what_the_remapped_truth_says(video: Path) -> None:
    train = FisheyeCamera.from_fov(128, 128, 180.0)  # reduced to the nets' 64 px
    camera = FisheyeCamera.from_dict(json.loads((video / "camera.json").read_text()))
    remap = LensRemap.between(camera, train)
    with np.load(video / "ground_truth.npz") as g:
        full = unpack_masks(g["mask_bits"], camera.height, camera.width)
    rows = list(range(0, 12, 3))
    truth = []
    for k in rows:
        remapped = remap(full[k, :, :, None].astype(np.uint8) * 255)[..., 0] > 127
        truth.append(resize_mask(torch.from_numpy(remapped[None]), SIZE)[0].numpy())
    fg = sum(int(t.sum()) for t in truth)
    assert fg > 0 and all(t.any() for t in truth)

    def score(marks: str) -> dict:
        net = RunShapeNet(_Constant(marks), train, video)
        return video_iou.video_mask_iou(net, video, stride=3)

    every = score("all")
    assert every["frames"] == len(rows)
    assert every["no_body_frames"] == 0 and every["none_fg_percent"] is None
    # Marking every pixel: the intersection is the truth, the union every pixel of every frame.
    assert every["iou"] == pytest.approx(fg / (len(rows) * SIZE * SIZE))
    # Marking the lower half: where the truth lies matters (a flipped or shifted truth fails).
    lower = np.zeros((SIZE, SIZE), bool)
    lower[SIZE // 2 :] = True
    inter = sum(int((t & lower).sum()) for t in truth)
    union = sum(int((t | lower).sum()) for t in truth)
    assert score("lower")["iou"] == pytest.approx(inter / union)
    assert inter > 0.7 * fg  # the body is below the eyes, so the two differ from "all"
    assert score("none")["iou"] == 0.0
