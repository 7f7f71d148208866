"""Rotations and rigid transforms (numpy, any batch shape).

Conventions: docs/conventions.md. Rotation matrices act on column vectors, ``p_a = R_a_b @ p_b``;
``T_a_b`` is 4x4 homogeneous. Angles in radians. The world up axis is +y.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.spatial.transform import Rotation

__all__ = [
    "axis_angle_matrix",
    "invert_transform",
    "make_transform",
    "normalize",
    "relative_transforms",
    "rot_x",
    "rot_y",
    "rot_z",
    "slerp_matrices",
    "transform_points",
    "yaw_matrix",
]


def _basic_rotation(
    angle: Float[np.ndarray, "*b"] | float, axis: int
) -> Float[np.ndarray, "*b 3 3"]:
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(angle: Float[np.ndarray, "*b"] | float) -> Float[np.ndarray, "*b 3 3"]:
    """Rotation by ``angle`` (rad) about +x; shape ``(*angle.shape, 3, 3)``."""
    return _basic_rotation(angle, 0)


def rot_y(angle: Float[np.ndarray, "*b"] | float) -> Float[np.ndarray, "*b 3 3"]:
    """Rotation by ``angle`` (rad) about +y (the world vertical)."""
    return _basic_rotation(angle, 1)


def rot_z(angle: Float[np.ndarray, "*b"] | float) -> Float[np.ndarray, "*b 3 3"]:
    """Rotation by ``angle`` (rad) about +z."""
    return _basic_rotation(angle, 2)


def yaw_matrix(yaw: Float[np.ndarray, "*b"] | float) -> Float[np.ndarray, "*b 3 3"]:
    """A rotation about the world up axis (+y); alias of :func:`rot_y` that names the intent."""
    return rot_y(yaw)


def axis_angle_matrix(rotvec: Float[np.ndarray, "*b 3"]) -> Float[np.ndarray, "*b 3 3"]:
    """Rotation matrices from rotation vectors ``(..., 3)`` (axis times angle, rad)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    flat = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix()
    return flat.reshape(*rotvec.shape[:-1], 3, 3)


def normalize(v: Float[np.ndarray, "*b d"], eps: float = 1e-12) -> Float[np.ndarray, "*b d"]:
    """Unit vectors along the last axis; zero vectors stay zero."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def make_transform(
    R: Float[np.ndarray, "*#b 3 3"], t: Float[np.ndarray, "*#b 3"]
) -> Float[np.ndarray, "*#b 4 4"]:
    """Stack rotations ``(..., 3, 3)`` and translations ``(..., 3)`` into ``(..., 4, 4)``."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*shape, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T_a_b: Float[np.ndarray, "*b 4 4"]) -> Float[np.ndarray, "*b 4 4"]:
    """``T_b_a`` from ``T_a_b`` (rigid, exact: uses the transpose of the rotation)."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    R_b_a = np.swapaxes(T_a_b[..., :3, :3], -1, -2)
    t = -np.einsum("...ij,...j->...i", R_b_a, T_a_b[..., :3, 3])
    return make_transform(R_b_a, t)


def transform_points(
    T_a_b: Float[np.ndarray, "*#b 4 4"], p_b: Float[np.ndarray, "*#b 3"]
) -> Float[np.ndarray, "*#b 3"]:
    """Apply ``T_a_b`` ``(..., 4, 4)`` to points ``p_b`` ``(..., 3)`` (broadcasting)."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    return np.einsum("...ij,...j->...i", T_a_b[..., :3, :3], p_b) + T_a_b[..., :3, 3]


def relative_transforms(Ts_world_x: Float[np.ndarray, "n 4 4"]) -> Float[np.ndarray, "n 4 4"]:
    """Frame-to-frame motion ``T_{x(t-1)}_{x(t)}`` for a sequence ``(N, 4, 4)``.

    Row 0 is the identity (no previous frame). Row t maps points in frame t into frame t-1, so its
    rotation is the incremental rotation and its translation is the displacement of the origin
    from t-1 to t expressed in frame t-1.
    """
    Ts = np.asarray(Ts_world_x, dtype=np.float64)
    out = np.broadcast_to(np.eye(4), Ts.shape).copy()
    if len(Ts) > 1:
        out[1:] = invert_transform(Ts[:-1]) @ Ts[1:]
    return out


def slerp_matrices(
    R0: Float[np.ndarray, "*#b 3 3"],
    R1: Float[np.ndarray, "*#b 3 3"],
    w: Float[np.ndarray, "*#b"] | float,
) -> Float[np.ndarray, "*#b 3 3"]:
    """Spherical interpolation between rotation matrices, vectorised.

    ``R0``, ``R1``: ``(..., 3, 3)``; ``w``: weights in [0, 1] broadcastable to the batch shape.
    Returns ``R0 @ exp(w * log(R0^T R1))``, the shortest-arc geodesic.
    """
    R0 = np.asarray(R0, dtype=np.float64)
    R1 = np.asarray(R1, dtype=np.float64)
    shape = np.broadcast_shapes(R0.shape[:-2], R1.shape[:-2], np.shape(w))
    R0 = np.broadcast_to(R0, (*shape, 3, 3)).reshape(-1, 3, 3)
    R1 = np.broadcast_to(R1, (*shape, 3, 3)).reshape(-1, 3, 3)
    w = np.broadcast_to(np.asarray(w, dtype=np.float64), shape).reshape(-1)
    rel = Rotation.from_matrix(np.swapaxes(R0, -1, -2) @ R1).as_rotvec()
    step = Rotation.from_rotvec(rel * w[:, None]).as_matrix()
    return (R0 @ step).reshape(*shape, 3, 3)
