"""Global repositioning (paper 4.2): the body-local estimate placed in the tracked world.

The body pose is rotated about the vertical by the yaw that takes the predicted head heading onto
the tracked camera's heading, and translated so that the predicted eye point (the camera origin
that :func:`egopose.features.pose_volume.camera_pose_from_head` places in the body frame) sits at
the tracked camera position. Pitch and roll of the tracked camera are not used, so the body keeps
its own predicted lean. Frames: docs/conventions.md.
"""

from __future__ import annotations

import math

import numpy as np
from jaxtyping import Float

from egopose.geometry import yaw_matrix

__all__ = ["head_heading", "reposition_to_world"]


def head_heading(f: np.ndarray, u: np.ndarray) -> float:
    """The yaw (rad, about +y, ``atan2(x, z)``) of a head frame's heading ``f - f_y u``.

    For a head that only pitches this is the yaw of ``f``'s horizontal part; it stays defined
    when ``f`` is vertical (looking straight down or up), where ``u`` carries the heading.
    Commutes with yaw: rotating ``f`` and ``u`` about +y by ``ψ`` adds ``ψ``.
    """
    f = np.asarray(f, np.float64)
    u = np.asarray(u, np.float64)
    h = f - f[1] * u
    return float(math.atan2(h[0], h[2]))


def reposition_to_world(
    keypoints_body_m: Float[np.ndarray, "k 3"],
    R_body_cam: Float[np.ndarray, "3 3"],
    p_body_cam: Float[np.ndarray, " 3"],
    T_world_cam: Float[np.ndarray, "4 4"],
) -> tuple[Float[np.ndarray, "k 3"], Float[np.ndarray, "4 4"]]:
    """Global repositioning (paper 4.2): yaw the body onto the camera heading, eye onto camera.

    Args:
        keypoints_body_m: keypoints in the body-local frame.
        R_body_cam: the predicted camera axes in the body frame (columns ``x, y = -u, z = f``).
        p_body_cam: the predicted eye point (camera origin) in the body frame.
        T_world_cam: the tracked camera pose.

    Returns:
        ``(keypoints_world_m, T_world_body)`` with ``T_world_body = [R_y(ψ) | t]``,
        ``ψ = heading(world camera) - heading(predicted camera)`` (:func:`head_heading`) and
        ``t = t_world_cam - R_y(ψ) p_body_cam``, so the eye point lands on the camera position.
    """
    R_body_cam = np.asarray(R_body_cam, np.float64)
    T = np.asarray(T_world_cam, np.float64)
    yaw_body = head_heading(R_body_cam[:, 2], -R_body_cam[:, 1])
    yaw_world = head_heading(T[:3, 2], -T[:3, 1])
    R_world_body = yaw_matrix(yaw_world - yaw_body)
    t = T[:3, 3] - R_world_body @ np.asarray(p_body_cam, np.float64)
    T_world_body = np.eye(4)
    T_world_body[:3, :3] = R_world_body
    T_world_body[:3, 3] = t
    kp = np.asarray(keypoints_body_m, np.float64) @ R_world_body.T + t
    return kp, T_world_body
