"""Rig detection: a fitted :class:`~egopose.skeleton.rig_mapping.RigMapping` for a skeleton.

:func:`detect_rig` picks the built-in rig (:mod:`egopose.skeleton.builtin_rigs`) whose names all
exist in a skeleton (a namespace shared by every name, such as ``mixamorig:``, is allowed), else
builds one by name patterns (left/right prefixes and suffixes, UpLeg/Thigh, Leg/Shin/Knee, ...;
:func:`pattern_rig`). Only when neither has a joint for every keypoint are toes the skeleton lacks
derived (:mod:`egopose.skeleton.derived_keypoints`; built-ins first, then the patterns), so a rig
whose feet end without a toe joint maps, and a skeleton that has the joints maps as before.
:func:`resolve_rig` turns what a user passed (nothing, a rig name, a mapping) into a mapping fitted
to the skeleton. When a rig's head axes are unknown (the pattern fallback) they are ``None`` and are
estimated from the motion (:func:`estimate_head_axes`).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from egopose.geometry import normalize
from egopose.skeleton.builtin_rigs import BUILTIN_RIGS, builtin_rig
from egopose.skeleton.derived_keypoints import derive_toes, toe_for_foot
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.rig_mapping import DERIVABLE_KEYPOINTS, Axis, RigMapping, RigMappingError
from egopose.skeleton.types import Motion, Skeleton

__all__ = ["detect_rig", "estimate_head_axes", "pattern_rig", "resolve_rig"]


def _namespace(skeleton: Skeleton) -> str:
    """The ``ns:`` prefix shared by every joint name (Mixamo's ``mixamorig:``), or ``""``."""
    first = skeleton.names[0]
    if ":" not in first:
        return ""
    prefix = first[: first.rindex(":") + 1]
    return prefix if all(n.startswith(prefix) for n in skeleton.names) else ""


def detect_rig(skeleton: Skeleton) -> RigMapping:
    """The built-in rig whose keypoint joints all exist in ``skeleton``, else a pattern match.

    A namespace shared by all names (``mixamorig:``) is allowed. Built-ins are tried in the order
    of ``BUILTIN_RIGS``; optional joints the skeleton lacks become ``None``. When neither a
    built-in nor the name patterns give every keypoint a joint, the same order is tried again
    with the missing toes derived (:func:`~egopose.skeleton.derived_keypoints.derive_toes`).

    Raises:
        RigMappingError: when no built-in fits and name patterns leave keypoints unmapped (toes
            too, when their ankle is unmapped); the message lists them.
    """
    prefix = _namespace(skeleton)
    candidates = [rig.with_prefix(prefix) for rig in BUILTIN_RIGS.values()]
    for candidate in candidates:
        if not candidate.missing_keypoints(skeleton):
            return candidate.fit(skeleton)
    try:
        return pattern_rig(skeleton)
    except RigMappingError:
        pass
    for candidate in candidates:
        derived = derive_toes(candidate, skeleton)
        if not derived.missing_keypoints(skeleton):
            return derived.fit(skeleton)
    return pattern_rig(skeleton, derive=True)


def resolve_rig(skeleton: Skeleton, rig: RigMapping | str | None) -> RigMapping:
    """A mapping fitted to ``skeleton``: detected (``None``), a built-in by name (a shared
    namespace such as ``mixamorig:`` is added), or the given mapping checked; toes the skeleton
    lacks are derived (:func:`~egopose.skeleton.derived_keypoints.derive_toes`).

    Raises:
        RigMappingError: unknown rig name, or keypoints the skeleton cannot provide (listed).
    """
    if rig is None:
        return detect_rig(skeleton)
    if isinstance(rig, str):
        base = derive_toes(builtin_rig(rig), skeleton)
        prefixed = derive_toes(builtin_rig(rig).with_prefix(_namespace(skeleton)), skeleton)
        return (prefixed if not prefixed.missing_keypoints(skeleton) else base).fit(skeleton)
    return derive_toes(rig, skeleton).fit(skeleton)


# -- pattern fallback --------------------------------------------------------------------------

_SIDE_PATTERNS = (
    # (side, regex on the name without namespace); the rest of the name is group "core".
    ("left", re.compile(r"^(?:left|Left|LEFT)[_.\s-]?(?P<core>.+)$")),
    ("right", re.compile(r"^(?:right|Right|RIGHT)[_.\s-]?(?P<core>.+)$")),
    ("left", re.compile(r"^(?:l|L)(?:[_.\s-]|(?=[A-Z]))(?P<core>.+)$")),
    ("right", re.compile(r"^(?:r|R)(?:[_.\s-]|(?=[A-Z]))(?P<core>.+)$")),
    ("left", re.compile(r"^(?P<core>.+?)[_.\s-]?(?:left|Left|LEFT)$")),
    ("right", re.compile(r"^(?P<core>.+?)[_.\s-]?(?:right|Right|RIGHT)$")),
    ("left", re.compile(r"^(?P<core>.+?)[_.\s-](?:l|L)$")),
    ("right", re.compile(r"^(?P<core>.+?)[_.\s-](?:r|R)$")),
)

# Core names per limb keypoint, best first (a rig's "Shoulder" is often the clavicle, so an
# "Arm"/"UpperArm" joint wins over it; "Hip" loses to "UpLeg"/"Thigh" for the same reason).
_LIMB_PATTERNS: dict[str, tuple[str, ...]] = {
    "hip": ("upleg", "upperleg", "thigh", "femur", "hip"),
    "knee": ("leg", "lowerleg", "shin", "knee", "calf", "tibia"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toes", "toe", "ball"),
    "shoulder": ("arm", "upperarm", "shldr", "humerus", "shoulder"),
    "elbow": ("forearm", "lowerarm", "elbow", "radius"),
    "wrist": ("hand", "wrist"),
}


def _core(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def _split_side(name: str) -> tuple[str | None, str]:
    bare = name.split(":")[-1].split("|")[-1]
    for side, pattern in _SIDE_PATTERNS:
        m = pattern.match(bare)
        if m:
            return side, _core(m.group("core"))
    return None, _core(bare)


def _ancestors(skeleton: Skeleton, j: int) -> list[int]:
    out = []
    while j >= 0:
        out.append(j)
        j = skeleton.parents[j]
    return out[::-1]  # root first


def pattern_rig(skeleton: Skeleton, *, derive: bool = False) -> RigMapping:
    """A mapping built from common joint-name patterns, with head axes left to estimation.

    ``derive``: a toe no name matched is derived from its foot
    (:func:`~egopose.skeleton.derived_keypoints.toe_for_foot`) when the ankle matched.

    Raises:
        RigMappingError: listing the keypoints no joint name matched (and none derived).
    """
    names = skeleton.names
    split = [_split_side(n) for n in names]
    is_end = [n.endswith("_End") for n in names]
    found: dict[str, str] = {}
    for side in ("left", "right"):
        for limb, cores in _LIMB_PATTERNS.items():
            best: tuple[int, int] | None = None
            for j, (s, core) in enumerate(split):
                if s != side or is_end[j]:
                    continue
                for rank, c in enumerate(cores):
                    if re.fullmatch(c + r"\d?", core):
                        if best is None or rank < best[0]:
                            best = (rank, j)
                        break
            if best is not None:
                found[f"{side}_{limb}"] = names[best[1]]
    head = next(
        (j for j, (s, c) in enumerate(split) if s is None and c == "head" and not is_end[j]), None
    )
    if head is not None:
        found["head"] = names[head]
        chain = _ancestors(skeleton, head)[:-1]
        offsets = np.linalg.norm(np.asarray(skeleton.offsets_m), axis=1)
        necks = [j for j in chain if "neck" in split[j][1]]
        if necks:
            # the neck base: the first neck joint that is not stacked on its parent (CMU's Neck)
            base = next((j for j in necks if offsets[j] > 1e-9), necks[0])
            found["neck"] = names[base]
            below = chain[: chain.index(base)]
            torso = [
                j for j in below if re.search(r"chest|spine|back|torso|abdomen|thorax", split[j][1])
            ]
            if torso:
                found["spine"] = names[torso[-1]]
            elif below:
                found["spine"] = names[below[-1]]
    derived: dict[str, str] = {}
    for toe, ankle in DERIVABLE_KEYPOINTS.items():
        if derive and toe not in found and ankle in found:
            found[toe], derived[toe] = toe_for_foot(skeleton, found[ankle])
    missing = tuple(k for k in KEYPOINTS if k not in found)
    if missing:
        raise RigMappingError(
            f"could not map keypoints: {', '.join(missing)} (no built-in rig "
            f"({', '.join(BUILTIN_RIGS)}) fits and no joint name matched; pass a mapping file). "
            f"Joint names: {', '.join(names)}",
            missing=missing,
        )
    top = next(
        (
            n
            for n, (s, c) in zip(names, split, strict=True)
            if s is None and c in ("headtop", "headtopend")
        ),
        None,
    )
    return RigMapping(
        name="pattern",
        keypoints=found,
        head_joint=found["head"],
        head_top_joint=top,
        derived_keypoints=derived,
    )


# -- head axes from data -----------------------------------------------------------------------


def _axis_tuple(v: np.ndarray) -> Axis:
    return (float(v[0]), float(v[1]), float(v[2]))


def estimate_head_axes(motion: Motion, rig: RigMapping) -> RigMapping:
    """Estimate the head joint's local forward/up axes from a motion.

    Forward: the horizontal normal of the hip line (the way the pelvis faces, +z of the
    body-local frame), expressed in the head joint's frame and averaged over frames. Up: the
    neck→head direction in the head frame, averaged, then made orthogonal to forward. Both are
    recorded with ``head_axes_estimated=True``.

    Raises:
        RigMappingError: when the motion's hips never give a horizontal line.
    """
    Rs, ps = motion.forward_kinematics()
    sk = motion.skeleton
    h = sk.index(rig.head_joint)
    lh, rh = sk.index(rig.keypoints["left_hip"]), sk.index(rig.keypoints["right_hip"])
    x = ps[:, lh] - ps[:, rh]
    x[:, 1] = 0.0
    ok = np.linalg.norm(x, axis=1) > 1e-6
    if not ok.any():
        raise RigMappingError(f"cannot estimate head axes for rig {rig.name!r}: hip line vertical")
    fwd_world = normalize(np.cross(x[ok], np.array([0.0, 1.0, 0.0])))
    R_head_world = np.swapaxes(Rs[ok, h], -1, -2)
    f_local = normalize(np.einsum("nij,nj->ni", R_head_world, fwd_world).mean(0))
    n = sk.index(rig.keypoints["neck"])
    up_world = normalize(ps[ok, h] - ps[ok, n])
    u_local = np.einsum("nij,nj->ni", R_head_world, up_world).mean(0)
    u_local = normalize(u_local - np.dot(u_local, f_local) * f_local)
    return dataclasses.replace(
        rig,
        head_forward_local=_axis_tuple(f_local),
        head_up_local=_axis_tuple(u_local),
        head_axes_estimated=True,
    )
