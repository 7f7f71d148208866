"""Keypoints a rig has no joint for, derived from the joints it has (docs/skeleton.md, "Derived
keypoints").

Only the toes are derived: many rigs end the foot without a toe joint (the "Daz-friendly"
conversion of the CMU database: ``lShin > lFoot > End Site``). A missing toe is never a reason to
drop a file; every other keypoint needs its joint. For a toe whose ankle (foot) joint is mapped:

1. ``end_site``: the foot joint has an End Site with a length (``<foot>_End``). The toe keypoint
   *is* that End Site: it rides on the foot as a toe joint would (in a conversion that drops the
   toe bone, the foot's End Site is the end of the foot bone, where the toes begin, as CMU's
   ``LeftToeBase``).
2. ``foot_forward``: no such End Site. A joint ``<foot>_DerivedToe``
   (:func:`~egopose.skeleton.rig_mapping.derived_joint_name`) is added to the motion as a child of
   the foot (:func:`add_derived_joints`) at a fixed offset in the foot joint's frame:
   :data:`TOE_FORWARD_RATIO` shin lengths ahead of the ankle and :data:`TOE_DROP_RATIO` shin
   lengths down the shin (CMU's toe joints, 84 files, 168 feet: 0.276 ± 0.019 ahead and
   0.064 ± 0.009 below, in shin lengths). "Ahead" is the body's forward (the normal of the hip
   line and the hip-centre → neck direction, so it holds lying down too) made orthogonal to the
   shin; the offset is that point expressed in the foot joint's frame, averaged over the frames
   of the clip and scaled back to its length, so the toe then turns with the foot.

:func:`derive_toes` fills a mapping's missing toes (recorded in ``RigMapping.derived_keypoints``),
:func:`toe_for_foot` is the rule for one foot, :func:`derived_keypoints_report` says what was
derived and how (``egopose bvh inspect``, ``BodyPoses.meta``, the synthetic sequences' meta).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from egopose.skeleton.rig_mapping import DERIVABLE_KEYPOINTS, RigMapping, derived_joint_name
from egopose.skeleton.types import Motion, Skeleton

__all__ = [
    "MIN_END_SITE_M",
    "TOE_DROP_RATIO",
    "TOE_FORWARD_RATIO",
    "add_derived_joints",
    "derive_toes",
    "derived_keypoints_report",
    "toe_for_foot",
]

TOE_FORWARD_RATIO = 0.28
"""The derived toe's distance ahead of the ankle, in shin lengths (module docstring)."""
TOE_DROP_RATIO = 0.06
"""The derived toe's distance below the ankle along the shin, in shin lengths."""
MIN_END_SITE_M = 1e-6
"""A foot End Site shorter than this (Bandai's are zero-length) is no toe."""
_MIN_ACROSS_SHIN = 0.1  # |forward ⟂ shin| below this (forward within ~6° of the shin): frame unused


def toe_for_foot(skeleton: Skeleton, foot: str) -> tuple[str, str]:
    """``(joint, method)`` of the toe of the foot joint ``foot``: its End Site (``end_site``) or
    the joint :func:`add_derived_joints` adds (``foot_forward``)."""
    end = f"{foot}_End"
    if end in skeleton.names:
        j = skeleton.index(end)
        if skeleton.parents[j] == skeleton.index(foot) and (
            float(np.linalg.norm(skeleton.offsets_m[j])) > MIN_END_SITE_M
        ):
            return end, "end_site"
    return derived_joint_name(foot), "foot_forward"


def derive_toes(rig: RigMapping, skeleton: Skeleton) -> RigMapping:
    """``rig`` with each toe whose joint ``skeleton`` lacks derived (:func:`toe_for_foot`); a toe
    whose ankle joint is missing too stays as it is (and :meth:`RigMapping.fit` lists it)."""
    names = set(skeleton.names)
    keypoints = dict(rig.keypoints)
    derived = dict(rig.derived_keypoints)
    for toe, ankle in DERIVABLE_KEYPOINTS.items():
        if toe in derived or keypoints[toe] in names or keypoints[ankle] not in names:
            continue
        keypoints[toe], derived[toe] = toe_for_foot(skeleton, keypoints[ankle])
    if derived == dict(rig.derived_keypoints):
        return rig
    return dataclasses.replace(rig, keypoints=keypoints, derived_keypoints=derived)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12), n[..., 0]


def _toe_offset_local(
    Rs: np.ndarray, ps: np.ndarray, skeleton: Skeleton, rig: RigMapping, side: str
) -> np.ndarray:
    """The ``foot_forward`` toe's offset ``(3,)`` in the foot joint's frame (module docstring)."""
    kp = rig.keypoints
    lh, rh = ps[:, skeleton.index(kp["left_hip"])], ps[:, skeleton.index(kp["right_hip"])]
    neck = ps[:, skeleton.index(kp["neck"])]
    forward, _ = _unit(np.cross(lh - rh, neck - 0.5 * (lh + rh)))
    foot = skeleton.index(kp[f"{side}_ankle"])
    shin, shin_len = _unit(ps[:, skeleton.index(kp[f"{side}_knee"])] - ps[:, foot])
    across, size = _unit(forward - np.sum(forward * shin, axis=-1, keepdims=True) * shin)
    length = float(np.median(shin_len))
    ok = size > _MIN_ACROSS_SHIN
    if not ok.any():  # no usable frame: the BVH rest convention (facing +z, +y up)
        return length * np.array([0.0, -TOE_DROP_RATIO, TOE_FORWARD_RATIO])
    world = length * (TOE_FORWARD_RATIO * across[ok] - TOE_DROP_RATIO * shin[ok])
    local = np.einsum("nji,nj->ni", Rs[ok, foot], world).mean(axis=0)  # R_world_footᵀ · world
    direction, norm = _unit(local)
    if norm < 1e-9:
        direction, _ = _unit(np.einsum("ji,j->i", Rs[np.flatnonzero(ok)[0], foot], world[0]))
    return direction * length * float(np.hypot(TOE_FORWARD_RATIO, TOE_DROP_RATIO))


def add_derived_joints(motion: Motion, rig: RigMapping) -> Motion:
    """``motion`` with the joints of ``rig``'s ``foot_forward`` toes added (children of the
    feet, after the last joint, fixed offsets estimated from the motion; module docstring).

    ``rig`` must fit ``motion``'s skeleton (:meth:`RigMapping.fit`). A motion that already has
    the joints, or a rig without such toes, is returned as it is.
    """
    sk = motion.skeleton
    todo = [
        toe
        for toe, how in rig.derived_keypoints.items()
        if how == "foot_forward" and rig.keypoints[toe] not in sk.names
    ]
    if not todo:
        return motion
    Rs, ps = motion.forward_kinematics()
    offsets = [_toe_offset_local(Rs, ps, sk, rig, toe.split("_")[0]) for toe in todo]
    n = motion.num_frames
    names = sk.names + tuple(rig.keypoints[toe] for toe in todo)
    parents = sk.parents + tuple(sk.index(rig.keypoints[DERIVABLE_KEYPOINTS[t]]) for t in todo)
    added = np.stack(offsets)
    skeleton = Skeleton(names, parents, np.concatenate([sk.offsets_m, added]))
    rotations = np.concatenate(
        [motion.local_rotations, np.broadcast_to(np.eye(3), (n, len(todo), 3, 3))], axis=1
    )
    translations = np.concatenate(
        [motion.local_translations_m, np.broadcast_to(added, (n, len(todo), 3))], axis=1
    )
    return Motion(skeleton, rotations, translations, motion.fps, motion.source, dict(motion.meta))


def derived_keypoints_report(rig: RigMapping, skeleton: Skeleton) -> dict[str, dict[str, Any]]:
    """Per derived keypoint: ``method``, ``joint``, ``foot`` (the joint it rides on),
    ``offset_local_m`` (its offset in the foot's frame in ``skeleton``, metres) and ``how`` (one
    sentence for people)."""
    out: dict[str, dict[str, Any]] = {}
    for toe, how in rig.derived_keypoints.items():
        joint, foot = rig.keypoints[toe], rig.keypoints[DERIVABLE_KEYPOINTS[toe]]
        entry: dict[str, Any] = {"method": how, "joint": joint, "foot": foot}
        if joint in skeleton.names:
            offset = skeleton.offsets_m[skeleton.index(joint)]
            entry["offset_local_m"] = [round(float(v), 6) for v in offset]
        if how == "end_site":
            entry["how"] = f"the End Site of the foot joint {foot} (the rig has no toe joint)"
        else:
            entry["how"] = (
                f"a joint added {TOE_FORWARD_RATIO:g} shin lengths ahead of the foot joint "
                f"{foot} and {TOE_DROP_RATIO:g} down the shin, fixed in the foot's frame (the rig "
                "has no toe joint, the foot no End Site)"
            )
        out[toe] = entry
    return out
