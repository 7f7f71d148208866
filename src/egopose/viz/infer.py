"""Pictures for ``egopose infer``: a per-frame overlay (OpenCV) and the global trajectory figure.

:func:`overlay_frame` returns the frame as the model saw it (mask tinted, 2D skeleton drawn, status
at the top left) beside a square panel with the body-local skeleton in two orthographic views:

- FRONT (left half): the viewer stands in front of the wearer, looking along ``-z``: screen
  right = ``+x_body`` (the wearer's left appears on the viewer's right), screen up = ``+y_body``;
- SIDE (right half): screen right = ``+z_body`` (forward), screen up = ``+y_body``.

Both put the hip centre at a fixed place, 1.1 m below the top and 1.0 m above the bottom. Left
limbs are blue, right limbs amber, the centre line light grey; the head's ``f`` is a red arrow
and ``u`` a green one. :func:`trajectory_figure` is the paper's Fig. 11: the camera path and
world skeletons in 3D (world ``+y`` drawn up) beside a top-down ``x``-``z`` view seen from above
(``+x`` right, ``+z`` down the page). Frames follow docs/conventions.md; pixel centres at integers.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from matplotlib import colormaps
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from egopose.camera.fisheye import FisheyeCamera
from egopose.skeleton.keypoints import (
    BONES,
    HEAD,
    KEYPOINTS,
    NUM_KEYPOINTS,
    bone_indices,
)
from egopose.viz.mhi import _bone_color

__all__ = ["overlay_frame", "skeleton_uv", "trajectory_figure"]

_RGB = tuple[int, int, int]
_LEFT_RGB: _RGB = (40, 150, 255)
_RIGHT_RGB: _RGB = (255, 170, 0)
_CENTRE_RGB: _RGB = (235, 235, 235)
_F_RGB: _RGB = (230, 40, 40)
_U_RGB: _RGB = (40, 210, 70)
_MASK_RGB: _RGB = (255, 80, 40)
_MASK_ALPHA = 0.45
_PANEL_RGB: _RGB = (24, 24, 24)
_GUIDE_RGB: _RGB = (80, 80, 80)
_STATUS_RGB: dict[str, _RGB] = {
    "ok": (60, 220, 90),
    "warming_up": (255, 210, 60),
    "tracking_lost": (255, 70, 70),
}
_TEXT_RGB: _RGB = (255, 255, 255)

_ABOVE_M = 1.1  # visible above the hip centre in the body panel
_BELOW_M = 1.0  # visible below it
_F_ARROW_M = 0.3
_U_ARROW_M = 0.2
_MAX_ABS_PX = 1e5  # beyond this a pixel coordinate is treated as invalid (keeps cv2 ints finite)
_SHIFT = 4  # cv2 fractional bits: coordinates are drawn to 1/16 px
_BONE_IJ = bone_indices()


def _side_rgb(name: str) -> _RGB:
    if "left" in name:
        return _LEFT_RGB
    if "right" in name:
        return _RIGHT_RGB
    return _CENTRE_RGB


_JOINT_RGB: tuple[_RGB, ...] = tuple(_side_rgb(n) for n in KEYPOINTS)
_BONE_RGB: tuple[_RGB, ...] = tuple(
    _LEFT_RGB
    if "left" in a + b and "right" not in a + b
    else _RIGHT_RGB
    if "right" in a + b and "left" not in a + b
    else _CENTRE_RGB
    for a, b in BONES
)


def _fixed(pt: np.ndarray) -> tuple[int, int]:
    """A pixel position (centres at integers) as cv2's fixed-point integers (``shift`` bits)."""
    scale = 1 << _SHIFT
    return int(round(float(pt[0]) * scale)), int(round(float(pt[1]) * scale))


def _text_scale(height: int) -> tuple[float, int]:
    """Font scale and line step (px) that read well at this image height."""
    scale = max(0.3, 0.4 * height / 256)
    return scale, int(round(30 * scale)) + 2


def _put_text(img: np.ndarray, text: str, org: tuple[int, int], rgb: _RGB, scale: float) -> None:
    """Text with a dark outline, so it reads on any background. The outline is the same
    1-px text shifted by one pixel each way (a thicker stroke would advance the glyphs further
    and the outline would run ahead of the text)."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    x, y = org
    for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1), (0, -1), (0, 1), (-1, 0), (1, 0)):
        cv2.putText(img, text, (x + dx, y + dy), font, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, text, org, font, scale, rgb, 1, cv2.LINE_AA)


def _tint_mask(img: np.ndarray, mask: np.ndarray) -> None:
    """Blend ``_MASK_RGB`` into the pixels of ``mask``, resampled (nearest, at pixel centres)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask has shape {mask.shape}, want (n, n)")
    H, W = img.shape[:2]
    rows = ((np.arange(H) + 0.5) * (mask.shape[0] / H)).astype(np.intp)
    cols = ((np.arange(W) + 0.5) * (mask.shape[1] / W)).astype(np.intp)
    full = mask[rows[:, None], cols[None, :]]
    blended = (1.0 - _MASK_ALPHA) * img[full] + _MASK_ALPHA * np.asarray(_MASK_RGB, np.float64)
    img[full] = np.clip(np.rint(blended), 0, 255).astype(np.uint8)


def _draw_skeleton_2d(
    img: np.ndarray, pts: np.ndarray, ok: np.ndarray, thickness: int, radius: int
) -> None:
    """Bones between valid points, then a dot at each valid point (``pts`` in pixels)."""
    for (i, j), rgb in zip(_BONE_IJ, _BONE_RGB, strict=True):
        if ok[i] and ok[j]:
            cv2.line(img, _fixed(pts[i]), _fixed(pts[j]), rgb, thickness, cv2.LINE_AA, _SHIFT)
    for k in np.flatnonzero(ok):
        cv2.circle(img, _fixed(pts[k]), radius << _SHIFT, _JOINT_RGB[k], -1, cv2.LINE_AA, _SHIFT)


def _usable_points(pts: np.ndarray | None, valid: np.ndarray | None, dim: int) -> np.ndarray:
    """Which of the 17 points are drawable: given valid, finite and not absurdly far out."""
    if pts is None:
        return np.zeros(NUM_KEYPOINTS, dtype=bool)
    if pts.shape != (NUM_KEYPOINTS, dim):
        raise ValueError(f"points have shape {pts.shape}, want ({NUM_KEYPOINTS}, {dim})")
    ok = np.isfinite(pts).all(axis=1) & (np.abs(np.nan_to_num(pts)) <= _MAX_ABS_PX).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(NUM_KEYPOINTS)
    return ok


def _view_px(p: np.ndarray, *, origin: np.ndarray, scale: float, horizontal: int) -> np.ndarray:
    """Screen pixels of body points in an orthographic view (x = ``p[horizontal]``, y = ``-p[1]``).

    Module level, not a closure: the jaxtyping test hook would re-decorate a closure per call.
    """
    return origin + scale * np.stack([p[..., horizontal], -p[..., 1]], axis=-1)


def _draw_body_view(
    panel: np.ndarray,
    kp: np.ndarray,
    ok: np.ndarray,
    vectors: list[tuple[np.ndarray, float, _RGB]],
    *,
    x0: int,
    width: int,
    horizontal: int,
    label: str,
    thickness: int,
    radius: int,
    font: float,
) -> None:
    """One orthographic view: screen x = ``kp[:, horizontal]``, screen y = ``-kp[:, 1]``."""
    H = panel.shape[0]
    s = H / (_ABOVE_M + _BELOW_M)
    origin = np.array([x0 + (width - 1) / 2, _ABOVE_M * s - 0.5])
    to_px = functools.partial(_view_px, origin=origin, scale=s, horizontal=horizontal)
    for d in (np.array([4.0, 0.0]), np.array([0.0, 4.0])):  # a small cross at the hip centre
        cv2.line(panel, _fixed(origin - d), _fixed(origin + d), _GUIDE_RGB, 1, cv2.LINE_AA, _SHIFT)
    _put_text(panel, label, (x0 + 4, int(round(14 * font / 0.4))), _TEXT_RGB, font)
    pts = to_px(np.nan_to_num(kp))
    _draw_skeleton_2d(panel, pts, ok, thickness, radius)
    if ok[HEAD]:
        for vec, length_m, rgb in vectors:
            tip = to_px(np.nan_to_num(kp[HEAD]) + length_m * vec)
            cv2.arrowedLine(
                panel, _fixed(pts[HEAD]), _fixed(tip), rgb, thickness, cv2.LINE_AA, _SHIFT, 0.3
            )


def _body_panel(
    H: int,
    keypoints_body_m: np.ndarray | None,
    f_body: np.ndarray | None,
    u_body: np.ndarray | None,
) -> np.ndarray:
    """The ``(H, H, 3)`` panel: FRONT view in the left half, SIDE view in the right half."""
    panel = np.empty((H, H, 3), dtype=np.uint8)
    panel[:] = _PANEL_RGB
    font, _ = _text_scale(H)
    kp = None if keypoints_body_m is None else np.asarray(keypoints_body_m, dtype=np.float64)
    ok = _usable_points(kp, None, 3)
    if kp is None or not ok.any():
        _put_text(panel, "no pose", (H // 2 - int(35 * font / 0.4), H // 2), _TEXT_RGB, font)
        return panel
    vectors = []
    for vec, length_m, rgb in ((f_body, _F_ARROW_M, _F_RGB), (u_body, _U_ARROW_M, _U_RGB)):
        if vec is not None and np.isfinite(np.asarray(vec, dtype=np.float64)).all():
            vectors.append((np.asarray(vec, dtype=np.float64).reshape(3), length_m, rgb))
    half = H // 2
    thickness = max(1, int(round(H / 128)))
    radius = max(1, int(round(H / 128)))
    for x0, width, horizontal, label in ((0, half, 0, "front"), (half, H - half, 2, "side  fwd >")):
        _draw_body_view(
            panel,
            kp,
            ok,
            vectors,
            x0=x0,
            width=width,
            horizontal=horizontal,
            label=label,
            thickness=thickness,
            radius=radius,
            font=font,
        )
    cv2.line(panel, (half, 0), (half, H - 1), _GUIDE_RGB, 1)
    bottom = H - 6
    _put_text(panel, "R", (4, bottom), _RIGHT_RGB, font)
    _put_text(panel, "L", (half - 4 - int(10 * font / 0.4), bottom), _LEFT_RGB, font)
    return panel


def overlay_frame(
    image: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    uv_valid: np.ndarray | None = None,
    keypoints_body_m: np.ndarray | None = None,
    f_body: np.ndarray | None = None,
    u_body: np.ndarray | None = None,
    status: str = "ok",
    text: str = "",
) -> np.ndarray:
    """One frame of the inference video: the input with its predictions, beside the body panel.

    Args:
        image: ``(H, W, 3)`` uint8 RGB, the frame as the model saw it (training camera).
        mask: ``(n, n)`` bool predicted foreground at any resolution (resampled nearest), tinted.
        uv: ``(17, 2)`` keypoint pixels in ``image``; NaN entries are not drawn.
        uv_valid: ``(17,)`` which of ``uv`` to draw (default: every finite one).
        keypoints_body_m: ``(17, 3)`` body-local keypoints (metres); None or all NaN: "no pose".
        f_body, u_body: ``(3,)`` head facing / up vectors in the body-local frame (arrows).
        status: the estimator's state (``ok``, ``warming_up``, ``tracking_lost``, ...).
        text: a second line under the status (e.g. frame number and time).

    Returns:
        A new ``(H, W + H, 3)`` uint8 RGB array; ``image`` is not modified.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image has shape {image.shape} {image.dtype}, want (H, W, 3) uint8")
    H, W = image.shape[:2]
    out = np.empty((H, W + H, 3), dtype=np.uint8)
    left = out[:, :W]
    left[:] = image
    if mask is not None:
        _tint_mask(left, mask)
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float64)
        ok = _usable_points(uv, uv_valid, 2)
        thickness = max(1, int(round(H / 128)))
        radius = max(2, int(round(H / 96)))
        _draw_skeleton_2d(left, np.nan_to_num(uv), ok, thickness, radius)
    font, step = _text_scale(H)
    _put_text(left, status, (4, step - 4), _STATUS_RGB.get(status, _TEXT_RGB), font)
    if text:
        _put_text(left, text, (4, 2 * step - 4), _TEXT_RGB, font)
    out[:, W:] = _body_panel(H, keypoints_body_m, f_body, u_body)
    return out


def skeleton_uv(
    keypoints_world: np.ndarray, T_world_cam: np.ndarray, camera: FisheyeCamera
) -> tuple[np.ndarray, np.ndarray]:
    """Project world keypoints into a tracked camera: ``p_cam = R^T (p - t)``, then the fisheye.

    Args:
        keypoints_world: ``(17, 3)`` world points (NaN rows allowed).
        T_world_cam: ``(4, 4)`` the camera pose (OpenCV camera frame).
        camera: the camera model.

    Returns:
        ``uv (17, 2)`` pixels and ``valid (17,)``: finite input, in the field of view and image.
    """
    p_world = np.asarray(keypoints_world, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if p_world.shape != (NUM_KEYPOINTS, 3) or T.shape != (4, 4):
        raise ValueError(f"got keypoints {p_world.shape} and T {T.shape}, want (17, 3), (4, 4)")
    p_cam = (p_world - T[:3, 3]) @ T[:3, :3]  # row-vector form of R^T (p - t)
    uv, valid = camera.project(p_cam)
    uv = np.asarray(uv, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(p_cam).all(axis=1) & np.isfinite(uv).all(1)
    return uv, valid


def _sample_frames(times_s: np.ndarray, usable: np.ndarray, every_s: float) -> list[int]:
    """The first usable frame, then each next usable one at least ``every_s`` after the last."""
    picked: list[int] = []
    last = -np.inf
    for k in np.flatnonzero(usable)[np.argsort(times_s[usable], kind="stable")]:
        if times_s[k] >= last + every_s - 1e-9:
            picked.append(int(k))
            last = float(times_s[k])
    return picked


def _bone_segments(kp: np.ndarray, dims: tuple[int, ...]) -> tuple[np.ndarray, list[str]]:
    """Segments ``(B, 2, len(dims))`` of the bones with both ends finite, and their colours."""
    segs, cols = [], []
    for (i, j), (a, b) in zip(_BONE_IJ, BONES, strict=True):
        if np.isfinite(kp[[i, j]]).all():
            segs.append(kp[[i, j]][:, list(dims)])
            cols.append(_bone_color(a, b))
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, len(dims)), cols


def trajectory_figure(
    cam_positions_world: np.ndarray,
    keypoints_world: np.ndarray,
    valid: np.ndarray,
    times_s: np.ndarray,
    *,
    every_s: float = 1.0,
    title: str = "",
) -> Figure:
    """The global trajectory (the paper's Fig. 11): 3D view and top-down view side by side.

    The camera path is coloured by time (viridis, start green circle, end red square); the world
    skeletons of usable frames (``valid`` and not all NaN) are drawn every ``every_s`` seconds, one
    line collection each (gid ``"skeleton"``) in both panels; the top-down panel also marks their
    heads. In 3D, world ``(x, y, z)`` is plotted as ``(x, z, y)`` with the
    ``z`` axis reversed, so up is up and the view is not mirrored.

    Args:
        cam_positions_world: ``(N, 3)`` camera positions.
        keypoints_world: ``(N, 17, 3)`` world keypoints, NaN where invalid.
        valid: ``(N,)`` frames with a pose.
        times_s: ``(N,)`` frame times.
        every_s: spacing of the drawn skeletons.
        title: figure title (a note is added when no frame has a pose).

    Returns:
        A figure with two axes (3D left, top-down right), not attached to pyplot.
    """
    cams = np.asarray(cam_positions_world, dtype=np.float64)
    kps = np.asarray(keypoints_world, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    times_s = np.asarray(times_s, dtype=np.float64)
    N = len(cams)
    shapes = (cams.shape, kps.shape, valid.shape, times_s.shape)
    if shapes != ((N, 3), (N, NUM_KEYPOINTS, 3), (N,), (N,)):
        raise ValueError(f"shapes {shapes}, want (N, 3), (N, 17, 3), (N,), (N,)")
    if not every_s > 0:
        raise ValueError(f"every_s must be > 0, got {every_s!r}")
    usable = valid & np.isfinite(kps).any(axis=(1, 2))
    frames = _sample_frames(times_s, usable, every_s)

    fig = Figure(figsize=(13.0, 6.0), dpi=100)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = colormaps["viridis"]
    if N > 1:
        span = float(times_s.max() - times_s.min())
        t_norm = (times_s - times_s.min()) / span if span > 0 else np.zeros(N)
        seg_cols = cmap(0.5 * (t_norm[:-1] + t_norm[1:]))
        path3 = np.stack([cams[:-1], cams[1:]], axis=1)[..., [0, 2, 1]]
        ax3.add_collection3d(Line3DCollection(path3, colors=seg_cols, linewidths=2.0, gid="path"))
        path2 = np.stack([cams[:-1], cams[1:]], axis=1)[..., [0, 2]]
        ax2.add_collection(LineCollection(list(path2), colors=seg_cols, linewidths=2.0, gid="path"))
    for k in frames:
        segs3, cols = _bone_segments(kps[k], (0, 2, 1))
        ax3.add_collection3d(Line3DCollection(segs3, colors=cols, linewidths=1.2, gid="skeleton"))
        segs2, cols = _bone_segments(kps[k], (0, 2))
        ax2.add_collection(
            LineCollection(list(segs2), colors=cols, linewidths=0.9, alpha=0.7, gid="skeleton")
        )
    if frames:
        heads = kps[frames, HEAD]
        ax2.plot(heads[:, 0], heads[:, 2], "o", color="#444444", markersize=3, label="head")
    if N:
        # Labels on opposite sides of their markers, so a short path keeps them apart.
        ends = [(0, "o", "#2ca02c", "start", (5, 5)), (-1, "s", "#d62728", "end", (5, -12))]
        for idx, marker, color, word, offset in ends[: 1 if N == 1 else 2]:
            c = cams[idx]
            ax3.plot([c[0]], [c[2]], [c[1]], marker, color=color, markersize=7)
            ax2.plot(c[0], c[2], marker, color=color, markersize=7, label=word)
            ax2.annotate(
                f"{word} {times_s[idx]:.1f} s",
                (c[0], c[2]),
                fontsize=8,
                xytext=offset,
                textcoords="offset points",
            )

    pts = [cams[np.isfinite(cams).all(axis=1)]]
    pts += [kps[k][np.isfinite(kps[k]).all(axis=1)] for k in frames]
    allp = np.concatenate(pts) if N else np.zeros((0, 3))
    if len(allp):
        centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
        half = max(float((allp.max(axis=0) - allp.min(axis=0)).max()) / 2, 0.5) * 1.05
        ax3.set_xlim(centre[0] - half, centre[0] + half)
        ax3.set_ylim(centre[2] + half, centre[2] - half)  # inverted: keeps the view right-handed
        ax3.set_zlim(centre[1] - half, centre[1] + half)
        ax2.set_xlim(centre[0] - half, centre[0] + half)
        ax2.set_ylim(centre[2] + half, centre[2] - half)  # +z down: seen from above
    else:
        ax3.invert_yaxis()
        ax2.invert_yaxis()
    ax3.set_box_aspect((1.0, 1.0, 1.0))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("z (m)")
    ax3.set_zlabel("y, up (m)")
    ax3.set_title("3D: camera path and skeletons", fontsize=10)
    ax2.set_aspect("equal", adjustable="box")
    ax2.set_xlabel("x (m)")
    ax2.set_ylabel("z (m)")
    ax2.set_title("top-down (seen from above)", fontsize=10)
    ax2.grid(True, linewidth=0.4, alpha=0.5)
    if N:
        ax2.legend(loc="best", fontsize=8)
    note = (
        f"{len(frames)} skeleton{'s' if len(frames) != 1 else ''}, one per {every_s:g} s; "
        "path coloured by time"
        if frames
        else "no valid pose: camera path only"
    )
    fig.suptitle(f"{title}\n{note}" if title else note, fontsize=11)
    return fig
