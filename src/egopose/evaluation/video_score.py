"""Scoring the poses of a video against its ground truth, in ``results.json``'s schema.

Design. ``egopose infer`` writes ``poses.npz`` (one row per tick, ``video_frame`` naming the
frame it used, ``valid`` the ticks with a pose); a self-rendered video bundle
(``egopose render-video``) has ``ground_truth.npz`` per video frame. :func:`score_video` pairs
them by video frame, scores the estimates of the ticks valid in every run (one ``poses.npz``
per method: the model and, for ``egopose demo``, its shipped ablations, all of the same video)
and any constant poses (AllStand / AllSit of a shipped model's training data) on those same
frames, and returns the document
``egopose eval`` writes (docs/evaluation.md: ``dataset``, ``split``, ``n_frames``, ``methods``,
each method with the metrics, per-keypoint and per-visibility tables and the temporal errors
over the runs of consecutive ticks), so the tables and figures of ``egopose eval`` read it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from egopose.evaluation.metrics import (
    frame_errors,
    mean_std,
    summarize,
    visibility_classes,
    visibility_counts,
)
from egopose.evaluation.temporal import consecutive_runs, temporal_errors, temporal_summary

__all__ = ["score_video"]


def score_video(
    poses: Mapping[str, Mapping[str, np.ndarray]],
    truth: Mapping[str, np.ndarray],
    *,
    part_names: Sequence[str],
    constants: Mapping[str, Mapping[str, Any]] | None = None,
    info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``results.json`` of the estimates ``poses`` (and ``constants``) against ``truth``.

    Args:
        poses: per method (the column's name: ``FullModel``, ``MotionOnly`` ...) the
            ``poses.npz`` of ``egopose infer`` on the video (``video_frame``, ``valid``,
            ``keypoints_body_m``, ``f_body``, ``u_body``), every one of the same ticks.
        truth: ``ground_truth.npz`` of the bundle (per video frame ``keypoints_body_m``,
            ``f_body``, ``u_body``, ``visible``: per body part).
        part_names: the names of ``truth["visible"]``'s columns (the body model's labels).
        constants: ``{name: {"keypoints_m", "f", "u"}}`` constant poses scored on the same
            frames (body-local frame).
        info: recorded as ``results["dataset"]`` (what was scored: ``roots``, the bundle's
            folder, is what ``results.md`` names), with the frame counts.

    Raises:
        ValueError: no method, runs of other ticks, no tick valid in all, a method named as a
            constant, or a tick that names a frame the truth does not have.
    """
    if not poses:
        raise ValueError("score_video: no poses to score")
    clash = sorted(set(poses) & set(constants or {}))
    if clash:
        raise ValueError(f"score_video: {clash} name both a video method and a constant")
    first = next(iter(poses))
    frame = np.asarray(poses[first]["video_frame"], np.int64)
    valid = frame >= 0
    for name, p in poses.items():
        if not np.array_equal(np.asarray(p["video_frame"], np.int64), frame):
            raise ValueError(f"the poses of {name} are of other ticks than those of {first}")
        valid &= np.asarray(p["valid"], bool)
    n_truth = int(np.asarray(truth["keypoints_body_m"]).shape[0])
    if not valid.any():
        raise ValueError("no tick has a pose to score")
    if frame[valid].max() >= n_truth:
        raise ValueError(
            f"a tick uses video frame {int(frame[valid].max())}, the truth has {n_truth} frames"
        )
    rows = np.flatnonzero(valid)
    k = frame[rows]
    gt_kp = np.asarray(truth["keypoints_body_m"], np.float64)[k]
    gt_f = np.asarray(truth["f_body"], np.float64)[k]
    gt_u = np.asarray(truth["u_body"], np.float64)[k]
    vis = visibility_classes(np.asarray(truth["visible"], bool)[k], part_names)
    # Runs of consecutive ticks (one "sequence": the video), for the temporal errors.
    runs = consecutive_runs(np.zeros(len(rows), np.int64), rows)
    estimates = {
        name: (
            np.asarray(p["keypoints_body_m"], np.float64)[rows],
            np.asarray(p["f_body"], np.float64)[rows],
            np.asarray(p["u_body"], np.float64)[rows],
        )
        for name, p in poses.items()
    }
    for name, c in (constants or {}).items():
        n = len(rows)
        estimates[name] = (
            np.broadcast_to(np.asarray(c["keypoints_m"], np.float64), (n, 17, 3)),
            np.broadcast_to(np.asarray(c["f"], np.float64), (n, 3)),
            np.broadcast_to(np.asarray(c["u"], np.float64), (n, 3)),
        )
    methods: dict[str, Any] = {}
    for name, (kp, f, u) in estimates.items():
        entry = summarize(frame_errors(kp, f, u, gt_kp, gt_f, gt_u), vis)
        entry.update(temporal_summary(temporal_errors(kp, gt_kp, runs)))
        entry["source"] = {"kind": "video" if name in poses else "constant"}
        methods[name] = entry
    truth_t = temporal_errors(gt_kp, gt_kp, runs)
    dataset = {
        "roots": [],
        **dict(info or {}),
        "frames_in_split": n_truth,
        "frames_scored": int(len(rows)),
        "ticks": int(len(frame)),
        "visibility_frames": dict(visibility_counts(vis)),
        "temporal": {
            "runs": len(runs),
            "accel_terms": int(len(truth_t.accel_error_cm)),
            "jitter_terms": int(len(truth_t.gt_jitter_cm)),
            "gt_jitter_cm": mean_std(truth_t.gt_jitter_cm),
        },
    }
    return {"dataset": dataset, "split": "video", "n_frames": int(len(rows)), "methods": methods}
