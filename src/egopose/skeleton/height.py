"""Standing height and the floor of a loaded :class:`Motion`, and normalising a body's height.

Design (the numbers and their sources are in docs/skeleton.md; geometry in docs/conventions.md):

- **Reference height**: every body is normalised to :data:`REFERENCE_HEIGHT_M` (1.70 m) unless a
  caller asks for another height; the head rig, the body model and the metrics assume it.
- **Standing height** is estimated from the skeleton's straightened chains, never from a frame
  (which may be crouched): ``H = ankle + thigh + shin + torso + head_top``, where thigh and shin
  are bone-length sums hip→knee→ankle (mean of both legs), the torso is the hip centre → head
  joint (the hip centre's distance to the common ancestor of hips and head, plus the bone-length
  sum up to the head joint), the ankle height is :data:`ANKLE_HEIGHT_RATIO` · H and the head top
  is a trusted head-top joint's chain length, or :data:`HEAD_TOP_RATIO` · H above the head joint.
  Bone lengths are medians over frames of the local translations, so position channels count.
- **Floor**: the lowest foot point (ankles and every joint below them) per frame; the floor is its
  :data:`FLOOR_PERCENTILE` percentile over the sequence, but never more than
  :data:`MAX_ANKLE_HEIGHT_RATIO` · H below the same percentile of the lower ankle (toe End Sites
  that dip through the floor in CMU dance clips would otherwise sink it). Joint centres and End
  Sites are taken as lying on the sole (no extra sole thickness; docs/skeleton.md).
- **Normalisation** scales every length by ``height_m / H`` and shifts the world so the floor is
  ``y = 0``; ``meta`` records ``original_height_m``, ``height_scale`` and ``floor_offset_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from egopose.skeleton.rig_mapping import RigMapping
from egopose.skeleton.types import Motion, Skeleton

__all__ = [
    "ANKLE_HEIGHT_RATIO",
    "FLOOR_PERCENTILE",
    "HEAD_TOP_RATIO",
    "MAX_ANKLE_HEIGHT_RATIO",
    "REFERENCE_HEIGHT_M",
    "HeightEstimate",
    "estimate_floor",
    "estimate_standing_height",
    "normalize_height",
]

REFERENCE_HEIGHT_M = 1.70
"""The standing height every body is normalised to (metres)."""

ANKLE_HEIGHT_RATIO = 0.039
"""Ankle joint above the floor, fraction of stature (Drillis & Contini 1966, via Winter 2009)."""

HEAD_TOP_RATIO = 0.09
"""Head joint (top of the neck, atlanto-occipital level) to the vertex, fraction of stature.

Drillis & Contini put the chin at 0.870 H and the eyes at 0.936 H; the head's pivot lies between
them at about 0.91 H, leaving 0.09 H to the top of the head."""

MAX_ANKLE_HEIGHT_RATIO = 0.06
"""The floor is never lower than the low ankle percentile minus this fraction of stature."""

FLOOR_PERCENTILE = 2.0
"""Percentile over frames of the lowest foot point that defines the floor."""


@dataclass(frozen=True)
class HeightEstimate:
    """A subject's standing height from its skeleton (metres, in the motion's scale).

    Attributes:
        height_m: floor to the top of the head, standing straight.
        leg_m: thigh + shin (hip joint to ankle joint), mean of both legs.
        torso_m: hip centre to head joint, straightened.
        ankle_m: ankle joint above the floor.
        head_top_m: head joint to the top of the head.
        head_top_source: ``"joint"`` (a trusted head-top joint) or ``"ratio"``.
    """

    height_m: float
    leg_m: float
    torso_m: float
    ankle_m: float
    head_top_m: float
    head_top_source: str


def _bone_lengths_m(motion: Motion) -> np.ndarray:
    return np.median(np.linalg.norm(motion.local_translations_m, axis=-1), axis=0)


def _path_to_ancestor(skeleton: Skeleton, j: int, ancestor: int) -> list[int]:
    """Joints from ``j`` up to (excluding) ``ancestor``; raises if it is not an ancestor."""
    out: list[int] = []
    while j != ancestor:
        if j < 0:
            raise ValueError(f"joint {skeleton.names[out[0]]!r} is not below {ancestor}")
        out.append(j)
        j = skeleton.parents[j]
    return out


def _chain_m(skeleton: Skeleton, lengths: np.ndarray, top: str, bottom: str) -> float:
    return float(
        lengths[_path_to_ancestor(skeleton, skeleton.index(bottom), skeleton.index(top))].sum()
    )


def _common_ancestor(skeleton: Skeleton, joints: list[int]) -> int:
    def chain(j: int) -> list[int]:
        out = []
        while j >= 0:
            out.append(j)
            j = skeleton.parents[j]
        return out

    common = set(chain(joints[0]))
    for j in joints[1:]:
        common &= set(chain(j))
    return max(common)  # topological order: the deepest shared ancestor has the largest index


def estimate_standing_height(
    motion: Motion, rig: RigMapping, *, positions_m: Float[np.ndarray, "n j 3"] | None = None
) -> HeightEstimate:
    """Standing height from straightened chain lengths (module docstring, docs/skeleton.md).

    Args:
        motion: the motion (any scale).
        rig: its mapping (fitted to the skeleton).
        positions_m: world joint positions ``(N, J, 3)`` if already computed.
    """
    sk = motion.skeleton
    kp = rig.keypoints
    lengths = _bone_lengths_m(motion)
    legs = [
        _chain_m(sk, lengths, kp[f"{s}_hip"], kp[f"{s}_knee"])
        + _chain_m(sk, lengths, kp[f"{s}_knee"], kp[f"{s}_ankle"])
        for s in ("left", "right")
    ]
    leg_m = float(np.mean(legs))
    if positions_m is None:
        positions_m = motion.forward_kinematics()[1]
    lh, rh, head = sk.index(kp["left_hip"]), sk.index(kp["right_hip"]), sk.index(rig.head_joint)
    a = _common_ancestor(sk, [lh, rh, head])
    hip_centre = 0.5 * (positions_m[:, lh] + positions_m[:, rh])
    torso_m = float(np.median(np.linalg.norm(hip_centre - positions_m[:, a], axis=-1)))
    torso_m += float(lengths[_path_to_ancestor(sk, head, a)].sum())
    if rig.head_top_joint is not None:
        head_top_m = _chain_m(sk, lengths, rig.head_joint, rig.head_top_joint)
        height_m = (leg_m + torso_m + head_top_m) / (1.0 - ANKLE_HEIGHT_RATIO)
        source = "joint"
    else:
        height_m = (leg_m + torso_m) / (1.0 - ANKLE_HEIGHT_RATIO - HEAD_TOP_RATIO)
        head_top_m = HEAD_TOP_RATIO * height_m
        source = "ratio"
    if not height_m > 0:
        raise ValueError(f"{motion.source}: estimated standing height {height_m} is not positive")
    return HeightEstimate(
        height_m=float(height_m),
        leg_m=leg_m,
        torso_m=torso_m,
        ankle_m=ANKLE_HEIGHT_RATIO * float(height_m),
        head_top_m=float(head_top_m),
        head_top_source=source,
    )


def _descendants(skeleton: Skeleton, j: int) -> list[int]:
    out = [j]
    for i in range(j + 1, skeleton.num_joints):
        if skeleton.parents[i] in out:
            out.append(i)
    return out


def estimate_floor(
    skeleton: Skeleton, rig: RigMapping, positions_m: Float[np.ndarray, "n j 3"], height_m: float
) -> float:
    """Height of the floor in the motion's world (module docstring)."""
    ankles = [skeleton.index(rig.keypoints[f"{s}_ankle"]) for s in ("left", "right")]
    feet = _descendants(skeleton, ankles[0]) + _descendants(skeleton, ankles[1])
    lowest = positions_m[:, feet, 1].min(axis=1)
    low_ankle = positions_m[:, ankles, 1].min(axis=1)
    by_feet = float(np.percentile(lowest, FLOOR_PERCENTILE))
    by_ankle = float(np.percentile(low_ankle, FLOOR_PERCENTILE)) - MAX_ANKLE_HEIGHT_RATIO * height_m
    return max(by_feet, by_ankle)


def normalize_height(
    motion: Motion, rig: RigMapping, *, height_m: float | None = REFERENCE_HEIGHT_M
) -> tuple[Motion, HeightEstimate]:
    """Scale a motion to a standing height of ``height_m`` and put its floor at ``y = 0``.

    Args:
        motion: the motion (metres, +y up).
        rig: its mapping, fitted to the skeleton.
        height_m: the target standing height; ``None`` keeps the size (the floor is still moved).

    Returns:
        The new motion (``meta`` gains ``original_height_m``, ``height_scale``,
        ``floor_offset_m`` (the floor's height in the input, metres) and ``height_m``) and the
        estimate for the input.
    """
    if height_m is not None and not height_m > 0:
        raise ValueError(f"height_m must be positive, got {height_m}")
    positions_m = motion.forward_kinematics()[1]
    est = estimate_standing_height(motion, rig, positions_m=positions_m)
    floor_m = estimate_floor(motion.skeleton, rig, positions_m, est.height_m)
    scale = 1.0 if height_m is None else height_m / est.height_m
    translations = motion.local_translations_m * scale
    root = [j for j, p in enumerate(motion.skeleton.parents) if p < 0][0]
    translations[:, root, 1] -= floor_m * scale
    skeleton = Skeleton(
        motion.skeleton.names, motion.skeleton.parents, motion.skeleton.offsets_m * scale
    )
    meta = {
        **motion.meta,
        "original_height_m": est.height_m,
        "height_scale": scale,
        "floor_offset_m": floor_m,
        "height_m": est.height_m * scale,
        "head_top_source": est.head_top_source,
    }
    out = Motion(skeleton, motion.local_rotations, translations, motion.fps, motion.source, meta)
    return out, est
