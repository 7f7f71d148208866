"""Pictures of synthetic samples and dataset statistics (``egopose show sample`` / ``stats``).

Design. :func:`sample_figure` lays one frame out as the paper's Fig. 1: the fisheye composite
with the foreground mask tinted by part and the keypoints marked (filled: visible, hollow: in
the field of view but occluded), the motion history window that ends at the frame
(:func:`egopose.viz.draw_mhi`), and the 3D skeleton in the body-local frame (docs/conventions.md:
origin at the hips, y up, facing +z, +x the wearer's left) with the camera and its ``f`` (red)
and ``u`` (green). :func:`stats_figure` draws the per-keypoint and per-part visibility and the
distribution of ``g`` (camera height / standing camera height). Plain arrays in, a matplotlib
``Figure`` out (no pyplot state); save with :func:`egopose.viz.save_figure`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from egopose.geometry import invert_transform, transform_points
from egopose.skeleton.keypoints import BONES, KEYPOINTS, bone_indices
from egopose.viz.mhi import _F_COLOR, _U_COLOR, _bone_color, draw_mhi

if TYPE_CHECKING:
    from egopose.data import SyntheticDataset

__all__ = [
    "G_SEATED_MAX",
    "G_STANDING_MIN",
    "dataset_sample_figure",
    "sample_figure",
    "stats_figure",
]

G_STANDING_MIN = 0.9
"""``g`` at or above this counts as standing (upright, walking) in the statistics."""
G_SEATED_MAX = 0.75
"""``g`` below this counts as lowered (sitting, squatting, kneeling, bending far)."""


def _part_overlay(rgb: np.ndarray, labels: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The composite with the mask tinted by part label (45 % colour)."""
    cmap = colormaps["tab20"]
    colours = np.array([cmap(i % 20)[:3] for i in range(int(labels.max()) + 1)])
    img = rgb.astype(np.float64) / 255.0
    tint = colours[labels]
    alpha = 0.45 * mask[..., None]
    return np.clip(img * (1 - alpha) + tint * alpha, 0, 1)


def _body_to_plot(p: np.ndarray) -> np.ndarray:
    # body (x left, y up, z forward) -> plot (forward, left, up) so "up" is the plot's z
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 2], p[..., 0], p[..., 1]], axis=-1)


def sample_figure(
    rgb: np.ndarray,
    mask: np.ndarray,
    labels: np.ndarray,
    uv: np.ndarray,
    in_fov: np.ndarray,
    visible: np.ndarray,
    motion: np.ndarray,
    window_times_s: np.ndarray,
    keypoints_body_m: np.ndarray,
    cam_body_m: np.ndarray,
    f_body: np.ndarray,
    u_body: np.ndarray,
    *,
    title: str = "",
    dpi: int = 100,
) -> Figure:
    """One synthetic frame as composite + mask, motion history window, 3D skeleton with f and u.

    Args:
        rgb: ``(H, W, 3)`` uint8 composite.
        mask: ``(H, W)`` bool foreground; ``labels`` ``(H, W)`` part labels.
        uv: ``(17, 2)`` keypoint pixels; ``in_fov``, ``visible`` ``(17,)`` bool.
        motion: ``(13, window)`` motion history window ending at this frame.
        window_times_s: ``(window,)`` times of its columns.
        keypoints_body_m: ``(17, 3)`` in the body-local frame.
        cam_body_m: ``(3,)`` camera position in the body-local frame.
        f_body, u_body: ``(3,)`` camera axes in the body-local frame.
        title: figure title.
        dpi: resolution (the figure is 15 x 5 inches).
    """
    fig = Figure(figsize=(15.0, 5.0), dpi=dpi)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.5, 1.0), left=0.03, right=0.98, wspace=0.4)
    ax = fig.add_subplot(grid[0, 0])
    ax.imshow(_part_overlay(rgb, labels, mask), interpolation="nearest")
    ax.contour(mask.astype(float), levels=[0.5], colors="white", linewidths=0.6)
    for k in range(len(KEYPOINTS)):
        if in_fov[k]:
            face = "yellow" if visible[k] else "none"
            ax.plot(*uv[k], "o", markersize=5, markeredgecolor="yellow", markerfacecolor=face)
    ax.set_title(
        f"composite + mask ({mask.mean() * 100:.1f} % fg); keypoints: "
        f"{int(visible.sum())} visible, {int((in_fov & ~visible).sum())} occluded",
        fontsize=8,
    )
    ax.set_xticks([])
    ax.set_yticks([])

    ax_mhi = fig.add_subplot(grid[0, 1])
    image = draw_mhi(ax_mhi, motion, window_times_s)
    fig.colorbar(image, ax=ax_mhi, fraction=0.04, pad=0.02)
    ax_mhi.set_title("motion history window (symlog), newest at right", fontsize=9)

    ax3 = fig.add_subplot(grid[0, 2], projection="3d")
    kp = np.asarray(keypoints_body_m, dtype=np.float64)

    kp_p = _body_to_plot(kp)
    for (i, j), (a, b) in zip(bone_indices(), BONES, strict=True):
        ax3.plot(*kp_p[[i, j]].T, color=_bone_color(a, b), linewidth=2.0)
    cam = _body_to_plot(cam_body_m)
    ax3.scatter(*cam, color="black", marker="s", s=18)
    for vec, colour, name in ((f_body, _F_COLOR, "f"), (u_body, _U_COLOR, "u")):
        d = _body_to_plot(vec) * 0.35
        ax3.quiver(*cam, *d, color=colour, linewidth=2.0, arrow_length_ratio=0.25)
        ax3.text(*(cam + d * 1.1), name, color=colour, fontsize=10)
    pts = np.vstack([kp_p, cam[None]])
    centre = (pts.max(0) + pts.min(0)) / 2
    half = max(float((pts.max(0) - pts.min(0)).max()) / 2, 0.5)
    ax3.set_xlim(centre[0] - half, centre[0] + half)
    ax3.set_ylim(centre[1] - half, centre[1] + half)
    ax3.set_zlim(centre[2] - half, centre[2] + half)
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_xlabel("forward z (m)", fontsize=7)
    ax3.set_ylabel("left x (m)", fontsize=7)
    ax3.set_zlabel("up y (m)", fontsize=7)
    ax3.tick_params(labelsize=6)
    ax3.view_init(elev=15, azim=-120)
    ax3.set_title("body-local skeleton; camera f (red), u (green)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def stats_figure(stats: Mapping[str, Any], *, dpi: int = 100) -> Figure:
    """Per-keypoint and per-part visibility bars and the ``g`` histogram of :func:`stats` JSON.

    Args:
        stats: the ``egopose show stats`` document (``keypoint_visible``, ``keypoint_in_fov``,
            ``part_visible``, ``g_histogram``, totals).
        dpi: resolution.
    """
    fig = Figure(figsize=(15.0, 5.0), dpi=dpi)
    grid = fig.add_gridspec(1, 3, left=0.05, right=0.98, wspace=0.45, bottom=0.25)
    ax = fig.add_subplot(grid[0, 0])
    names: Sequence[str] = list(stats["keypoint_visible"])
    x = np.arange(len(names))
    ax.bar(x, [stats["keypoint_in_fov"][n] for n in names], color="#cccccc", label="in FOV")
    ax.bar(x, [stats["keypoint_visible"][n] for n in names], color="#1f77b4", label="visible")
    ax.set_xticks(x, names, rotation=75, fontsize=7)
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction of frames")
    ax.legend(fontsize=7)
    ax.set_title("keypoints", fontsize=9)

    ax = fig.add_subplot(grid[0, 1])
    parts = [p for p in stats["part_visible"] if p != "background"]
    x = np.arange(len(parts))
    ax.bar(x, [stats["part_visible"][p] for p in parts], color="#ff7f0e")
    ax.set_xticks(x, parts, rotation=75, fontsize=7)
    ax.set_ylim(0, 1)
    ax.set_title(
        f"body parts in the image (any part: {stats['any_part_visible']:.2f} of frames)",
        fontsize=9,
    )

    ax = fig.add_subplot(grid[0, 2])
    edges = np.asarray(stats["g_histogram"]["edges"])
    counts = np.asarray(stats["g_histogram"]["counts"], dtype=np.float64)
    ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="#2ca02c")
    ax.axvline(G_SEATED_MAX, color="black", linestyle=":", linewidth=1)
    ax.axvline(G_STANDING_MIN, color="black", linestyle="--", linewidth=1)
    ax.set_xlabel("g = camera height / standing camera height")
    ax.set_ylabel("frames")
    ax.set_title(
        f"g: lowered (< {G_SEATED_MAX}) {stats['g_lowered_fraction']:.2f}, "
        f"standing (>= {G_STANDING_MIN}) {stats['g_standing_fraction']:.2f}",
        fontsize=9,
    )
    fig.suptitle(
        f"{stats['dataset']}: {stats['frames']} frames, {stats['sequences']} sequences "
        f"({stats['split']})",
        fontsize=10,
    )
    return fig


def dataset_sample_figure(ds: SyntheticDataset, index: int) -> Figure:
    """:func:`sample_figure` for frame ``index`` of a dataset opened with mask, labels and rgb
    fields and a motion window (the paper's Fig. 1 layout)."""
    s = ds[index]
    if s.rgb is None or s.mask is None or s.labels is None or s.motion is None:
        raise ValueError(
            "dataset_sample_figure needs the fields mask, labels, rgb and a motion window"
        )
    window = s.motion.shape[-1]
    cam_body = transform_points(invert_transform(s.T_world_body), s.T_world_cam[:3, 3])
    times_s = (s.frame_index - np.arange(window - 1, -1, -1)) / ds.fps
    return sample_figure(
        s.rgb,
        s.mask,
        s.labels,
        s.uv,
        s.in_fov,
        s.visible,
        s.motion,
        times_s,
        s.keypoints_body_m,
        cam_body,
        s.f_body,
        s.u_body,
        title=(
            f"{s.sequence_id} ({s.subject}) frame {s.frame_index} (t = {s.time_s:.2f} s), "
            f"g = {s.g:.3f}"
        ),
    )
