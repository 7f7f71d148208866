"""The procedural subject: a Mixamo-named joint tree with randomised adult proportions.

Design: a subject is drawn once per sequence (:func:`sample_subject`) and turned into a
:class:`~egopose.skeleton.types.Skeleton` (:func:`build_skeleton`) whose offsets never change, so
bone lengths are constant by construction. :class:`BodyDims` caches the lengths and rest positions
the action generators and the inverse kinematics need.

Rest pose (all local rotations the identity): standing upright, arms hanging straight down, the
body facing +z with +x the wearer's left and +y up (docs/conventions.md). Every joint frame is
then aligned with the world, so the Head joint's local +z is forward and +y up. The floor is
``y = 0``: the ankle joint stands ``0.039 H`` above it, the ball of the foot (``ToeBase``)
``0.012 H`` and the toe tip (``Toe_End``) ``0.008 H``; ``HeadTop_End`` is at ``y = H``.

Joint names are Mixamo's without the ``mixamorig:`` prefix; End Sites are joints named
``<parent>_End`` (the fingertip is ``LeftHand_End``), except ``HeadTop_End``, the top of the head.
Proportions follow Drillis & Contini (via Winter 2009) as fractions of the stature ``H``; each
subject jitters segment groups by a few percent and is then rescaled so that its standing height
is exactly ``H``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.types import Skeleton

__all__ = [
    "JOINT_NAMES",
    "JOINT_PARENTS",
    "MAX_HEIGHT_M",
    "MIN_HEIGHT_M",
    "BodyDims",
    "SubjectParams",
    "body_dims",
    "build_skeleton",
    "sample_subject",
]

MIN_HEIGHT_M = 1.5
MAX_HEIGHT_M = 1.95

# (joint, parent), in topological order.
_TREE: tuple[tuple[str, str | None], ...] = (
    ("Hips", None),
    ("Spine", "Hips"),
    ("Spine1", "Spine"),
    ("Spine2", "Spine1"),
    ("Neck", "Spine2"),
    ("Head", "Neck"),
    ("HeadTop_End", "Head"),
    ("LeftShoulder", "Spine2"),
    ("LeftArm", "LeftShoulder"),
    ("LeftForeArm", "LeftArm"),
    ("LeftHand", "LeftForeArm"),
    ("LeftHand_End", "LeftHand"),
    ("RightShoulder", "Spine2"),
    ("RightArm", "RightShoulder"),
    ("RightForeArm", "RightArm"),
    ("RightHand", "RightForeArm"),
    ("RightHand_End", "RightHand"),
    ("LeftUpLeg", "Hips"),
    ("LeftLeg", "LeftUpLeg"),
    ("LeftFoot", "LeftLeg"),
    ("LeftToeBase", "LeftFoot"),
    ("LeftToe_End", "LeftToeBase"),
    ("RightUpLeg", "Hips"),
    ("RightLeg", "RightUpLeg"),
    ("RightFoot", "RightLeg"),
    ("RightToeBase", "RightFoot"),
    ("RightToe_End", "RightToeBase"),
)
JOINT_NAMES: tuple[str, ...] = tuple(n for n, _ in _TREE)
JOINT_PARENTS: tuple[int, ...] = tuple(-1 if p is None else JOINT_NAMES.index(p) for _, p in _TREE)

# Segment lengths as fractions of stature (Drillis & Contini 1966 via Winter 2009, rounded).
# Vertical chain: ankle 0.039 + shank 0.246 + thigh 0.245 + hip_drop 0.030 = 0.560 (Hips);
# + spine 0.05 + 0.07 + 0.07 + neck 0.08 + head 0.05 = 0.880 (Head pivot); + head_top 0.12 = 1.
_FRACTIONS: dict[str, float] = {
    "ankle_height": 0.039,
    "shank": 0.246,
    "thigh": 0.245,
    "hip_drop": 0.030,
    "hip_half_width": 0.052,
    "spine": 0.050,
    "spine1": 0.070,
    "spine2": 0.070,
    "neck": 0.080,
    "head": 0.050,
    "head_top": 0.120,
    "clavicle_rise": 0.055,
    "clavicle_out": 0.020,
    "shoulder_out": 0.100,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
    "foot_ball": 0.085,
    "foot_drop": 0.027,
    "toe": 0.035,
}

# Groups jittered together (relative standard deviation).
_GROUP_JITTER: dict[str, tuple[tuple[str, ...], float]] = {
    "legs": (("shank", "thigh"), 0.03),
    "torso": (("spine", "spine1", "spine2", "neck"), 0.03),
    "head": (("head", "head_top"), 0.02),
    "arms": (("upper_arm", "forearm", "hand"), 0.03),
    "hips": (("hip_half_width",), 0.06),
    "shoulders": (("shoulder_out", "clavicle_out"), 0.06),
    "feet": (("foot_ball", "toe"), 0.04),
}
_VERTICAL = (
    "ankle_height",
    "shank",
    "thigh",
    "hip_drop",
    "spine",
    "spine1",
    "spine2",
    "neck",
    "head",
    "head_top",
)


@dataclass(frozen=True)
class SubjectParams:
    """One procedural subject: body proportions and movement style.

    Attributes:
        seed: the seed the subject was drawn from (provenance only).
        height_m: standing height, floor to the top of the head, in [1.5, 1.95].
        segments_m: named segment lengths in metres (keys of the proportion table).
        speed_scale: multiplies walking and running speeds (~N(1, 0.08)).
        gesture_scale: amplitude of gestures, look-arounds and sway ([0.8, 1.2]).
        tempo: duration scale of transitions (>1 is slower), [0.85, 1.2].
        arm_swing: arm swing while walking, relative ([0.6, 1.3]).
        step_width_m: lateral distance of a walking foot from the path centre line.
        lean_deg: forward trunk lean while walking.
        cadence_scale: multiplies step frequency ([0.92, 1.08]).
    """

    seed: int
    height_m: float
    segments_m: dict[str, float]
    speed_scale: float = 1.0
    gesture_scale: float = 1.0
    tempo: float = 1.0
    arm_swing: float = 1.0
    step_width_m: float = 0.06
    lean_deg: float = 3.0
    cadence_scale: float = 1.0

    def __post_init__(self) -> None:
        if not (MIN_HEIGHT_M - 1e-9 <= self.height_m <= MAX_HEIGHT_M + 1e-9):
            raise ValueError(f"height_m={self.height_m} outside [{MIN_HEIGHT_M}, {MAX_HEIGHT_M}] m")
        missing = sorted(set(_FRACTIONS) - set(self.segments_m))
        if missing:
            raise ValueError(f"segments_m lacks {missing}")

    @property
    def scale(self) -> float:
        """Height relative to the reference body (``REFERENCE_HEIGHT_M``, 1.70 m)."""
        return self.height_m / REFERENCE_HEIGHT_M

    def to_dict(self) -> dict:
        """JSON-ready description (for ``Motion.meta`` and manifests)."""
        d = asdict(self)
        d["segments_m"] = {k: round(float(v), 6) for k, v in self.segments_m.items()}
        return d


def sample_subject(rng: np.random.Generator, *, seed: int = 0) -> SubjectParams:
    """Draw a realistic adult: height U(1.5, 1.95) m, proportions jittered by group, style."""
    height_m = float(rng.uniform(MIN_HEIGHT_M, MAX_HEIGHT_M))
    frac = dict(_FRACTIONS)
    for keys, sd in _GROUP_JITTER.values():
        g = float(np.clip(rng.normal(1.0, sd), 1 - 2.5 * sd, 1 + 2.5 * sd))
        for k in keys:
            frac[k] *= g * float(np.clip(rng.normal(1.0, 0.01), 0.975, 1.025))
    vertical = sum(frac[k] for k in _VERTICAL)
    segments_m = {k: v / vertical * height_m for k, v in frac.items()}
    s = height_m / REFERENCE_HEIGHT_M
    return SubjectParams(
        seed=int(seed),
        height_m=height_m,
        segments_m=segments_m,
        speed_scale=float(np.clip(rng.normal(1.0, 0.08), 0.8, 1.2)) * s**0.5,
        gesture_scale=float(rng.uniform(0.8, 1.2)),
        tempo=float(rng.uniform(0.85, 1.2)),
        arm_swing=float(rng.uniform(0.6, 1.3)),
        step_width_m=float(rng.uniform(0.045, 0.075)) * s,
        lean_deg=float(rng.uniform(1.0, 6.0)),
        cadence_scale=float(rng.uniform(0.92, 1.08)),
    )


def _offsets(seg: dict[str, float]) -> np.ndarray:
    hw, cl_out, sh_out = seg["hip_half_width"], seg["clavicle_out"], seg["shoulder_out"]
    off: dict[str, tuple[float, float, float]] = {
        "Hips": (0.0, 0.0, 0.0),
        "Spine": (0.0, seg["spine"], 0.0),
        "Spine1": (0.0, seg["spine1"], 0.0),
        "Spine2": (0.0, seg["spine2"], 0.0),
        "Neck": (0.0, seg["neck"], 0.0),
        "Head": (0.0, seg["head"], 0.0),
        "HeadTop_End": (0.0, seg["head_top"], 0.0),
        "UpLeg": (hw, -seg["hip_drop"], 0.0),
        "Leg": (0.0, -seg["thigh"], 0.0),
        "Foot": (0.0, -seg["shank"], 0.0),
        "ToeBase": (0.0, -seg["foot_drop"], seg["foot_ball"]),
        "Toe_End": (0.0, -seg["foot_drop"] * 0.15, seg["toe"]),
        "Shoulder": (cl_out, seg["clavicle_rise"], 0.0),
        "Arm": (sh_out, 0.1 * seg["clavicle_rise"], 0.0),
        "ForeArm": (0.0, -seg["upper_arm"], 0.0),
        "Hand": (0.0, -seg["forearm"], 0.0),
        "Hand_End": (0.0, -seg["hand"], 0.0),
    }
    rows = []
    for name in JOINT_NAMES:
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            if name.startswith(side):
                x, y, z = off[name[len(side) :]]
                rows.append((sign * x, y, z))
                break
        else:
            rows.append(off[name])
    return np.asarray(rows, dtype=np.float64)


def build_skeleton(subject: SubjectParams) -> Skeleton:
    """The subject's joint tree (rest pose: module docstring)."""
    return Skeleton(
        names=JOINT_NAMES, parents=JOINT_PARENTS, offsets_m=_offsets(subject.segments_m)
    )


@dataclass(frozen=True)
class BodyDims:
    """Lengths and rest positions of one skeleton that the generators use (metres).

    Attributes:
        height_m: standing height.
        hips_rest_y_m: ``Hips`` height when standing straight (rest pose on the floor).
        upleg_offsets_m: ``(2, 3)`` hip joints (left, right) in the ``Hips`` frame.
        thigh_m, shank_m: leg bone lengths.
        toe_offset_m: ``(3,)`` ``ToeBase`` in the ``Foot`` (ankle) frame.
        toe_base_y_m: ``ToeBase`` height above the floor with the foot flat.
        shoulders_chest_m: ``(2, 3)`` shoulder joints (``LeftArm``, ``RightArm``) in the
            ``Spine2`` frame with the clavicles at rest.
        clavicle_offsets_m: ``(2, 3)`` clavicles in the ``Spine2`` frame.
        arm_offsets_m: ``(2, 3)`` shoulder joints in the clavicle frames.
        upper_arm_m, forearm_m: arm bone lengths.
        spine_offsets_m: ``(3, 3)`` offsets of Spine, Spine1, Spine2.
        chest_rest_y_m: ``Spine2`` height at rest.
        head_rest_y_m: ``Head`` (pivot) height at rest.
    """

    height_m: float
    hips_rest_y_m: float
    upleg_offsets_m: np.ndarray
    thigh_m: float
    shank_m: float
    toe_offset_m: np.ndarray
    toe_base_y_m: float
    shoulders_chest_m: np.ndarray
    clavicle_offsets_m: np.ndarray
    arm_offsets_m: np.ndarray
    upper_arm_m: float
    forearm_m: float
    spine_offsets_m: np.ndarray
    chest_rest_y_m: float
    head_rest_y_m: float

    @property
    def scale(self) -> float:
        """Height relative to the reference body (``REFERENCE_HEIGHT_M``, 1.70 m)."""
        return self.height_m / REFERENCE_HEIGHT_M

    @property
    def leg_m(self) -> float:
        return self.thigh_m + self.shank_m

    @property
    def arm_m(self) -> float:
        return self.upper_arm_m + self.forearm_m


def body_dims(subject: SubjectParams) -> BodyDims:
    """Lengths and rest positions of the subject's skeleton (:func:`build_skeleton`)."""
    seg = subject.segments_m
    o = _offsets(seg)
    ix = JOINT_NAMES.index
    ankle_h = seg["ankle_height"]
    hips_rest_y = ankle_h + seg["shank"] + seg["thigh"] + seg["hip_drop"]
    spine = np.stack([o[ix(n)] for n in ("Spine", "Spine1", "Spine2")])
    chest_y = hips_rest_y + float(spine[:, 1].sum())
    toe = o[ix("LeftToeBase")]
    return BodyDims(
        height_m=float(subject.height_m),
        hips_rest_y_m=float(hips_rest_y),
        upleg_offsets_m=np.stack([o[ix("LeftUpLeg")], o[ix("RightUpLeg")]]),
        thigh_m=float(seg["thigh"]),
        shank_m=float(seg["shank"]),
        toe_offset_m=toe.copy(),
        toe_base_y_m=float(ankle_h + toe[1]),
        shoulders_chest_m=np.stack(
            [o[ix(f"{s}Shoulder")] + o[ix(f"{s}Arm")] for s in ("Left", "Right")]
        ),
        clavicle_offsets_m=np.stack([o[ix("LeftShoulder")], o[ix("RightShoulder")]]),
        arm_offsets_m=np.stack([o[ix("LeftArm")], o[ix("RightArm")]]),
        upper_arm_m=float(seg["upper_arm"]),
        forearm_m=float(seg["forearm"]),
        spine_offsets_m=spine,
        chest_rest_y_m=float(chest_y),
        head_rest_y_m=float(chest_y + seg["neck"] + seg["head"]),
    )
