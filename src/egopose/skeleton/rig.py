"""Rig mapping: which joint of a source skeleton is each of the 17 keypoints, and the head axes.

A :class:`RigMapping` names, for one rig (a joint-naming scheme), the joint of every keypoint in
``KEYPOINTS``, the head joint whose orientation gives the head vectors f and u (as the head
joint's local axes ``head_forward_local`` / ``head_up_local``), an optional *trustworthy*
head-top joint, and optional end points the body model and the head camera need (hand and toe
ends). Four rigs are built in (CMU MotionBuilder-style, Bandai Namco, Daz/Poser-style, Mixamo
with or without a ``mixamorig:``-style namespace); :func:`detect_rig` picks the built-in whose
names all exist in a skeleton, else builds one by name patterns (left/right prefixes and
suffixes, UpLeg/Thigh, Leg/Shin/Knee, ...). A user mapping is plain JSON
(:meth:`RigMapping.from_json`). When a rig's head axes are unknown (the pattern fallback) they are
``None`` and are estimated from the motion (:func:`estimate_head_axes`).

Which joint each keypoint is, per rig, and how the head axes were verified on the shared data:
docs/skeleton.md. Geometry conventions (+y up, metres, f/u): docs/conventions.md.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from egopose.geometry import normalize
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import Motion, Skeleton

__all__ = [
    "BUILTIN_RIGS",
    "RigMapping",
    "RigMappingError",
    "builtin_rig",
    "detect_rig",
    "estimate_head_axes",
    "pattern_rig",
    "resolve_rig",
]

Axis = tuple[float, float, float]

_OPTIONAL_JOINT_FIELDS = (
    "head_top_joint",
    "left_hand_end",
    "right_hand_end",
    "left_toe_end",
    "right_toe_end",
)

_END_FALLBACKS = {
    "left_hand_end": "left_wrist",
    "right_hand_end": "right_wrist",
    "left_toe_end": "left_toe",
    "right_toe_end": "right_toe",
}


class RigMappingError(ValueError):
    """A mapping is invalid or does not fit a skeleton. ``missing`` lists unmapped keypoints."""

    def __init__(self, message: str, missing: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.missing = missing


def _axis(value: Any, field_name: str) -> Axis:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RigMappingError(f"{field_name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise RigMappingError(f"{field_name} must be 3 finite numbers, got {value!r}")
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        raise RigMappingError(f"{field_name} must be non-zero, got {value!r}")
    return (float(v[0] / n), float(v[1] / n), float(v[2] / n))


@dataclass(frozen=True)
class RigMapping:
    """Keypoint-to-joint mapping and head axes for one rig.

    Attributes:
        name: the rig's name (``cmu``, ``bandai``, ``daz``, ``mixamo``, ``pattern``, or a user's).
        keypoints: joint name for every keypoint of ``KEYPOINTS`` (``"head"`` is the head joint,
            the head's pivot at the top of the neck; ``"neck"`` the neck base; ``"spine"`` the
            chest).
        head_joint: the joint whose world rotation carries the head vectors.
        head_forward_local: f in the head joint's local frame, unit; ``None``: estimate from data.
        head_up_local: u in the head joint's local frame, unit; ``None``: estimate from data.
        head_top_joint: a joint at the top of the head that can be trusted (e.g. Mixamo's
            ``HeadTop_End``); ``None``: the head top is estimated (docs/skeleton.md).
        left_hand_end, right_hand_end: a fingertip/hand-end joint, if the rig has one.
        left_toe_end, right_toe_end: the toe-tip joint, if the rig has one.
        leading_frames_to_drop: frames at the start of every file of this rig that are not
            captured data (CMU: 1, the added T-pose).
        head_axes_estimated: True when the head axes were estimated from a motion.
    """

    name: str
    keypoints: Mapping[str, str]
    head_joint: str
    head_forward_local: Axis | None = None
    head_up_local: Axis | None = None
    head_top_joint: str | None = None
    left_hand_end: str | None = None
    right_hand_end: str | None = None
    left_toe_end: str | None = None
    right_toe_end: str | None = None
    leading_frames_to_drop: int = 0
    head_axes_estimated: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise RigMappingError(f"name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.keypoints, Mapping):
            raise RigMappingError(
                f"keypoints must be a mapping, got {type(self.keypoints).__name__}"
            )
        unknown = sorted(set(self.keypoints) - set(KEYPOINTS))
        if unknown:
            raise RigMappingError(
                f"keypoints: unknown keypoint names {unknown}; known: {', '.join(KEYPOINTS)}"
            )
        missing = tuple(k for k in KEYPOINTS if k not in self.keypoints)
        if missing:
            raise RigMappingError(
                f"keypoints: no joint given for {', '.join(missing)}", missing=missing
            )
        for k in KEYPOINTS:
            v = self.keypoints[k]
            if not isinstance(v, str) or not v:
                raise RigMappingError(f"keypoints.{k} must be a joint name string, got {v!r}")
        ordered = MappingProxyType({k: self.keypoints[k] for k in KEYPOINTS})
        object.__setattr__(self, "keypoints", ordered)
        if not isinstance(self.head_joint, str) or not self.head_joint:
            raise RigMappingError(
                f"head_joint must be a joint name string, got {self.head_joint!r}"
            )
        for name in _OPTIONAL_JOINT_FIELDS:
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise RigMappingError(f"{name} must be a joint name string or null, got {v!r}")
        if (self.head_forward_local is None) != (self.head_up_local is None):
            raise RigMappingError(
                "head_forward_local and head_up_local must both be given or both null"
            )
        if self.head_forward_local is not None:
            f = _axis(self.head_forward_local, "head_forward_local")
            u = _axis(self.head_up_local, "head_up_local")
            if abs(float(np.dot(f, u))) > 0.5:
                raise RigMappingError(
                    f"head_forward_local {f} and head_up_local {u} are nearly parallel"
                )
            object.__setattr__(self, "head_forward_local", f)
            object.__setattr__(self, "head_up_local", u)
        if not isinstance(self.leading_frames_to_drop, int) or self.leading_frames_to_drop < 0:
            raise RigMappingError(
                "leading_frames_to_drop must be an integer >= 0, "
                f"got {self.leading_frames_to_drop!r}"
            )

    # -- names -------------------------------------------------------------------------------

    def joint_names(self) -> dict[str, str | None]:
        """Every role this mapping names (keypoints, head joint, optional joints) → joint name."""
        out: dict[str, str | None] = {f"keypoints.{k}": v for k, v in self.keypoints.items()}
        out["head_joint"] = self.head_joint
        for name in _OPTIONAL_JOINT_FIELDS:
            out[name] = getattr(self, name)
        return out

    def with_prefix(self, prefix: str) -> RigMapping:
        """The same mapping with every joint name prefixed (e.g. ``"mixamorig:"``)."""
        if not prefix:
            return self
        changes: dict[str, Any] = {
            "keypoints": {k: prefix + v for k, v in self.keypoints.items()},
            "head_joint": prefix + self.head_joint,
        }
        for name in _OPTIONAL_JOINT_FIELDS:
            v = getattr(self, name)
            changes[name] = None if v is None else prefix + v
        return dataclasses.replace(self, **changes)

    def missing_keypoints(self, skeleton: Skeleton) -> tuple[str, ...]:
        """Keypoints whose joint is not in ``skeleton`` (the head joint counts as ``head``)."""
        names = set(skeleton.names)
        missing = [k for k, j in self.keypoints.items() if j not in names]
        if self.head_joint not in names and "head" not in missing:
            missing.insert(0, "head")
        return tuple(missing)

    def fit(self, skeleton: Skeleton) -> RigMapping:
        """This mapping checked against ``skeleton``; optional joints it lacks become ``None``.

        Raises:
            RigMappingError: listing the keypoints whose joints the skeleton does not have.
        """
        missing = self.missing_keypoints(skeleton)
        if missing:
            names = set(skeleton.names)
            joint = {k: self.keypoints[k] for k in missing}
            if "head" in joint and self.keypoints["head"] in names:
                joint["head"] = self.head_joint
            detail = ", ".join(f"{k} ({j})" for k, j in joint.items())
            raise RigMappingError(
                f"rig {self.name!r} does not fit this skeleton; unmapped keypoints: {detail}",
                missing=missing,
            )
        names = set(skeleton.names)
        changes: dict[str, str | None] = {
            n: None for n in _OPTIONAL_JOINT_FIELDS if getattr(self, n) not in names | {None}
        }
        # A rig variant without the named fingertip/toe tip often still ends the wrist or toe in
        # an End Site (``LeftHand_End``); use it when it has length (Bandai's are zero-length).
        for field_name, keypoint in _END_FALLBACKS.items():
            if getattr(self, field_name) is None or field_name in changes:
                end = f"{self.keypoints[keypoint]}_End"
                if end in names and np.linalg.norm(skeleton.offsets_m[skeleton.index(end)]) > 1e-6:
                    changes[field_name] = end
        return dataclasses.replace(self, **changes) if changes else self

    # -- JSON --------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A plain-JSON dictionary (the :meth:`from_dict` format)."""
        return {
            "name": self.name,
            "keypoints": dict(self.keypoints),
            "head_joint": self.head_joint,
            "head_forward_local": None
            if self.head_forward_local is None
            else list(self.head_forward_local),
            "head_up_local": None if self.head_up_local is None else list(self.head_up_local),
            **{n: getattr(self, n) for n in _OPTIONAL_JOINT_FIELDS},
            "leading_frames_to_drop": self.leading_frames_to_drop,
            "head_axes_estimated": self.head_axes_estimated,
        }

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "mapping") -> RigMapping:
        """Build and validate a mapping from plain data; errors name ``source`` and the field."""
        if not isinstance(data, dict):
            raise RigMappingError(
                f"{source}: top level must be an object, got {type(data).__name__}"
            )
        allowed = {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise RigMappingError(f"{source}: unknown fields {unknown}; allowed: {sorted(allowed)}")
        for required in ("name", "keypoints", "head_joint"):
            if required not in data:
                raise RigMappingError(f"{source}: missing required field {required!r}")
        if not isinstance(data["keypoints"], dict):
            raise RigMappingError(f"{source}: field 'keypoints' must be an object keypoint → joint")
        if "head_axes_estimated" in data and not isinstance(data["head_axes_estimated"], bool):
            raise RigMappingError(f"{source}: field 'head_axes_estimated' must be true or false")
        try:
            return cls(**data)
        except RigMappingError as exc:
            raise RigMappingError(f"{source}: {exc}", missing=exc.missing) from None
        except TypeError as exc:
            raise RigMappingError(f"{source}: {exc}") from None

    @classmethod
    def from_json(cls, path: str | Path) -> RigMapping:
        """Read a user mapping file (plain JSON, the :meth:`to_dict` format)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise RigMappingError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
        except OSError as exc:
            raise RigMappingError(f"{path}: cannot read mapping file: {exc.strerror}") from None
        return cls.from_dict(data, source=str(path))

    def to_json(self, path: str | Path) -> None:
        """Write this mapping as JSON (read it back with :meth:`from_json`)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")


# -- built-in rigs -----------------------------------------------------------------------------


def _sided(left: dict[str, str], mirror: Callable[[str], str]) -> dict[str, str]:
    """Left keypoints plus their right counterparts, named by ``mirror(left joint name)``."""
    out = dict(left)
    for k, v in left.items():
        out["right_" + k.removeprefix("left_")] = mirror(v)
    return out


_LIMBS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")

# The MotionBuilder limb names that the CMU conversion and Mixamo share.
_MOTIONBUILDER_LIMBS = _sided(
    dict(
        zip(
            [f"left_{p}" for p in _LIMBS],
            [
                "LeftArm",
                "LeftForeArm",
                "LeftHand",
                "LeftUpLeg",
                "LeftLeg",
                "LeftFoot",
                "LeftToeBase",
            ],
            strict=True,
        )
    ),
    lambda n: "Right" + n.removeprefix("Left"),
)

# CMU MotionBuilder-style (Hahne's 2010 conversion). Neck sits on Spine1: the neck base is Neck1.
# On the zero-rotation pose the Head joint's local +Z is forward and +Y up (verified: walking,
# docs/skeleton.md). The Head End Site is below the head top, so it is not trusted.
_CMU = RigMapping(
    name="cmu",
    keypoints={
        "head": "Head",
        "neck": "Neck1",
        "spine": "Spine1",
        **_MOTIONBUILDER_LIMBS,
    },
    head_joint="Head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    head_top_joint=None,
    left_hand_end="LeftHandIndex1_End",
    right_hand_end="RightHandIndex1_End",
    left_toe_end="LeftToeBase_End",
    right_toe_end="RightToeBase_End",
    leading_frames_to_drop=1,
)

# Bandai Namco Research Motion Dataset: bones along local +X; the head's forward is local +Y and
# up local +X (verified on walking clips, docs/skeleton.md). End Sites have zero offsets, so there
# are no hand/toe ends and no head top.
_BANDAI = RigMapping(
    name="bandai",
    keypoints={
        "head": "Head",
        "neck": "Neck",
        "spine": "Chest",
        **_sided(
            dict(
                zip(
                    [f"left_{p}" for p in _LIMBS],
                    ["UpperArm_L", "LowerArm_L", "Hand_L"]
                    + ["UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"],
                    strict=True,
                )
            ),
            lambda n: n.removesuffix("_L") + "_R",
        ),
    },
    head_joint="Head",
    head_forward_local=(0.0, 1.0, 0.0),
    head_up_local=(1.0, 0.0, 0.0),
)

# Daz/Poser-style BVH: rest pose is a T-pose facing +z with +y up and no joint orients, so the
# head's local +Z is forward and +Y up (the BVH rest-pose convention; no shared data to verify).
_DAZ = RigMapping(
    name="daz",
    keypoints={
        "head": "head",
        "neck": "neck",
        "spine": "chest",
        **_sided(
            dict(
                zip(
                    [f"left_{p}" for p in _LIMBS],
                    ["lShldr", "lForeArm", "lHand", "lThigh", "lShin", "lFoot", "lToe"],
                    strict=True,
                )
            ),
            lambda n: "r" + n.removeprefix("l"),
        ),
    },
    head_joint="head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    left_hand_end="lHand_End",
    right_hand_end="rHand_End",
    left_toe_end="lToe_End",
    right_toe_end="rToe_End",
)

# Mixamo: T-pose rest facing +z, +y up; HeadTop_End is a real head-top point and is trusted.
_MIXAMO = RigMapping(
    name="mixamo",
    keypoints={
        "head": "Head",
        "neck": "Neck",
        "spine": "Spine2",
        **_MOTIONBUILDER_LIMBS,
    },
    head_joint="Head",
    head_forward_local=(0.0, 0.0, 1.0),
    head_up_local=(0.0, 1.0, 0.0),
    head_top_joint="HeadTop_End",
    left_hand_end="LeftHandMiddle4",
    right_hand_end="RightHandMiddle4",
    left_toe_end="LeftToe_End",
    right_toe_end="RightToe_End",
)

BUILTIN_RIGS: Mapping[str, RigMapping] = MappingProxyType(
    {r.name: r for r in (_CMU, _BANDAI, _DAZ, _MIXAMO)}
)


def builtin_rig(name: str) -> RigMapping:
    """A built-in rig by name (``cmu``, ``bandai``, ``daz``, ``mixamo``)."""
    try:
        return BUILTIN_RIGS[name]
    except KeyError:
        raise RigMappingError(
            f"unknown rig {name!r}; built-in rigs: {', '.join(BUILTIN_RIGS)}"
        ) from None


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
    of ``BUILTIN_RIGS``; optional joints the skeleton lacks become ``None``.

    Raises:
        RigMappingError: when no built-in fits and name patterns leave keypoints unmapped; the
            message lists them.
    """
    prefix = _namespace(skeleton)
    for rig in BUILTIN_RIGS.values():
        candidate = rig.with_prefix(prefix)
        if not candidate.missing_keypoints(skeleton):
            return candidate.fit(skeleton)
    return pattern_rig(skeleton)


def resolve_rig(skeleton: Skeleton, rig: RigMapping | str | None) -> RigMapping:
    """A mapping fitted to ``skeleton``: detected (``None``), a built-in by name (a shared
    namespace such as ``mixamorig:`` is added), or the given mapping checked.

    Raises:
        RigMappingError: unknown rig name, or keypoints the skeleton cannot provide (listed).
    """
    if rig is None:
        return detect_rig(skeleton)
    if isinstance(rig, str):
        base = builtin_rig(rig)
        prefixed = base.with_prefix(_namespace(skeleton))
        return (prefixed if not prefixed.missing_keypoints(skeleton) else base).fit(skeleton)
    return rig.fit(skeleton)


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


def pattern_rig(skeleton: Skeleton) -> RigMapping:
    """A mapping built from common joint-name patterns, with head axes left to estimation.

    Raises:
        RigMappingError: listing the keypoints no joint name matched.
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
    return RigMapping(name="pattern", keypoints=found, head_joint=found["head"], head_top_joint=top)


# -- head axes from data -----------------------------------------------------------------------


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
        head_forward_local=tuple(float(v) for v in f_local),
        head_up_local=tuple(float(v) for v in u_local),
        head_axes_estimated=True,
    )
