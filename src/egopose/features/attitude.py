"""The head's attitude against gravity: three rows appended to the motion history window.

Why. The motion history image (:mod:`egopose.features.motion_history`) holds frame-to-frame
rotation, the displacement and the height above the floor; nothing in it fixes the head's pitch
and roll against gravity, which a gravity-aligned world (Aria MPS, VIO, a calibrated SLAM
trajectory: docs/trajectories.md) gives for free. This is beyond the paper (issue 14, item 2): a
model trained with ``ModelConfig.attitude`` sees it; the paper's Table 1 variants do not.

What. The **attitude** of frame ``t`` is the unit vector of gravity ("down", world ``-y``) in the
camera frame at ``t`` (OpenCV axes: +x right, +y down, +z forward)::

    ĝ_t = R_world_cam(t)ᵀ (0, −1, 0)ᵀ = −(row 1 of R_world_cam(t))

so a camera looking level has ``ĝ = (0, 1, 0)``, one looking at the floor ``(0, 0, 1)``. It does
not change when the trajectory is rotated about the vertical or moved, like the rest of the image.

Rows. Three rows :data:`ATTITUDE_ROWS` (13-15) after the image's 13, one column per window
column, each holding that column's frame's attitude. They are made from the window itself and
the current frame's attitude only (:func:`attitude_rows`): with ``R_j = R_cam(j−1)_cam(j)`` the
rotation rows of column ``j``, ``ĝ_{j−1} = R_j ĝ_j``, so the window's oldest columns follow from
the newest by the relative rotations the window already holds. The window's padding before a
sequence's start (zero rotation rows, the "stood still" rule of
:func:`egopose.features.mhi_windows`) then repeats the first frame's attitude, the same rule for
every reader. A dataset stores each frame's camera pose, so a dataset built before the attitude
existed gives the same rows as a live stream (:func:`egopose.runs.inputs.motion_window`).

Mirroring (training's left/right augmentation) negates the x component, as for ``d̂``.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from egopose.features.motion_history import NUM_MHI_ROWS, ROTATION_ROWS

__all__ = [
    "ATTITUDE_ROWS",
    "NUM_ATTITUDE_ROWS",
    "attitude_rows",
    "gravity_in_camera",
    "with_attitude",
]

NUM_ATTITUDE_ROWS = 3
ATTITUDE_ROWS = slice(NUM_MHI_ROWS, NUM_MHI_ROWS + NUM_ATTITUDE_ROWS)


def gravity_in_camera(Ts_world_cam: Float[np.ndarray, "*n 4 4"]) -> Float[np.ndarray, "*n 3"]:
    """Gravity's unit direction in the camera frame of each pose (world +y up).

    Example:
        A level camera looking along world +z (image +y down, so ``R = diag(−1, −1, 1)``) has
        gravity along its +y:

        >>> gravity_in_camera(np.diag([-1.0, -1.0, 1.0, 1.0])).tolist()
        [-0.0, 1.0, -0.0]
    """
    Ts = np.asarray(Ts_world_cam, dtype=np.float64)
    if Ts.shape[-2:] != (4, 4):
        raise ValueError(f"Ts_world_cam has shape {Ts.shape}, want (..., 4, 4)")
    return -Ts[..., 1, :3]


def attitude_rows(
    windows: Float[np.ndarray, "n r w"], gravity_now: Float[np.ndarray, "n 3"]
) -> Float[np.ndarray, "n 3 w"]:
    """The attitude of every column of motion history windows (module docstring).

    Args:
        windows: ``(N, R, W)`` windows with ``R >= 13`` (rows 0-8 the rotation rows), the last
            column the current frame.
        gravity_now: ``(N, 3)`` the current frame's attitude (:func:`gravity_in_camera`).

    Returns:
        ``(N, 3, W)`` in the dtype of ``windows``: column ``W − 1`` is ``gravity_now``, column
        ``k − 1`` is ``R_k`` times column ``k``.
    """
    w = np.asarray(windows)
    g = np.asarray(gravity_now, dtype=np.float64)
    if w.ndim != 3 or w.shape[1] < NUM_MHI_ROWS or w.shape[2] < 1:
        raise ValueError(f"windows have shape {w.shape}, want (N, >= {NUM_MHI_ROWS}, W)")
    if g.shape != (w.shape[0], 3):
        raise ValueError(f"gravity_now has shape {g.shape}, want ({w.shape[0]}, 3)")
    n, _, width = w.shape
    R = w[:, ROTATION_ROWS].astype(np.float64).reshape(n, 3, 3, width) + np.eye(3)[..., None]
    out = np.empty((n, 3, width))
    out[:, :, -1] = g
    for k in range(width - 1, 0, -1):
        out[:, :, k - 1] = np.einsum("nij,nj->ni", R[..., k], out[:, :, k])
    return out.astype(w.dtype, copy=False)


def with_attitude(
    windows: Float[np.ndarray, "n r w"], Ts_world_cam_now: Float[np.ndarray, "n 4 4"]
) -> Float[np.ndarray, "n 16 w"]:
    """``windows`` with the three attitude rows appended (current poses ``Ts_world_cam_now``)."""
    w = np.asarray(windows)
    if w.ndim != 3 or w.shape[1] != NUM_MHI_ROWS:
        raise ValueError(f"windows have shape {w.shape}, want (N, {NUM_MHI_ROWS}, W)")
    rows = attitude_rows(w, gravity_in_camera(Ts_world_cam_now))
    return np.concatenate([w, rows], axis=1)
