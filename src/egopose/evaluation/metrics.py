"""The evaluation metrics as pure numpy functions, and the one named table of every method.

Frames: keypoints are in the body-local frame of the height-normalised (1.70 m) body and the head
vectors ``f`` and ``u`` in the same frame (docs/conventions.md); inputs are metres, outputs are
centimetres (``_cm``) and degrees (``_deg``), as the paper's Table 1.

Design. :func:`frame_errors` turns one method's predictions and the ground truth into per-frame
errors (:class:`FrameErrors`); :func:`summarize` reduces them to the named table :data:`METRICS`
(mean and standard deviation over frames), overall and split by visibility
(:func:`visibility_classes`). Every method goes through these two functions, so every column of
the benchmark table is computed by the same code.

Visibility classes (the paper's setting: the body is mostly out of view):

* ``"none"``: no body part is visible in the frame (the foreground mask is empty);
* ``"hands_only"``: only hand parts (``left_hand``, ``right_hand``) are visible;
* ``"more"``: any other body part is visible.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Int

from egopose.skeleton.keypoints import KEYPOINTS, LOWER_BODY, NUM_KEYPOINTS, UPPER_BODY

__all__ = [
    "HAND_PARTS",
    "METRICS",
    "VISIBILITY_CLASSES",
    "FrameErrors",
    "angle_deg",
    "frame_errors",
    "keypoint_distances_cm",
    "mean_std",
    "mpjpe_cm",
    "pa_mpjpe_cm",
    "procrustes_align",
    "summarize",
    "visibility_classes",
    "visibility_counts",
]

METRICS: tuple[str, ...] = (
    "keypoints_cm",
    "head_f_deg",
    "head_u_deg",
    "pa_mpjpe_cm",
    "upper_cm",
    "lower_cm",
)
"""The scalar per-frame metrics of the table, by name (``per_keypoint_cm`` is reported besides)."""

VISIBILITY_CLASSES: tuple[str, ...] = ("none", "hands_only", "more")
HAND_PARTS: tuple[str, ...] = ("left_hand", "right_hand")
_UPPER = np.array([KEYPOINTS.index(k) for k in UPPER_BODY])
_LOWER = np.array([KEYPOINTS.index(k) for k in LOWER_BODY])


def _check(name: str, a: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != len(tail) + 1 or a.shape[1:] != tail:
        raise ValueError(f"{name}: want shape (N, {', '.join(map(str, tail))}), got {a.shape}")
    return a


def keypoint_distances_cm(
    pred_m: Float[np.ndarray, "n 17 3"], gt_m: Float[np.ndarray, "n 17 3"]
) -> Float[np.ndarray, "n 17"]:
    """Euclidean distance of every keypoint, in centimetres."""
    pred = _check("pred_m", pred_m, (NUM_KEYPOINTS, 3))
    gt = _check("gt_m", gt_m, (NUM_KEYPOINTS, 3))
    if pred.shape != gt.shape:
        raise ValueError(f"pred_m has shape {pred.shape}, gt_m {gt.shape}")
    return 100.0 * np.linalg.norm(pred - gt, axis=-1)


def mpjpe_cm(
    pred_m: Float[np.ndarray, "n 17 3"], gt_m: Float[np.ndarray, "n 17 3"]
) -> Float[np.ndarray, " n"]:
    """The paper's keypoint error per frame: the mean distance over the 17 keypoints, in cm.

    Example:
        >>> gt = np.zeros((1, 17, 3)); mpjpe_cm(gt + [0.03, 0.0, 0.04], gt)
        array([5.])
    """
    return keypoint_distances_cm(pred_m, gt_m).mean(axis=-1)


def angle_deg(a: Float[np.ndarray, "n 3"], b: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
    """The angle between vectors ``a`` and ``b`` per row, in degrees (lengths are ignored).

    Computed as ``atan2(‖a × b‖, a · b)``, which is accurate at 0° and 180° too. A zero vector
    gives 90° against anything (no direction is as wrong as a perpendicular one on average).

    Example:
        >>> angle_deg(np.array([[1.0, 0, 0]]), np.array([[0, 2.0, 0]]))
        array([90.])
    """
    a = _check("a", a, (3,))
    b = _check("b", b, (3,))
    if a.shape != b.shape:
        raise ValueError(f"a has shape {a.shape}, b {b.shape}")
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = (a * b).sum(-1)
    out = np.degrees(np.arctan2(cross, dot))
    zero = (np.linalg.norm(a, axis=-1) == 0) | (np.linalg.norm(b, axis=-1) == 0)
    out[zero] = 90.0
    return out


def procrustes_align(
    pred_m: Float[np.ndarray, "n k 3"], gt_m: Float[np.ndarray, "n k 3"]
) -> Float[np.ndarray, "n k 3"]:
    """``pred_m`` moved by the similarity (rotation, uniform scale, translation) that best fits
    it to ``gt_m`` in the least-squares sense, per frame (Umeyama's closed form; no reflection)."""
    pred = np.asarray(pred_m, dtype=np.float64)
    gt = np.asarray(gt_m, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"want two (N, K, 3) arrays of one shape, got {pred.shape}, {gt.shape}")
    mu_p, mu_g = pred.mean(1, keepdims=True), gt.mean(1, keepdims=True)
    x, y = pred - mu_p, gt - mu_g
    cov = np.einsum("nki,nkj->nij", y, x)  # Σ y xᵀ
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones_like(S)
    D[:, -1] = d
    R = U @ (D[:, :, None] * Vt)
    var_x = (x**2).sum(axis=(1, 2))
    scale = np.where(var_x > 0, (S * D).sum(-1) / np.where(var_x > 0, var_x, 1.0), 1.0)
    return scale[:, None, None] * np.einsum("nij,nkj->nki", R, x) + mu_g


def pa_mpjpe_cm(
    pred_m: Float[np.ndarray, "n 17 3"], gt_m: Float[np.ndarray, "n 17 3"]
) -> Float[np.ndarray, " n"]:
    """The keypoint error after Procrustes alignment with scale (PA-MPJPE), per frame, in cm."""
    return mpjpe_cm(procrustes_align(pred_m, gt_m), gt_m)


def visibility_classes(
    part_visible: Bool[np.ndarray, "n p"], part_names: Sequence[str]
) -> Int[np.ndarray, " n"]:
    """The visibility class of every frame (module docstring), as an index into
    :data:`VISIBILITY_CLASSES`.

    Args:
        part_visible: whether each body part label shows in the frame's label image.
        part_names: the label names (``"background"``, if present, is ignored).
    """
    vis = np.asarray(part_visible, dtype=bool)
    names = list(part_names)
    if vis.ndim != 2 or vis.shape[1] != len(names):
        raise ValueError(f"part_visible has shape {vis.shape}, want (N, {len(names)}) (part_names)")
    missing = [h for h in HAND_PARTS if h not in names]
    if missing:
        raise ValueError(f"part_names lack the hand parts {missing}: {names}")
    body = np.array([n != "background" for n in names])
    hands = np.array([n in HAND_PARTS for n in names])
    any_part = vis[:, body].any(1)
    other = vis[:, body & ~hands].any(1)
    return np.where(~any_part, 0, np.where(other, 2, 1)).astype(np.int64)


@dataclass(frozen=True)
class FrameErrors:
    """Per-frame errors of one method (all ``(N,)`` but ``per_keypoint_cm``, ``(N, 17)``)."""

    keypoints_cm: Float[np.ndarray, " n"]
    head_f_deg: Float[np.ndarray, " n"]
    head_u_deg: Float[np.ndarray, " n"]
    pa_mpjpe_cm: Float[np.ndarray, " n"]
    upper_cm: Float[np.ndarray, " n"]
    lower_cm: Float[np.ndarray, " n"]
    per_keypoint_cm: Float[np.ndarray, "n 17"]

    def __len__(self) -> int:
        return int(self.keypoints_cm.shape[0])


def frame_errors(
    keypoints_m: Float[np.ndarray, "n 17 3"],
    f: Float[np.ndarray, "n 3"],
    u: Float[np.ndarray, "n 3"],
    gt_keypoints_m: Float[np.ndarray, "n 17 3"],
    gt_f: Float[np.ndarray, "n 3"],
    gt_u: Float[np.ndarray, "n 3"],
) -> FrameErrors:
    """Every metric of :data:`METRICS` per frame, for predictions against the ground truth."""
    dist = keypoint_distances_cm(keypoints_m, gt_keypoints_m)
    n = dist.shape[0]
    for name, v in (("f", f), ("u", u), ("gt_f", gt_f), ("gt_u", gt_u)):
        if np.shape(v) != (n, 3):
            raise ValueError(f"{name}: want shape ({n}, 3), got {np.shape(v)}")
    return FrameErrors(
        keypoints_cm=dist.mean(-1),
        head_f_deg=angle_deg(f, gt_f),
        head_u_deg=angle_deg(u, gt_u),
        pa_mpjpe_cm=pa_mpjpe_cm(keypoints_m, gt_keypoints_m),
        upper_cm=dist[:, _UPPER].mean(-1),
        lower_cm=dist[:, _LOWER].mean(-1),
        per_keypoint_cm=dist,
    )


def mean_std(values: np.ndarray) -> dict[str, float | None]:
    """``{"mean", "std"}`` over frames (population std); ``None`` for both when empty."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(v.mean()), "std": float(v.std())}


def _table(errors: FrameErrors, rows: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {m: mean_std(getattr(errors, m)[rows]) for m in METRICS}
    per = errors.per_keypoint_cm[rows]
    out["per_keypoint_cm"] = {k: mean_std(per[:, j]) for j, k in enumerate(KEYPOINTS)}
    return out


def summarize(
    errors: FrameErrors, visibility: np.ndarray, subjects: np.ndarray | None = None
) -> dict[str, Any]:
    """The named table of one method: every metric's mean and std, overall and by visibility.

    Args:
        errors: :func:`frame_errors` of the method.
        visibility: ``(N,)`` class indices (:func:`visibility_classes`).
        subjects: optional ``(N,)`` subject of every frame; adds ``"by_subject"``.

    Returns:
        ``{metric: {"mean", "std"}, "per_keypoint_cm": {keypoint: {"mean", "std"}},
        "by_visibility": {class: {"n_frames": int, <the same metrics>}}}`` (JSON-ready; ``None``
        marks an empty class), and with ``subjects`` ``"by_subject": {subject: {"n_frames": int,
        <metric>: {"mean", "std"}}}`` in sorted subject order.
    """
    vis = np.asarray(visibility)
    if vis.shape != (len(errors),):
        raise ValueError(f"visibility has shape {vis.shape}, want ({len(errors)},)")
    out = _table(errors, np.arange(len(errors)))
    out["by_visibility"] = {
        c: {"n_frames": int((vis == k).sum()), **_table(errors, np.flatnonzero(vis == k))}
        for k, c in enumerate(VISIBILITY_CLASSES)
    }
    if subjects is not None:
        subj = np.asarray(subjects).astype(str)
        if subj.shape != (len(errors),):
            raise ValueError(f"subjects has shape {subj.shape}, want ({len(errors)},)")
        out["by_subject"] = {}
        for name in sorted(set(subj.tolist())):
            rows = np.flatnonzero(subj == name)
            metrics = {m: mean_std(getattr(errors, m)[rows]) for m in METRICS}
            out["by_subject"][name] = {"n_frames": int(len(rows)), **metrics}
    return out


def visibility_counts(visibility: np.ndarray) -> Mapping[str, int]:
    """Frames per visibility class."""
    vis = np.asarray(visibility)
    return {c: int((vis == k).sum()) for k, c in enumerate(VISIBILITY_CLASSES)}
