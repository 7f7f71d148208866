"""Analytic two-bone inverse kinematics (legs and arms), vectorised over frames.

Conventions: docs/conventions.md (column vectors, ``R_a_b`` maps b into a). A limb is a root joint
(hip or shoulder), a middle hinge (knee or elbow) and an end (ankle or wrist). At zero rotation
both bones hang along the joint's local ``-y`` and the hinge is the local ``x`` axis, as in the
procedural skeleton (:mod:`egopose.motion.skeleton`).

The solution puts the middle joint in the plane through root, target and a *pole* direction (the
side the knee or elbow points to). The root's world frame is built with ``y`` = minus the upper
bone direction, ``z`` = the side the lower bone bends towards and ``x = y × z`` (the hinge), so
the middle joint's local rotation is a pure hinge ``rot_x(-bend * flex)``:

- knee: the shank bends towards local ``-z`` (``bend = -1``): ``R_thigh_shank = rot_x(+flex)``;
- elbow: the forearm bends towards local ``+z`` (``bend = +1``): ``R_upper_fore = rot_x(-flex)``.

The root-to-target distance is clamped to ``[d_min, d_max]`` so the hinge stays inside
``[min_flex, max_flex]``: joint limits hold by construction, and an unreachable target is missed
along the root-target line (the caller can measure the miss).
"""

from __future__ import annotations

import numpy as np

from egopose.geometry import normalize

__all__ = ["hinge_distance", "two_bone_ik"]


def hinge_distance(len_a: float, len_b: float, flex: float) -> float:
    """Root-to-end distance of a two-bone limb whose hinge is flexed by ``flex`` (rad)."""
    return float(np.sqrt(len_a**2 + len_b**2 + 2.0 * len_a * len_b * np.cos(flex)))


def two_bone_ik(
    p_root: np.ndarray,
    p_target: np.ndarray,
    pole: np.ndarray,
    len_a: float,
    len_b: float,
    *,
    bend: float,
    min_flex: float,
    max_flex: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve a two-bone limb for every frame.

    Args:
        p_root: ``(N, 3)`` root joint (hip/shoulder) in the world.
        p_target: ``(N, 3)`` where the end (ankle/wrist) should be.
        pole: ``(N, 3)`` direction the middle joint should point to (need not be unit or
            perpendicular; its component along root→target is ignored).
        len_a, len_b: upper and lower bone lengths.
        bend: ``+1`` if the lower bone bends towards the root's local ``+z`` (elbow), ``-1`` for
            ``-z`` (knee).
        min_flex, max_flex: hinge range (rad); ``0 < min_flex < max_flex < pi``.

    Returns:
        ``R_world_root`` ``(N, 3, 3)``, the hinge flexion ``(N,)`` (rad) and the reached end
        position ``(N, 3)``.
    """
    if not (0.0 <= min_flex < max_flex < np.pi):
        raise ValueError(f"need 0 <= min_flex < max_flex < pi, got {min_flex}, {max_flex}")
    delta = p_target - p_root
    dist = np.linalg.norm(delta, axis=-1)
    d_max = hinge_distance(len_a, len_b, min_flex)
    d_min = hinge_distance(len_a, len_b, max_flex)
    d = np.clip(dist, d_min, d_max)
    u = normalize(delta)
    n = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    n_norm = np.linalg.norm(n, axis=-1, keepdims=True)
    # Degenerate pole (parallel to the limb): fall back on any perpendicular direction.
    alt = np.cross(u, np.array([1.0, 0.0, 0.0]))
    n = np.where(n_norm > 1e-9, n / np.maximum(n_norm, 1e-12), normalize(alt))
    cos_b = np.clip((len_a**2 + d**2 - len_b**2) / (2.0 * len_a * d), -1.0, 1.0)
    sin_b = np.sqrt(1.0 - cos_b**2)
    cos_inner = np.clip((len_a**2 + len_b**2 - d**2) / (2.0 * len_a * len_b), -1.0, 1.0)
    flex = np.pi - np.arccos(cos_inner)
    down = cos_b[:, None] * u + sin_b[:, None] * n
    y_axis = -down
    z_axis = bend * (sin_b[:, None] * u - cos_b[:, None] * n)
    x_axis = np.cross(y_axis, z_axis)
    R = np.stack([x_axis, y_axis, z_axis], axis=-1)
    lower = np.cos(flex)[:, None] * down + bend * np.sin(flex)[:, None] * z_axis
    p_end = p_root + len_a * down + len_b * lower
    return R, flex, p_end
