"""The true pose and visibility class of the scored frames (docs/evaluation.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egopose.data import SyntheticDataset
from egopose.evaluation.prediction import by_sequence, check_indices
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["GroundTruth", "ground_truth"]


@dataclass(frozen=True)
class GroundTruth:
    """The true pose and visibility class of ``N`` frames.

    Attributes:
        keypoints: ``(N, 17, 3)``; ``f``, ``u``: ``(N, 3)`` (body-local frame).
        part_visible: ``(N, P)`` whether each part label shows in the frame.
        part_names: the ``P`` label names (``"background"`` first).
        visibility: ``(N,)`` class index (:func:`egopose.evaluation.metrics.visibility_classes`).
        subjects: ``(N,)`` the subject of each frame's sequence (``"cmu:01"``); empty strings
            when not given.
    """

    keypoints: np.ndarray
    f: np.ndarray
    u: np.ndarray
    part_visible: np.ndarray
    part_names: tuple[str, ...]
    visibility: np.ndarray
    subjects: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))


def ground_truth(dataset: SyntheticDataset, indices: Any) -> GroundTruth:
    """Read the poses and label images of ``indices`` and classify their visibility."""
    from egopose.evaluation.metrics import visibility_classes

    idx = check_indices(dataset, indices)
    n = len(idx)
    kp = np.zeros((n, NUM_KEYPOINTS, 3))
    f, u = np.zeros((n, 3)), np.zeros((n, 3))
    names: tuple[str, ...] = ()
    part_visible: np.ndarray | None = None
    subjects = np.full(n, "", dtype=object)
    starts = np.asarray(dataset._starts)
    for s, pos in by_sequence(dataset, idx).items():
        seq = dataset.sequence(s)
        subjects[pos] = str(dataset.records[s].get("subject", ""))
        local = idx[pos] - starts[s]
        kp[pos] = seq["keypoints_body_m"][local]
        f[pos] = seq["f_body"][local]
        u[pos] = seq["u_body"][local]
        seq_names = tuple(seq.meta["part_names"])
        if part_visible is None:
            names = seq_names
            part_visible = np.zeros((n, len(names)), bool)
        elif seq_names != names:
            raise ValueError(f"sequence {dataset.records[s]['id']}: part names {seq_names} differ")
        labels = np.asarray(seq["labels"][local]).reshape(len(local), -1).astype(np.int64)
        L = len(names)
        counts = np.bincount(
            (labels + L * np.arange(len(local))[:, None]).ravel(), minlength=len(local) * L
        )
        part_visible[pos] = counts.reshape(len(local), L) > 0
    if part_visible is None:
        part_visible = np.zeros((0, 0), bool)
        vis = np.zeros(0, np.int64)
    else:
        vis = visibility_classes(part_visible, names)
    return GroundTruth(kp, f, u, part_visible, names, vis, subjects.astype(str))
