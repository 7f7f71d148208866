"""The shape net's mask metrics: body-view classes and IoU on hand-made frames, and
benchmarks/shape_iou.py's scoring of fake nets on a tiny dataset against counts made here."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from egopose.data import SyntheticDataset
from egopose.evaluation.mask_metrics import (
    BODY_VIEW_CLASSES,
    body_view_class,
    mask_counts,
    mask_scores,
    mask_summary,
)
from egopose.synthesis.primitives import PART_NAMES, part_id

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import shape_iou  # noqa: E402


def _frame(*parts: str) -> np.ndarray:
    """A 2 × 3 label image holding ``parts`` (the rest background)."""
    flat = np.zeros(6, np.uint8)
    flat[: len(parts)] = [part_id(p) for p in parts]
    return flat.reshape(2, 3)


def _reference_class(labels: np.ndarray) -> int:
    """The class of a frame by the issue's rules, from the set of parts in view."""
    seen = {PART_NAMES[i] for i in np.unique(labels)} - {"background"}
    if seen & {"head", "neck", "torso", "pelvis"}:
        return 4
    if any(p.endswith(("_thigh", "_shin", "_foot")) for p in seen):
        return 3
    if any(p.endswith(("_upper_arm", "_forearm")) for p in seen):
        return 2
    return 1 if seen else 0


def test_body_view_class_is_the_highest_group_in_view() -> None:
    frames = np.stack(
        [
            _frame(),
            _frame("left_hand", "right_hand"),
            _frame("right_forearm", "left_hand"),
            _frame("left_foot", "left_upper_arm", "right_hand"),
            _frame("pelvis"),
            _frame("head", "right_thigh", "left_hand"),
            _frame("right_shin"),
        ]
    )
    got = body_view_class(frames, PART_NAMES)
    np.testing.assert_array_equal(got, [0, 1, 2, 3, 4, 4, 3])
    names = ["none", "hands_only", "arms", "legs", "torso"]
    assert [BODY_VIEW_CLASSES[k] for k in got[:5]] == names


def test_body_view_class_refuses_unknown_parts_and_labels() -> None:
    with pytest.raises(ValueError, match="tail"):
        body_view_class(np.zeros((1, 2, 2), np.uint8), ["background", "tail"])
    with pytest.raises(ValueError, match="beyond the 2 part_names"):
        body_view_class(np.full((1, 2, 2), 2, np.uint8), ["background", "head"])


def test_iou_is_summed_over_pixels_and_fp_counted_on_no_body_frames() -> None:
    truth = np.zeros((3, 4, 4), bool)
    pred = np.zeros((3, 4, 4), bool)
    truth[0, 0] = True  # 4 px
    pred[0, 0, :2] = True  # 2 of them: inter 2, union 4
    pred[1, 3, 3] = True  # no body: 1 px of 16 foreground
    truth[2, :2] = True  # 8 px
    pred[2, 1:3] = True  # 8 px, 4 shared: inter 4, union 12
    counts = mask_counts(pred, truth)
    np.testing.assert_array_equal(counts.intersection, [2, 0, 4])
    np.testing.assert_array_equal(counts.union, [4, 1, 12])
    s = mask_summary(counts, np.array([False, True, False]))
    assert s["iou"] == pytest.approx(6 / 17)
    assert s["mean_frame_iou"] == pytest.approx((0.5 + 0.0 + 4 / 12) / 3)
    assert (s["none_frames"], s["none_fg_percent"]) == (1, pytest.approx(6.25))

    scores = mask_scores(counts, np.array([1, 0, 4]), ["cmu_mocap", "hdm05", "cmu_mocap"])
    assert scores["by_class"]["torso"]["iou"] == pytest.approx(4 / 12)
    assert scores["by_class"]["arms"]["frames"] == 0 and scores["by_class"]["arms"]["iou"] is None
    assert scores["by_source"]["cmu_mocap"]["iou"] == pytest.approx(6 / 16)
    assert scores["by_source"]["hdm05"]["iou"] == 0.0  # union 1, nothing shared
    targets = shape_iou.check_targets(scores)
    assert targets["iou"] == {"value": pytest.approx(6 / 17), "target": 0.85, "met": False}
    assert targets["source_iou"]["worst_source"] == "hdm05"
    assert targets["none_fg_percent"]["met"] is False  # 6.25 % > 0.5 %


def test_score_net_of_fake_nets_on_a_tiny_dataset(tiny_dataset: Path) -> None:
    ds = SyntheticDataset(tiny_dataset, "all", fields=("rgb", "mask", "labels"))
    frames = list(ds.frames())
    size = frames[0].mask.shape[-1]  # the net at the dataset's resolution: no resampling
    truth = np.stack([f.mask for f in frames])
    classes = [_reference_class(f.labels) for f in frames]
    indices = np.arange(len(ds))

    def everything(rgb: torch.Tensor) -> torch.Tensor:
        return torch.ones(rgb.shape[0], 1, size, size)

    r = shape_iou.score_net(everything, size, ds, indices, batch=16)
    s = r["scores"]
    assert s["overall"]["iou"] == pytest.approx(truth.sum() / truth.size)
    assert s["overall"]["mean_frame_iou"] == pytest.approx(truth.reshape(96, -1).mean(1).mean())
    assert s["overall"]["frames"] == len(ds) == 96
    assert {c: s["by_class"][c]["frames"] for c in BODY_VIEW_CLASSES} == {
        c: classes.count(k) for k, c in enumerate(BODY_VIEW_CLASSES)
    }
    assert list(s["by_source"]) == ["procedural"]
    assert s["overall"]["none_frames"] == classes.count(0)
    assert r["ms_per_frame"] >= 0.0

    def nothing(rgb: torch.Tensor) -> torch.Tensor:
        return -torch.ones(rgb.shape[0], 1, size, size)

    s0 = shape_iou.score_net(nothing, size, ds, indices[::7], batch=5)["scores"]
    assert s0["overall"]["iou"] == 0.0 and s0["overall"]["frames"] == len(indices[::7])


def test_empty_views_score_the_false_positives_and_judge_the_no_body_target() -> None:
    views = np.zeros((5, 32, 32, 3), np.uint8)
    views[1:, 0, 0] = 255  # four views with one bright pixel each

    def bright(rgb: torch.Tensor) -> torch.Tensor:  # marks the bright pixels, at 16 px
        return rgb[:, :1] * 8.0 - 1.0

    e = shape_iou.score_empty(bright, 16, views, batch=2)
    # resize_rgb area-averages 2 x 2 px: the bright pixel gives 0.25 > 0, one of 256 px marked.
    assert e["views"] == 5 and e["views_over_1_percent"] == 0
    assert e["fg_percent"] == pytest.approx(4 / 5 * 100 / 256)
    assert e["p95_fg_percent"] == pytest.approx(100 / 256)
    # The bright pixels are in row 0: the top band of 2 rows x 16 px x 5 views holds them all.
    assert e["band_fg_percent"] == pytest.approx([100 * 4 / 160] + [0.0] * 7)
    counts = mask_counts(np.zeros((1, 2, 2), bool), np.ones((1, 2, 2), bool))
    scores = mask_scores(counts, np.array([4]), ["cmu_mocap"])
    assert scores["overall"]["none_fg_percent"] is None  # no test frame without a body
    assert shape_iou.check_targets(scores)["none_fg_percent"]["met"] is None
    judged = shape_iou.check_targets(scores, e)["none_fg_percent"]
    assert judged == {"value": e["fg_percent"], "target": 0.5, "met": True, "on": "empty views"}
    none = shape_iou.score_empty(bright, 16, views[:0], batch=2)
    assert none == {"views": 0, "fg_percent": None, "p95_fg_percent": None,
                    "views_over_1_percent": 0, "band_fg_percent": None}  # fmt: skip
    assert shape_iou.check_targets(scores, none)["none_fg_percent"]["on"] == "test frames"
