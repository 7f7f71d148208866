"""Pictures of the motion history image above skeleton snapshots (the paper's Fig. 3 layout).

Design. :func:`mhi_figure` takes plain arrays: the ``(13, W)`` columns of one window, the window's
times, and for each snapshot the body in a *side view* (body-local forward ``z`` to the right,
world height ``y`` up, so the floor is a line at 0 and a squat or a bow reads at a glance) with the
camera's ``f`` and ``u`` drawn as arrows from the camera. The left side of the body is blue, the
right side orange. Frames and axes follow docs/conventions.md.

The rows of the image differ in scale by an order of magnitude (a walk's ``a·d̂`` is ~0.4, its
``R − I`` entries ~0.01), so the default colour scale is a symmetric log (linear below
``linthresh``) with a diverging colormap centred on zero; ``symlog=False`` shows the linear values.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib import colors
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import AxesImage

from egopose.camera.rig import CameraTrajectory
from egopose.features.motion_history import NUM_MHI_ROWS
from egopose.skeleton.keypoints import BONES, HEAD, bone_indices
from egopose.skeleton.types import BodyPoses

__all__ = [
    "SideViewSnapshot",
    "draw_mhi",
    "draw_side_view",
    "mhi_figure",
    "mhi_window_figure",
    "side_view_snapshot",
]

_LEFT_COLOR = "#1f77b4"
_RIGHT_COLOR = "#ff7f0e"
_CENTRE_COLOR = "#444444"
_F_COLOR = "#d62728"
_U_COLOR = "#2ca02c"
# Row i of the image: entry (row, column) of R - I for i < 9, then the axes of d, then the height.
_ROW_TICKS = (
    *(f"{r}{c}" for r in "xyz" for c in "xyz"),
    "x",
    "y",
    "z",
    "",
)
_GROUPS = (
    (r"$R-I$" + "\n(9)", 0, 9),
    (r"$a\,\hat{d}$" + "\n(3)", 9, 12),
    (r"$c\,(g-m)$", 12, 13),
)


@dataclass(frozen=True)
class SideViewSnapshot:
    """One body pose in the side view: first coordinate forward (m), second height (m).

    Attributes:
        time_s: the frame's time.
        keypoints_m: ``(17, 2)`` keypoints (order ``KEYPOINTS``).
        cam_m: ``(2,)`` camera position.
        f: ``(2,)`` the camera's forward axis, projected (not renormalised).
        u: ``(2,)`` the camera's up axis, projected.
    """

    time_s: float
    keypoints_m: np.ndarray
    cam_m: np.ndarray
    f: np.ndarray
    u: np.ndarray


def side_view_snapshot(
    time_s: float,
    keypoints_body_m: np.ndarray,
    hip_height_m: float,
    cam_body_m: np.ndarray,
    f_body: np.ndarray,
    u_body: np.ndarray,
) -> SideViewSnapshot:
    """Project one frame into the side view (body-local ``z`` forward, world height up).

    Args:
        time_s: the frame's time.
        keypoints_body_m: ``(17, 3)`` keypoints in the body-local frame (origin at the hips).
        hip_height_m: the hip centre's world height (body-local ``y`` + this = world ``y``).
        cam_body_m: ``(3,)`` camera position in the body-local frame.
        f_body, u_body: ``(3,)`` camera axes in the body-local frame.
    """
    kp = np.asarray(keypoints_body_m, dtype=np.float64)
    lift = np.array([0.0, hip_height_m])
    return SideViewSnapshot(
        time_s=float(time_s),
        keypoints_m=kp[:, [2, 1]] + lift,
        cam_m=np.asarray(cam_body_m, dtype=np.float64)[[2, 1]] + lift,
        f=np.asarray(f_body, dtype=np.float64)[[2, 1]],
        u=np.asarray(u_body, dtype=np.float64)[[2, 1]],
    )


def _bone_color(a: str, b: str) -> str:
    names = a + b
    if "left_" in names and "right_" not in names:
        return _LEFT_COLOR
    if "right_" in names and "left_" not in names:
        return _RIGHT_COLOR
    return _CENTRE_COLOR


def draw_mhi(
    ax: Axes,
    columns: np.ndarray,
    times_s: np.ndarray,
    *,
    symlog: bool = True,
    linthresh: float = 0.01,
) -> AxesImage:
    """Draw ``(13, W)`` motion history columns as an image with labelled row groups.

    Args:
        ax: where to draw.
        columns: ``(13, W)``, oldest first.
        times_s: ``(W,)`` time of each column.
        symlog: symmetric-log colour scale (linear below ``linthresh``); else linear.
        linthresh: the linear range of the symlog scale.

    Returns:
        The image (pass it to ``fig.colorbar``).
    """
    columns = np.asarray(columns, dtype=np.float64)
    times_s = np.asarray(times_s, dtype=np.float64)
    if columns.ndim != 2 or columns.shape[0] != NUM_MHI_ROWS:
        raise ValueError(f"columns has shape {columns.shape}, want ({NUM_MHI_ROWS}, W)")
    if times_s.shape != (columns.shape[1],):
        raise ValueError(f"times_s has shape {times_s.shape}, want ({columns.shape[1]},)")
    limit = max(float(np.abs(columns).max()), 1e-6)
    if symlog:
        norm: colors.Normalize = colors.SymLogNorm(
            linthresh=min(linthresh, limit), vmin=-limit, vmax=limit, base=10
        )
    else:
        norm = colors.Normalize(vmin=-limit, vmax=limit)
    dt = float(times_s[1] - times_s[0]) if len(times_s) > 1 else 1.0
    extent = (times_s[0] - dt / 2, times_s[-1] + dt / 2, NUM_MHI_ROWS - 0.5, -0.5)
    image = ax.imshow(
        columns, cmap="RdBu_r", norm=norm, aspect="auto", interpolation="nearest", extent=extent
    )
    ax.set_yticks(range(NUM_MHI_ROWS), _ROW_TICKS, fontsize=7)
    for _, start, _stop in _GROUPS[1:]:
        ax.axhline(start - 0.5, color="black", linewidth=1.2)
    for label, start, stop in _GROUPS:
        ax.annotate(
            label,
            xy=(-0.035, 1 - (start + stop) / 2 / NUM_MHI_ROWS),
            xycoords="axes fraction",
            ha="right",
            va="center",
            fontsize=10,
        )
    ax.set_xlabel("time (s)", fontsize=9)
    return image


def draw_side_view(ax: Axes, snap: SideViewSnapshot, *, arrow_m: float = 0.3) -> None:
    """Draw one stick figure in the side view with the camera's f (red) and u (green)."""
    kp = snap.keypoints_m
    for (i, j), (a, b) in zip(bone_indices(), BONES, strict=True):
        ax.plot(kp[[i, j], 0], kp[[i, j], 1], color=_bone_color(a, b), linewidth=1.8)
    head = kp[HEAD]
    ax.plot(*head, "o", color=_CENTRE_COLOR, markersize=3)
    ax.plot(*snap.cam_m, "s", color="black", markersize=3)
    for vec, color in ((snap.f, _F_COLOR), (snap.u, _U_COLOR)):
        tip = snap.cam_m + arrow_m * vec
        ax.annotate(
            "",
            xy=(float(tip[0]), float(tip[1])),
            xytext=(float(snap.cam_m[0]), float(snap.cam_m[1])),
            arrowprops={"arrowstyle": "->", "color": color, "linewidth": 1.6},
        )
    ax.axhline(0.0, color="#999999", linewidth=0.8)
    ax.set_title(f"t = {snap.time_s:.2f} s", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_visible(False)


def mhi_figure(
    columns: np.ndarray,
    times_s: np.ndarray,
    snapshots: Sequence[SideViewSnapshot],
    *,
    title: str = "",
    symlog: bool = True,
    figsize_in: tuple[float, float] = (14.0, 7.0),
    dpi: int = 100,
) -> Figure:
    """The motion history image of a window above side-view snapshots of the same window.

    Args:
        columns: ``(13, W)`` the window's columns.
        times_s: ``(W,)`` their times.
        snapshots: the poses to draw below (their times are marked on the image).
        title: figure title.
        symlog: colour scale (see :func:`draw_mhi`).
        figsize_in: figure size in inches; the PNG is ``figsize_in * dpi`` pixels.
        dpi: resolution.

    Returns:
        A matplotlib figure (not attached to pyplot; save it with
        :func:`egopose.viz.save_figure`).
    """
    fig = Figure(figsize=figsize_in, dpi=dpi)
    K = max(len(snapshots), 1)
    grid = fig.add_gridspec(
        2, K, height_ratios=(1.0, 1.5), left=0.1, right=0.92, top=0.92, bottom=0.04, hspace=0.3
    )
    ax_mhi = fig.add_subplot(grid[0, :])
    image = draw_mhi(ax_mhi, columns, times_s, symlog=symlog)
    box = ax_mhi.get_position()
    cax = fig.add_axes((0.93, box.y0, 0.012, box.height))
    bar = fig.colorbar(image, cax=cax)
    bar.set_label("value" + (" (symlog scale)" if symlog else ""), fontsize=8)
    bar.ax.tick_params(labelsize=7)
    for snap in snapshots:
        ax_mhi.axvline(snap.time_s, color="black", linestyle=":", linewidth=0.9)

    arrow_m = 0.3
    if snapshots:
        pts = np.concatenate(
            [
                np.vstack([s.keypoints_m, s.cam_m + arrow_m * s.f, s.cam_m + arrow_m * s.u])
                for s in snapshots
            ]
        )
        lo = pts.min(axis=0) - 0.08
        hi = pts.max(axis=0) + 0.08
        lo[1] = min(lo[1], -0.05)
        half_width = max((hi[0] - lo[0]) / 2, 0.45)
        centre = (hi[0] + lo[0]) / 2
        for k, snap in enumerate(snapshots):
            ax = fig.add_subplot(grid[1, k])
            draw_side_view(ax, snap, arrow_m=arrow_m)
            ax.set_xlim(centre - half_width, centre + half_width)
            ax.set_ylim(lo[1], hi[1])
        fig.text(
            0.1,
            0.005,
            "side view, facing right: left limbs blue, right limbs orange; "
            "camera (square) f red, u green; floor grey",
            fontsize=8,
            va="bottom",
        )
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def mhi_window_figure(
    body: BodyPoses,
    traj: CameraTrajectory,
    columns: np.ndarray,
    start: int,
    stop: int,
    *,
    snapshots: int = 8,
    title: str = "",
    symlog: bool = True,
) -> Figure:
    """:func:`mhi_figure` for frames ``[start, stop)`` of a body and its head camera.

    Snapshots are spread evenly over the window; the camera is placed in each snapshot's
    body-local frame, so the side views show the same head pose the image encodes.
    """
    from egopose.geometry import invert_transform, transform_points

    frames = np.unique(np.linspace(start, stop - 1, snapshots).round().astype(int))
    Ts_body_world = invert_transform(body.Ts_world_body[frames])
    cams_body = transform_points(Ts_body_world, traj.Ts_world_cam[frames, :3, 3])
    snaps = [
        side_view_snapshot(
            k / body.fps,
            body.keypoints_body_m[k],
            float(body.Ts_world_body[k, 1, 3]),
            cams_body[i],
            traj.f_body[k],
            traj.u_body[k],
        )
        for i, k in enumerate(frames)
    ]
    times_s = np.arange(start, stop) / body.fps
    return mhi_figure(columns[:, start:stop], times_s, snaps, title=title, symlog=symlog)
