"""Visibility and posture statistics of a dataset side (``egopose show stats``).

Design. One pass over the sequences of a :class:`~egopose.data.dataset.SyntheticDataset`,
reading only the small arrays (visibility flags, packed masks, part labels, ``g``): the fraction
of frames that show any body part or keypoint, each keypoint, hand and part label, and the
distribution of ``g`` (camera height over standing camera height).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from egopose.data.dataset import SyntheticDataset

__all__ = ["dataset_statistics"]


def dataset_statistics(
    dataset: SyntheticDataset,
    *,
    g_bins: int = 40,
    g_standing_min: float = 0.9,
    g_lowered_max: float = 0.75,
) -> dict[str, Any]:
    """Visibility and posture statistics of a dataset side (``egopose show stats``).

    Returns a JSON-ready dict: ``frames``, ``sequences``, ``any_part_visible`` (fraction of frames
    whose mask is not empty), ``any_keypoint_visible``, ``keypoint_visible`` /
    ``keypoint_in_fov`` (per keypoint name), ``hand_visible`` (left, right), ``part_visible``
    (fraction of frames showing each part label), the ``g`` histogram over ``[0, 1.2]`` and the
    fractions of frames with ``g >= g_standing_min`` (standing) and ``g < g_lowered_max``
    (sitting, squatting, kneeling).
    """
    from egopose.skeleton.keypoints import KEYPOINTS

    part_names: list[str] = []
    n_frames = 0
    any_part = 0
    kp_vis = np.zeros(len(KEYPOINTS))
    kp_fov = np.zeros(len(KEYPOINTS))
    any_kp = 0
    hands = np.zeros(2)
    part_counts: np.ndarray | None = None
    gs: list[np.ndarray] = []
    for s in range(dataset.num_sequences):
        seq = dataset.sequence(s)
        if not part_names:
            part_names = list(seq.meta["part_names"])
            part_counts = np.zeros(len(part_names))
        assert part_counts is not None
        N = seq.num_frames
        n_frames += N
        vis = seq["visible"]
        kp_vis += vis.sum(0)
        kp_fov += seq["in_fov"].sum(0)
        any_kp += int(vis.any(1).sum())
        hands += seq["hand_visible"].sum(0)
        any_part += int(seq["mask_bits"].any(1).sum())
        labels = seq["labels"].reshape(N, -1).astype(np.int64)
        L = len(part_names)
        counts = np.bincount((labels + L * np.arange(N)[:, None]).ravel(), minlength=N * L)
        part_counts += (counts.reshape(N, L) > 0).sum(0)
        gs.append(seq["g"].astype(np.float64))
    g = np.concatenate(gs) if gs else np.zeros(0)
    hist, edges = np.histogram(np.clip(g, 0.0, 1.2), bins=g_bins, range=(0.0, 1.2))
    denom = max(n_frames, 1)
    return {
        "dataset": ", ".join(str(r) for r in dataset.roots),
        "split": dataset.side,
        "frames": n_frames,
        "sequences": dataset.num_sequences,
        "subjects": len({rec["subject"] for rec in dataset.records}),
        "any_part_visible": any_part / denom,
        "any_keypoint_visible": any_kp / denom,
        "keypoint_visible": {k: float(v / denom) for k, v in zip(KEYPOINTS, kp_vis, strict=True)},
        "keypoint_in_fov": {k: float(v / denom) for k, v in zip(KEYPOINTS, kp_fov, strict=True)},
        "hand_visible": {"left": float(hands[0] / denom), "right": float(hands[1] / denom)},
        "part_visible": {
            p: float(c / denom)
            for p, c in zip(part_names, part_counts if part_counts is not None else [], strict=True)
        },
        "g_mean": float(g.mean()) if g.size else float("nan"),
        "g_standing_fraction": float((g >= g_standing_min).mean()) if g.size else 0.0,
        "g_lowered_fraction": float((g < g_lowered_max).mean()) if g.size else 0.0,
        "g_histogram": {"edges": edges.tolist(), "counts": hist.tolist()},
    }
