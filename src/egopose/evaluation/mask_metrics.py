"""Foreground-mask metrics of the shape net, pure numpy: the body-view class of a frame and the
IoU of predicted against true masks, overall and per group of frames.

Body-view classes (:data:`BODY_VIEW_CLASSES`), from a frame's rendered part labels: which of the
wearer's parts the head camera sees, by the highest group that shows (groups:
:data:`BODY_VIEW_PARTS`):

* ``"none"``: no body pixel;
* ``"hands_only"``: only ``left_hand``/``right_hand`` pixels;
* ``"arms"``: an upper arm or forearm (hands may show too), no leg or torso-group part;
* ``"legs"``: a thigh, shin or foot (arms and hands may show too), no torso-group part;
* ``"torso"``: any of ``head``, ``neck``, ``torso``, ``pelvis``.

This is not the keypoint evaluation's :data:`egopose.evaluation.metrics.VISIBILITY_CLASSES`
(``none``/``hands_only``/``more``): the mask's errors differ by which parts are in view (thin
forearms at the image edge against a large torso), so the shape net is scored on finer classes.

IoU (:func:`mask_summary`) is summed over pixels (``Σ intersection / Σ union`` over the frames of a
group), next to the per-frame mean over the frames whose true or predicted mask is non-empty. On
``none`` frames, where there is no foreground to overlap, the number that matters is the false
positives: the mean fraction of a frame's pixels (all of them, the whole square image at the
net's resolution) marked foreground, in percent (``none_fg_percent``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Bool, Int, Integer

__all__ = [
    "BODY_VIEW_CLASSES",
    "BODY_VIEW_PARTS",
    "MaskCounts",
    "body_view_class",
    "mask_counts",
    "mask_scores",
    "mask_summary",
]

BODY_VIEW_CLASSES: tuple[str, ...] = ("none", "hands_only", "arms", "legs", "torso")
"""The shape net's frame classes (module docstring), in rank order: a frame is the highest
class whose parts show."""

BODY_VIEW_PARTS: dict[str, tuple[str, ...]] = {
    "hands_only": ("left_hand", "right_hand"),
    "arms": ("left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm"),
    "legs": ("left_thigh", "left_shin", "left_foot", "right_thigh", "right_shin", "right_foot"),
    "torso": ("head", "neck", "torso", "pelvis"),
}
"""The part labels of each class but ``none`` (:data:`egopose.synthesis.primitives.PART_NAMES`)."""


def _rank_of_label(part_names: Sequence[str]) -> np.ndarray:
    """``rank[label]``: the index into :data:`BODY_VIEW_CLASSES` of each label id."""
    rank_of_name = {"background": 0} | {
        part: BODY_VIEW_CLASSES.index(cls)
        for cls, parts in BODY_VIEW_PARTS.items()
        for part in parts
    }
    unknown = [n for n in part_names if n not in rank_of_name]
    if unknown:
        raise ValueError(
            f"part_names: {unknown} are in no body-view class (known: {', '.join(rank_of_name)})"
        )
    return np.array([rank_of_name[n] for n in part_names], dtype=np.int64)


def body_view_class(
    labels: Integer[np.ndarray, "n h w"], part_names: Sequence[str]
) -> Int[np.ndarray, " n"]:
    """The body-view class of every frame (module docstring), as an index into
    :data:`BODY_VIEW_CLASSES`.

    Args:
        labels: part label per pixel (label ``i`` is ``part_names[i]``; ``"background"`` is no
            body).
        part_names: the dataset's label names (a sequence's meta ``part_names``).

    Raises:
        ValueError: a part name in no class, or a label id beyond ``part_names``.

    Example:
        >>> names = ("background", "left_hand", "left_forearm", "left_shin", "torso")
        >>> body_view_class(np.array([[[0, 1]], [[1, 2]], [[3, 2]], [[4, 0]]]), names)
        array([1, 2, 3, 4])
    """
    lab = np.asarray(labels)
    rank = _rank_of_label(part_names)
    if lab.size and (int(lab.min()) < 0 or int(lab.max()) >= len(rank)):
        raise ValueError(
            f"labels hold ids {int(lab.min())}..{int(lab.max())}, beyond the {len(rank)} part_names"
        )
    if lab.shape[0] == 0 or lab[0].size == 0:
        return np.zeros(lab.shape[0], dtype=np.int64)
    return rank[lab.reshape(lab.shape[0], -1)].max(axis=1)


@dataclass(frozen=True)
class MaskCounts:
    """Per-frame pixel counts of predicted against true foreground masks.

    Attributes:
        intersection: pixels foreground in both, per frame.
        union: pixels foreground in either, per frame.
        predicted: pixels the prediction marks foreground, per frame.
        pixels: pixels of one frame (``H · W``).
    """

    intersection: Int[np.ndarray, " n"]
    union: Int[np.ndarray, " n"]
    predicted: Int[np.ndarray, " n"]
    pixels: int

    def __len__(self) -> int:
        return int(self.intersection.shape[0])

    def take(self, rows: np.ndarray) -> MaskCounts:
        """The counts of the frames ``rows`` (indices or a boolean mask)."""
        return MaskCounts(
            self.intersection[rows], self.union[rows], self.predicted[rows], self.pixels
        )

    @staticmethod
    def concat(parts: Sequence[MaskCounts]) -> MaskCounts:
        """The counts of several batches of frames of one size, in order."""
        if not parts:
            raise ValueError("MaskCounts.concat needs at least one batch")
        if len({p.pixels for p in parts}) != 1:
            raise ValueError(f"frames of different sizes: {sorted({p.pixels for p in parts})}")
        return MaskCounts(
            np.concatenate([p.intersection for p in parts]),
            np.concatenate([p.union for p in parts]),
            np.concatenate([p.predicted for p in parts]),
            parts[0].pixels,
        )


def mask_counts(
    predicted: Bool[np.ndarray, "n h w"], truth: Bool[np.ndarray, "n h w"]
) -> MaskCounts:
    """The pixel counts of every frame of ``predicted`` against ``truth`` (same shape)."""
    p, t = np.asarray(predicted, dtype=bool), np.asarray(truth, dtype=bool)
    if p.shape != t.shape:
        raise ValueError(f"predicted masks have shape {p.shape}, true masks {t.shape}")
    n = p.shape[0]
    p2, t2 = p.reshape(n, -1), t.reshape(n, -1)
    return MaskCounts(
        intersection=(p2 & t2).sum(1, dtype=np.int64),
        union=(p2 | t2).sum(1, dtype=np.int64),
        predicted=p2.sum(1, dtype=np.int64),
        pixels=int(p2.shape[1]),
    )


def mask_summary(counts: MaskCounts, none: Bool[np.ndarray, " n"]) -> dict[str, Any]:
    """The scores of one group of frames.

    Args:
        counts: the frames' pixel counts.
        none: which of them are ``none`` frames (no body pixel).

    Returns:
        ``{"frames", "iou", "mean_frame_iou", "none_frames", "none_fg_percent"}``: IoU summed over
        pixels and the per-frame mean (over frames with a non-empty union), ``None`` where no
        frame has foreground in the truth or the prediction; the mean percentage of pixels
        marked foreground on the ``none`` frames (``None`` without such frames).
    """
    none = np.asarray(none, dtype=bool)
    if none.shape != (len(counts),):
        raise ValueError(f"none has shape {none.shape}, want ({len(counts)},)")
    union = counts.union.astype(np.float64)
    inter = counts.intersection.astype(np.float64)
    some = union > 0
    fg = 100.0 * counts.predicted[none] / counts.pixels if counts.pixels else np.zeros(0)
    return {
        "frames": len(counts),
        "iou": float(inter.sum() / union.sum()) if some.any() else None,
        "mean_frame_iou": float(np.mean(inter[some] / union[some])) if some.any() else None,
        "none_frames": int(none.sum()),
        "none_fg_percent": float(np.mean(fg)) if none.any() else None,
    }


def mask_scores(
    counts: MaskCounts, view_class: Int[np.ndarray, " n"], group: Sequence[str]
) -> dict[str, Any]:
    """:func:`mask_summary` of all frames, of each body-view class and of each group.

    Args:
        counts: the frames' pixel counts.
        view_class: each frame's :func:`body_view_class`.
        group: each frame's group name (the source of its sequence, e.g. ``"cmu_mocap"``).

    Returns:
        ``{"overall": ..., "by_class": {class: ...}, "by_source": {name: ...}}``: every class of
        :data:`BODY_VIEW_CLASSES` (``frames`` 0 where none falls in it), the groups sorted by name.
    """
    cls = np.asarray(view_class, dtype=np.int64)
    names = np.asarray(list(group), dtype=object)
    if cls.shape != (len(counts),) or names.shape != (len(counts),):
        raise ValueError(
            f"view_class {cls.shape} and group {names.shape} must have one entry per frame "
            f"({len(counts)})"
        )
    none = cls == 0
    return {
        "overall": mask_summary(counts, none),
        "by_class": {
            c: mask_summary(counts.take(cls == k), none[cls == k])
            for k, c in enumerate(BODY_VIEW_CLASSES)
        },
        "by_source": {
            str(s): mask_summary(counts.take(names == s), none[names == s])
            for s in sorted(set(names.tolist()))
        },
    }
