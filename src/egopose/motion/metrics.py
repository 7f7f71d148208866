"""Measurements of a motion: foot slide, joint accelerations, joint angles, bone lengths.

Pure functions of a :class:`~egopose.skeleton.types.Motion` (any source with the procedural
joint names for the angle helpers). Geometry: docs/conventions.md (+y up, the floor ``y = 0``).
Angles are computed from the local rotations, positions from forward kinematics.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from egopose.skeleton.types import Motion

__all__ = [
    "bone_lengths",
    "foot_slide",
    "joint_accelerations",
    "joint_angles_deg",
]

FOOT_POINTS = ("LeftToeBase", "LeftToe_End", "RightToeBase", "RightToe_End")


def bone_lengths(motion: Motion) -> np.ndarray:
    """``(N, J)`` distance of every joint to its parent per frame (root: 0)."""
    _, p = motion.forward_kinematics()
    parents = np.array(motion.skeleton.parents)
    out = np.zeros(p.shape[:2])
    out[:, 1:] = np.linalg.norm(p[:, 1:] - p[:, parents[1:]], axis=-1)
    return out


def joint_accelerations(motion: Motion) -> np.ndarray:
    """``(N - 2, J)`` joint acceleration magnitudes (m/s^2) by second differences."""
    _, p = motion.forward_kinematics()
    return np.linalg.norm(np.diff(p, n=2, axis=0), axis=-1) * motion.fps**2


def foot_slide(
    motion: Motion,
    *,
    height_m: float = 0.03,
    use_contacts: bool = True,
    joints: Sequence[str] = FOOT_POINTS,
) -> dict[str, float]:
    """Horizontal speed of foot points while they are low (and, optionally, in stance).

    A point counts between frames ``t`` and ``t + 1`` when it is below ``height_m`` in both and,
    with ``use_contacts``, its foot is in stance in both (``meta["contacts"]``).

    Returns:
        ``mean_mps``, ``p95_mps``, ``max_mps`` over the counted steps, and ``frames`` (how many).
    """
    _, p = motion.forward_kinematics()
    names = motion.skeleton.names
    contacts = motion.meta.get("contacts") if use_contacts else None
    speeds = []
    for name in joints:
        j = names.index(name)
        low = p[:, j, 1] < height_m
        ok = low[1:] & low[:-1]
        if contacts is not None:
            c = np.asarray(contacts["LeftFoot" if name.startswith("Left") else "RightFoot"], bool)
            ok &= c[1:] & c[:-1]
        v = np.linalg.norm(np.diff(p[:, j][:, [0, 2]], axis=0), axis=-1) * motion.fps
        speeds.append(v[ok])
    s = np.concatenate(speeds) if speeds else np.zeros(0)
    if s.size == 0:
        return {"mean_mps": 0.0, "p95_mps": 0.0, "max_mps": 0.0, "frames": 0}
    return {
        "mean_mps": float(s.mean()),
        "p95_mps": float(np.percentile(s, 95)),
        "max_mps": float(s.max()),
        "frames": int(s.size),
    }


def _hinge_deg(R: np.ndarray) -> np.ndarray:
    """Angle (deg) of rotations about x (``rot_x(a)``: ``R[2,1] = sin a``, ``R[1,1] = cos a``)."""
    return np.rad2deg(np.arctan2(R[..., 2, 1], R[..., 1, 1]))


def joint_angles_deg(motion: Motion) -> dict[str, np.ndarray]:
    """Human joint angles from the local rotations (procedural joint names).

    Returns:
        ``knee_flex`` ``(N, 2)`` (positive: flexed; negative would be hyperextension),
        ``elbow_flex`` ``(N, 2)``, ``hip_flex`` ``(N, 2)`` (thigh forward of the pelvis's down
        axis, in the pelvis's sagittal plane), ``head_pitch`` ``(N,)`` (down positive) and
        ``head_yaw`` ``(N,)`` (left positive) of the head relative to the chest (``Spine2``),
        from the head's forward axis; ``hinge_offaxis`` ``(N, 4)``: the largest deviation of a
        knee/elbow rotation from a pure x-rotation (a check that they are hinges).
    """
    names = motion.skeleton.names
    R = motion.local_rotations
    ix = names.index
    knees = np.stack([R[:, ix("LeftLeg")], R[:, ix("RightLeg")]], axis=1)
    elbows = np.stack([R[:, ix("LeftForeArm")], R[:, ix("RightForeArm")]], axis=1)
    thighs = np.stack([R[:, ix("LeftUpLeg")], R[:, ix("RightUpLeg")]], axis=1)
    down = thighs @ np.array([0.0, -1.0, 0.0])
    hip_flex = np.rad2deg(np.arctan2(down[..., 2], -down[..., 1]))
    R_chest_head = R[:, ix("Neck")] @ R[:, ix("Head")]
    f = R_chest_head @ np.array([0.0, 0.0, 1.0])
    head_pitch = np.rad2deg(np.arcsin(np.clip(-f[:, 1], -1.0, 1.0)))
    head_yaw = np.rad2deg(np.arctan2(f[:, 0], f[:, 2]))
    hinges = np.concatenate([knees, elbows], axis=1)
    offaxis = np.max(
        np.abs(hinges[..., [0, 0, 1, 2], [1, 2, 0, 0]]), axis=-1
    )  # x row/column must be (1, 0, 0)
    return {
        "knee_flex": _hinge_deg(knees),
        "elbow_flex": -_hinge_deg(elbows),
        "hip_flex": hip_flex,
        "head_pitch": head_pitch,
        "head_yaw": head_yaw,
        "hinge_offaxis": offaxis,
    }
