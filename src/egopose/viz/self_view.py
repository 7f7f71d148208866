"""What the head camera sees of its wearer: keypoints (and, when given, masks) in the fisheye image.

Pixel coordinates follow docs/conventions.md (centres at integers, ``v`` down).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from egopose.camera.fisheye import FisheyeCamera
from egopose.skeleton.keypoints import BONES, bone_indices

__all__ = ["self_view_figure"]


def self_view_figure(
    camera: FisheyeCamera,
    uvs: Sequence[np.ndarray],
    valids: Sequence[np.ndarray],
    titles: Sequence[str],
    *,
    masks: Sequence[np.ndarray] | None = None,
    columns: int = 4,
    title: str = "",
) -> Figure:
    """A grid of fisheye frames with the projected skeleton.

    Args:
        camera: the camera the points were projected with (its image circle is drawn).
        uvs: per frame ``(17, 2)`` pixel coordinates of the keypoints.
        valids: per frame ``(17,)`` whether each keypoint projects into the image.
        titles: one caption per frame.
        masks: optional per frame ``(H, W)`` foreground masks drawn underneath.
        columns: frames per row.
        title: figure title.
    """
    n = len(uvs)
    rows = max(1, -(-n // columns))
    fig = Figure(figsize=(3.2 * columns, 3.4 * rows + 0.4), dpi=100)
    W, H = camera.width, camera.height
    cx, cy = camera.cx, camera.cy
    for i in range(n):
        ax = fig.add_subplot(rows, columns, i + 1)
        ax.set_facecolor("black")
        if masks is not None:
            ax.imshow(masks[i], cmap="gray", vmin=0, vmax=1, extent=(-0.5, W - 0.5, H - 0.5, -0.5))
        ax.add_patch(
            Ellipse(
                (cx, cy),
                2 * camera.fx * camera.theta_d_max,
                2 * camera.fy * camera.theta_d_max,
                fill=False,
                color="#888888",
                linewidth=0.8,
            )
        )
        uv, ok = np.asarray(uvs[i]), np.asarray(valids[i], bool)
        for (a, b), (na, nb) in zip(bone_indices(), BONES, strict=True):
            if ok[a] and ok[b]:
                side = na + nb
                color = "#4fa3e0" if "left_" in side else "#ff9f40" if "right_" in side else "w"
                ax.plot(uv[[a, b], 0], uv[[a, b], 1], color=color, linewidth=1.8)
        ax.plot(uv[ok, 0], uv[ok, 1], "o", color="#ffe14d", markersize=2.5)
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(titles[i], fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
