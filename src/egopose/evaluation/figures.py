"""Figures of an evaluation: per-keypoint errors, errors against visibility, qualitative strips.

Frames: skeletons are drawn in the body-local frame (front view: x to the right, which is the
wearer's left as seen from the front; side view: z to the right, the facing direction), and the
ground-truth skeleton is projected into the fisheye composite through the frame's true
``T_world_body`` and ``T_world_cam`` (docs/conventions.md).

Design. Each function builds a matplotlib :class:`~matplotlib.figure.Figure` from the
``results.json`` document or from the predictions, without pyplot state;
:func:`write_figures` saves them atomically (:func:`egopose.viz.io.save_figure`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.evaluation.ground_truth import GroundTruth
from egopose.evaluation.metrics import VISIBILITY_CLASSES, mpjpe_cm
from egopose.evaluation.prediction import Prediction
from egopose.skeleton.keypoints import KEYPOINTS, bone_indices

__all__ = [
    "per_keypoint_figure",
    "qualitative_figure",
    "sample_rows",
    "visibility_figure",
    "write_figures",
]

_SIDE_OFFSET_M = 1.3  # the side view is drawn this far right of the front view


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(k % 10) for k in range(n)]


def per_keypoint_figure(results: Mapping[str, Any], *, dpi: int = 100) -> Figure:
    """Grouped bars: the mean error of every keypoint (cm), one bar per method."""
    methods = list(results["methods"])
    fig = Figure(figsize=(min(16.0, 8.0 + 0.7 * len(methods)), 4.2), dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(KEYPOINTS))
    for k, (m, color) in enumerate(zip(methods, _colors(len(methods)), strict=True)):
        per = results["methods"][m]["per_keypoint_cm"]
        mean = [per[j]["mean"] or 0.0 for j in KEYPOINTS]
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, mean, width, label=m, color=color)
    ax.set_xticks(x, [j.replace("_", " ") for j in KEYPOINTS], rotation=60, ha="right")
    ax.set_ylabel("mean keypoint error (cm)")
    ax.set_title(f"Per-keypoint error, {results['split']} split, {results['n_frames']} frames")
    ax.legend(fontsize=8, ncol=min(len(methods), 4))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def visibility_figure(results: Mapping[str, Any], *, dpi: int = 100) -> Figure:
    """Keypoint error (mean with std whiskers) per visibility class, one bar per method."""
    methods = list(results["methods"])
    fig = Figure(figsize=(7.5, 4.0), dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(VISIBILITY_CLASSES))
    for k, (m, color) in enumerate(zip(methods, _colors(len(methods)), strict=True)):
        by = results["methods"][m]["by_visibility"]
        mean = [by[c]["keypoints_cm"]["mean"] or 0.0 for c in VISIBILITY_CLASSES]
        std = [by[c]["keypoints_cm"]["std"] or 0.0 for c in VISIBILITY_CLASSES]
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, mean, width, yerr=std, capsize=2,
               label=m, color=color)  # fmt: skip
    counts = results["dataset"]["visibility_frames"]
    ax.set_xticks(x, [f"{c.replace('_', ' ')}\n({counts[c]} frames)" for c in VISIBILITY_CLASSES])
    ax.set_ylabel("keypoint error (cm)")
    ax.set_title("Keypoint error by visible body parts")
    ax.legend(fontsize=8, ncol=min(len(methods), 4))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def _draw_body(ax: Any, kp: np.ndarray, color: Any, *, ls: str = "-", lw: float = 1.6) -> None:
    """Front view (x, y) and side view (z + offset, y) of one body-local skeleton."""
    for a, b in bone_indices():
        ax.plot(kp[[a, b], 0], kp[[a, b], 1], ls, color=color, lw=lw)
        ax.plot(kp[[a, b], 2] + _SIDE_OFFSET_M, kp[[a, b], 1], ls, color=color, lw=lw)


def _composite(
    dataset: SyntheticDataset, index: int, camera: FisheyeCamera, gt_keypoints: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The RGB composite with the mask tinted, and the true skeleton's pixels and validity."""
    s, k = dataset.locate(int(index))
    seq = dataset.sequence(s)
    rgb = seq.rgb(k).astype(np.float64) / 255.0
    mask = seq.mask(k)
    rgb[mask] = 0.55 * rgb[mask] + 0.45 * np.array([1.0, 0.2, 0.8])
    T_world_cam = np.asarray(seq["Ts_world_cam"][k], np.float64)
    T_world_body = np.asarray(seq["Ts_world_body"][k], np.float64)
    T_cam_body = np.linalg.inv(T_world_cam) @ T_world_body
    p_cam = gt_keypoints @ T_cam_body[:3, :3].T + T_cam_body[:3, 3]
    uv, valid = camera.project(p_cam)
    return rgb, np.asarray(uv), np.asarray(valid)


def qualitative_figure(
    dataset: SyntheticDataset,
    indices: np.ndarray,
    rows: Sequence[int],
    gt: GroundTruth,
    predictions: Mapping[str, Prediction],
    *,
    dpi: int = 90,
) -> Figure:
    """Qualitative strips like the paper's Fig. 9: one row per sampled frame.

    Column 0 is the fisheye composite with the foreground mask tinted and the true skeleton
    projected (white); every other column is one method's skeleton (colour) over the true one
    (black, dashed), front and side views of the body-local frame, titled with its error.

    Args:
        dataset: the dataset scored.
        indices: the flat frame indices scored (as given to the predictors).
        rows: positions into ``indices`` of the frames to show.
        gt: the ground truth of ``indices``; ``predictions``: by method, for ``indices``.
    """
    camera = FisheyeCamera.from_dict(dataset.manifest["camera"])
    methods = list(predictions)
    ncol = 1 + len(methods)
    fig = Figure(figsize=(2.4 * ncol, 2.3 * len(rows)), dpi=dpi)
    bones = bone_indices()
    for r, pos in enumerate(rows):
        ax = fig.add_subplot(len(rows), ncol, r * ncol + 1)
        rgb, uv, valid = _composite(dataset, int(indices[pos]), camera, gt.keypoints[pos])
        ax.imshow(rgb)
        for a, b in bones:
            if valid[a] and valid[b]:
                ax.plot(uv[[a, b], 0], uv[[a, b], 1], "-", color="white", lw=1.2)
        ax.set_xlim(-0.5, camera.width - 0.5)
        ax.set_ylim(camera.height - 0.5, -0.5)
        ax.set_axis_off()
        seq_id, frame = (
            dataset.records[dataset.locate(int(indices[pos]))[0]]["id"],
            int(dataset.locate(int(indices[pos]))[1]),
        )
        ax.set_title(f"{seq_id} #{frame}", fontsize=7)
        for c, (m, color) in enumerate(zip(methods, _colors(len(methods)), strict=True)):
            ax = fig.add_subplot(len(rows), ncol, r * ncol + 2 + c)
            _draw_body(ax, gt.keypoints[pos], "black", ls="--", lw=1.0)
            kp = predictions[m].keypoints[pos]
            _draw_body(ax, kp, color)
            err = float(mpjpe_cm(kp[None], gt.keypoints[pos][None])[0])
            ax.set_title(f"{m}: {err:.1f} cm", fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlim(-0.7, _SIDE_OFFSET_M + 0.7)
            ax.set_ylim(-1.05, 0.85)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.tight_layout()
    return fig


def sample_rows(gt: GroundTruth, count: int, *, seed: int = 0) -> list[int]:
    """Positions of ``count`` frames to show: spread over the visibility classes present, the
    rest drawn at random (seeded), in frame order."""
    rng = np.random.default_rng(seed)
    n = len(gt.visibility)
    chosen: list[int] = []
    for k in range(len(VISIBILITY_CLASSES)):
        pool = np.flatnonzero(gt.visibility == k)
        if len(pool) and len(chosen) < count:
            chosen.append(int(rng.choice(pool)))
    rest = np.setdiff1d(np.arange(n), chosen)
    extra = rng.choice(rest, size=min(count - len(chosen), len(rest)), replace=False)
    return sorted(chosen + [int(i) for i in extra])


def write_figures(
    out_dir: Path,
    results: Mapping[str, Any],
    dataset: SyntheticDataset,
    indices: np.ndarray,
    gt: GroundTruth,
    predictions: Mapping[str, Prediction],
    *,
    qualitative_frames: int = 6,
    seed: int = 0,
) -> list[str]:
    """Write ``per_keypoint.png``, ``visibility.png`` and ``qualitative.png`` into ``out_dir``
    (atomically); returns their paths."""
    from egopose.viz.io import save_figure

    out_dir = Path(out_dir)
    paths = [
        save_figure(per_keypoint_figure(results), out_dir / "per_keypoint.png"),
        save_figure(visibility_figure(results), out_dir / "visibility.png"),
    ]
    if qualitative_frames > 0 and len(indices):
        rows = sample_rows(gt, qualitative_frames, seed=seed)
        fig = qualitative_figure(dataset, indices, rows, gt, predictions)
        paths.append(save_figure(fig, out_dir / "qualitative.png"))
    return [str(p) for p in paths]
