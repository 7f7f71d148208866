"""A volumetric body driven by the skeleton: capsules for limbs and neck, ellipsoids for the rest.

Design (the ranges and their sources: docs/body_model.md; geometry: docs/conventions.md).

* **Primitives.** Two closed-form shapes, both exact under ray casting (render.py):
  *capsules* (a segment swept by a sphere) for the neck, the shoulder girdle and every limb
  segment, with a second, shorter and thicker capsule over the upper half of the thigh, the
  calf and the forearm so that limbs taper towards the joints; *ellipsoids* (centre, principal
  axes, semi-axes) for the head, the chest, the abdomen, the belly, the pelvis, the hands
  (palm and fingers as one flat block) and the feet (shoes). 16 capsules + 9 ellipsoids.
* **Driven by the skeleton.** Limb capsules join the keypoints (shoulder-elbow-wrist,
  hip-knee-ankle). The trunk is three ellipsoids whose vertical axes follow the spine
  (hip centre -> ``spine`` keypoint -> ``neck``) and whose width axes follow the shoulder line
  (chest), the hip line (pelvis) and their mean (abdomen), so width and depth turn with the
  torso. The head ellipsoid lives in the head frame ``Rs_world_head`` (columns left, up,
  forward) hanging from the top of the head ``p_world_head_top_m``. Hands extend from the wrist
  towards the rig's hand-end joint when ``BodyPoses.joint_names`` has one (else along the
  forearm); feet run from behind the ankle towards the toe-end joint (else the ``toe``
  keypoint), with the sole kept roughly perpendicular to the shin.
* **The camera sits inside the head's silhouette, outside its volume.** The head camera
  (egopose.camera.rig) is ``eye_below_vertex_m`` below the vertex and ``eye_forward_m`` in
  front of the head's vertical axis. The head ellipsoid's front is placed
  :data:`HEAD_CAMERA_CLEARANCE_M` *behind* the camera, so the head never contains the camera
  and no face geometry (nose, cheeks, brows) is in front of it; the wearer cannot see their own
  head, as with the real device.
* **Shape.** :class:`BodyShape` holds named anthropometric sizes for the 1.70 m reference body
  (scaled by ``body.height_m / 1.70`` when building), plus clothing looseness that thickens
  sleeves, trousers and the top. :func:`sample_body_shape` draws a plausible adult from a
  latent girth (build / BMI-like, shared by all girths), a shoulder-vs-hip factor and
  per-dimension noise; :func:`body_shape_bank` draws a seeded bank of clearly different bodies
  (any two differ by at least ``min_separation`` of some dimension's range).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np
from jaxtyping import Float, Int

from egopose.camera.rig import REFERENCE_HEIGHT_M, HeadRigConfig
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.rig import BUILTIN_RIGS
from egopose.skeleton.types import BodyPoses

__all__ = [
    "HEAD_CAMERA_CLEARANCE_M",
    "PART_NAMES",
    "SHAPE_RANGES_M",
    "BodyShape",
    "Primitives",
    "body_shape_bank",
    "build_primitives",
    "part_id",
    "sample_body_shape",
]

PART_NAMES: tuple[str, ...] = (
    "background",
    "head",
    "neck",
    "torso",
    "pelvis",
    "left_upper_arm",
    "left_forearm",
    "left_hand",
    "right_upper_arm",
    "right_forearm",
    "right_hand",
    "left_thigh",
    "left_shin",
    "left_foot",
    "right_thigh",
    "right_shin",
    "right_foot",
)
"""Part label of every pixel; the label id is the index (0 = background)."""

HEAD_CAMERA_CLEARANCE_M = 0.02
"""Gap between the front of the head ellipsoid and the camera, along the face's forward axis.

Larger than 3 sigma of the rig's forward-offset jitter (egopose.camera.rig, 5 mm), so even a
jittered camera stays in front of the head."""

# Anthropometric ranges for the 1.70 m reference body, metres (docs/body_model.md has sources).
SHAPE_RANGES_M: MappingProxyType[str, tuple[float, float]] = MappingProxyType(
    {
        "chest_half_width_m": (0.135, 0.185),
        "chest_half_depth_m": (0.095, 0.145),
        "waist_half_width_m": (0.115, 0.180),
        "waist_half_depth_m": (0.085, 0.135),
        "belly_m": (0.0, 0.08),
        "hip_half_width_m": (0.150, 0.200),
        "hip_half_depth_m": (0.095, 0.135),
        "neck_radius_m": (0.050, 0.068),
        "shoulder_radius_m": (0.045, 0.065),
        "upper_arm_radius_m": (0.038, 0.060),
        "forearm_radius_m": (0.032, 0.047),
        "wrist_radius_m": (0.024, 0.032),
        "thigh_radius_m": (0.072, 0.105),
        "knee_radius_m": (0.045, 0.060),
        "calf_radius_m": (0.050, 0.070),
        "ankle_radius_m": (0.032, 0.042),
        "hand_length_m": (0.165, 0.205),
        "hand_half_width_m": (0.038, 0.050),
        "hand_half_thickness_m": (0.014, 0.022),
        "foot_length_m": (0.245, 0.305),
        "foot_half_width_m": (0.043, 0.058),
        "foot_half_height_m": (0.035, 0.055),
        "head_half_width_m": (0.070, 0.082),
        "head_half_length_m": (0.090, 0.102),
        "head_half_height_m": (0.105, 0.120),
        "sleeve_looseness_m": (0.0, 0.030),
        "trouser_looseness_m": (0.0, 0.035),
        "top_looseness_m": (0.0, 0.040),
    }
)

# How much each dimension follows the latent girth (build) and the shoulder-vs-hip factor
# (positive: larger for broad-shouldered, narrow-hipped bodies).
_GIRTH_LOADING = {
    "chest_half_width_m": 0.6,
    "chest_half_depth_m": 0.8,
    "waist_half_width_m": 0.9,
    "waist_half_depth_m": 0.9,
    "belly_m": 1.0,
    "hip_half_width_m": 0.7,
    "hip_half_depth_m": 0.8,
    "neck_radius_m": 0.6,
    "shoulder_radius_m": 0.6,
    "upper_arm_radius_m": 0.8,
    "forearm_radius_m": 0.7,
    "wrist_radius_m": 0.4,
    "thigh_radius_m": 0.8,
    "knee_radius_m": 0.5,
    "calf_radius_m": 0.6,
    "ankle_radius_m": 0.3,
    "hand_half_thickness_m": 0.3,
    "foot_half_width_m": 0.2,
}
_SHOULDER_LOADING = {
    "chest_half_width_m": 0.7,
    "hip_half_width_m": -0.7,
    "neck_radius_m": 0.5,
    "shoulder_radius_m": 0.5,
    "upper_arm_radius_m": 0.4,
    "forearm_radius_m": 0.4,
    "wrist_radius_m": 0.5,
    "hand_length_m": 0.6,
    "hand_half_width_m": 0.6,
    "foot_length_m": 0.6,
    "foot_half_width_m": 0.5,
    "head_half_width_m": 0.3,
}
_LOOSENESS = ("sleeve_looseness_m", "trouser_looseness_m", "top_looseness_m")


@dataclass(frozen=True)
class BodyShape:
    """One subject's body and clothing sizes for the 1.70 m reference body (metres).

    All fields must lie in :data:`SHAPE_RANGES_M` (docs/body_model.md gives the anthropometric
    sources); lengths are scaled by ``height_m / 1.70`` in :func:`build_primitives`.
    ``*_looseness_m`` is added to the radii (and trunk semi-axes) of the parts the garment
    covers: sleeves (arms), trousers (legs and pelvis), top (chest, abdomen, shoulders).
    """

    chest_half_width_m: float = 0.160
    chest_half_depth_m: float = 0.115
    waist_half_width_m: float = 0.140
    waist_half_depth_m: float = 0.105
    belly_m: float = 0.02
    hip_half_width_m: float = 0.172
    hip_half_depth_m: float = 0.112
    neck_radius_m: float = 0.058
    shoulder_radius_m: float = 0.055
    upper_arm_radius_m: float = 0.047
    forearm_radius_m: float = 0.039
    wrist_radius_m: float = 0.028
    thigh_radius_m: float = 0.086
    knee_radius_m: float = 0.052
    calf_radius_m: float = 0.059
    ankle_radius_m: float = 0.036
    hand_length_m: float = 0.184
    hand_half_width_m: float = 0.043
    hand_half_thickness_m: float = 0.017
    foot_length_m: float = 0.270
    foot_half_width_m: float = 0.049
    foot_half_height_m: float = 0.044
    head_half_width_m: float = 0.076
    head_half_length_m: float = 0.096
    head_half_height_m: float = 0.112
    sleeve_looseness_m: float = 0.005
    trouser_looseness_m: float = 0.008
    top_looseness_m: float = 0.01

    def __post_init__(self) -> None:
        for name, (lo, hi) in SHAPE_RANGES_M.items():
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"BodyShape.{name} must be a finite number, got {value!r}")
            if not lo - 1e-12 <= value <= hi + 1e-12:
                raise ValueError(f"BodyShape.{name}={value} is outside [{lo}, {hi}] m")

    def as_vector(self) -> np.ndarray:
        """All fields in declaration order, each scaled to ``[0, 1]`` over its range."""
        out = []
        for f in fields(self):
            lo, hi = SHAPE_RANGES_M[f.name]
            out.append((getattr(self, f.name) - lo) / (hi - lo))
        return np.asarray(out)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready ``{field: value}``."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def sample_body_shape(rng: np.random.Generator) -> BodyShape:
    """Draw one plausible adult body (and its clothing fit) for the 1.70 m reference body.

    Each dimension sits at a fraction ``q`` of its range, ``q = 0.5 + 0.2 (g·girth + s·sex +
    0.7·noise)`` clipped to ``[0, 1]``, with ``girth ~ N(0, 1)`` shared by all girths (so thick
    arms go with a thick trunk), ``sex ~ U(-1, 1)`` the shoulder-vs-hip factor and independent
    per-dimension noise. ``belly_m`` follows the girth above average only. Clothing looseness is
    uniform over its range (tight to loose), independently per garment.

    Args:
        rng: the generator; the same state gives the same body.
    """
    girth = float(np.clip(rng.standard_normal(), -2.5, 2.5))
    sex = float(rng.uniform(-1.0, 1.0))
    values: dict[str, float] = {}
    for name, (lo, hi) in SHAPE_RANGES_M.items():
        if name in _LOOSENESS:
            values[name] = float(rng.uniform(lo, hi))
            continue
        noise = float(rng.standard_normal())
        if name == "belly_m":
            z = 1.4 * max(girth, 0.0) - 1.2 + 0.5 * noise
        else:
            z = _GIRTH_LOADING.get(name, 0.0) * girth + _SHOULDER_LOADING.get(name, 0.0) * sex
            z += 0.7 * noise
        q = float(np.clip(0.5 + 0.2 * z, 0.0, 1.0))
        values[name] = lo + q * (hi - lo)
    return BodyShape(**values)


def body_shape_bank(
    n: int = 190, seed: int = 0, *, min_separation: float = 0.15, max_tries: int = 100_000
) -> list[BodyShape]:
    """``n`` seeded, clearly different bodies (the paper renders 190 person meshes).

    Candidates from :func:`sample_body_shape` are kept when they differ from every kept body by
    at least ``min_separation`` of the range in some dimension (L-inf distance of
    :meth:`BodyShape.as_vector`).

    Args:
        n: number of bodies (>= 1).
        seed: seed of the bank; the same seed gives the same bank.
        min_separation: required normalised L-inf distance between any two bodies, in [0, 1).
        max_tries: candidates drawn before giving up.

    Raises:
        ValueError: bad arguments, or ``n`` bodies could not be separated within ``max_tries``.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not 0.0 <= min_separation < 1.0:
        raise ValueError(f"min_separation must be in [0, 1), got {min_separation}")
    rng = np.random.default_rng(seed)
    bank: list[BodyShape] = []
    vectors: list[np.ndarray] = []
    for _ in range(max_tries):
        shape = sample_body_shape(rng)
        v = shape.as_vector()
        if vectors and np.abs(np.stack(vectors) - v).max(axis=1).min() < min_separation:
            continue
        bank.append(shape)
        vectors.append(v)
        if len(bank) == n:
            return bank
    raise ValueError(
        f"could only separate {len(bank)} of n={n} bodies by min_separation={min_separation} "
        f"in {max_tries} tries"
    )


def part_id(name: str) -> int:
    """Label id of a part by name (:data:`PART_NAMES`)."""
    try:
        return PART_NAMES.index(name)
    except ValueError:
        raise KeyError(f"unknown part {name!r}; known: {', '.join(PART_NAMES)}") from None


@dataclass(frozen=True, eq=False)
class Primitives:
    """Per-frame volumetric primitives of one body, in the world frame (metres).

    Attributes:
        capsule_a_world_m: ``(N, C, 3)`` first end of every capsule's segment.
        capsule_b_world_m: ``(N, C, 3)`` second end.
        capsule_radius_m: ``(C,)`` capsule radii (constant over frames).
        capsule_part_ids: ``(C,)`` part label (:data:`PART_NAMES` index) of every capsule.
        ellipsoid_center_world_m: ``(N, E, 3)`` ellipsoid centres.
        ellipsoid_Rs_world: ``(N, E, 3, 3)`` principal axes as columns (``R_world_ellipsoid``).
        ellipsoid_semi_axes_m: ``(N, E, 3)`` semi-axis lengths along those columns.
        ellipsoid_part_ids: ``(E,)`` part labels.
        names: ``C + E`` primitive names (capsules first), for inspection.
    """

    capsule_a_world_m: Float[np.ndarray, "n c 3"]
    capsule_b_world_m: Float[np.ndarray, "n c 3"]
    capsule_radius_m: Float[np.ndarray, " c"]
    capsule_part_ids: Int[np.ndarray, " c"]
    ellipsoid_center_world_m: Float[np.ndarray, "n e 3"]
    ellipsoid_Rs_world: Float[np.ndarray, "n e 3 3"]
    ellipsoid_semi_axes_m: Float[np.ndarray, "n e 3"]
    ellipsoid_part_ids: Int[np.ndarray, " e"]
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        N, C = self.capsule_a_world_m.shape[:2]
        E = self.ellipsoid_center_world_m.shape[1]
        expect = {
            "capsule_a_world_m": (N, C, 3),
            "capsule_b_world_m": (N, C, 3),
            "capsule_radius_m": (C,),
            "capsule_part_ids": (C,),
            "ellipsoid_center_world_m": (N, E, 3),
            "ellipsoid_Rs_world": (N, E, 3, 3),
            "ellipsoid_semi_axes_m": (N, E, 3),
            "ellipsoid_part_ids": (E,),
        }
        for name, shape in expect.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name} has shape {np.shape(getattr(self, name))}, want {shape}")
        if self.names and len(self.names) != C + E:
            raise ValueError(f"names has {len(self.names)} entries, want {C + E}")

    @property
    def num_frames(self) -> int:
        return int(self.capsule_a_world_m.shape[0])

    @property
    def num_capsules(self) -> int:
        return int(self.capsule_a_world_m.shape[1])

    @property
    def num_ellipsoids(self) -> int:
        return int(self.ellipsoid_center_world_m.shape[1])

    @property
    def part_ids(self) -> Int[np.ndarray, " p"]:
        """``(C + E,)`` part labels, capsules first."""
        return np.concatenate([self.capsule_part_ids, self.ellipsoid_part_ids])

    def select(self, frames: np.ndarray | list[int] | slice) -> Primitives:
        """The primitives of a subset of frames (same primitive order)."""
        return Primitives(
            capsule_a_world_m=self.capsule_a_world_m[frames],
            capsule_b_world_m=self.capsule_b_world_m[frames],
            capsule_radius_m=self.capsule_radius_m,
            capsule_part_ids=self.capsule_part_ids,
            ellipsoid_center_world_m=self.ellipsoid_center_world_m[frames],
            ellipsoid_Rs_world=self.ellipsoid_Rs_world[frames],
            ellipsoid_semi_axes_m=self.ellipsoid_semi_axes_m[frames],
            ellipsoid_part_ids=self.ellipsoid_part_ids,
            names=self.names,
        )


# ---------------------------------------------------------------------------------------------
# construction
# ---------------------------------------------------------------------------------------------

# Fallback end-joint names (beyond the built-in rigs' own), per side prefix.
_HAND_END_PATTERNS = ("{S}Hand_End", "{S}HandMiddle4", "{S}HandMiddle3_End", "{S}HandIndex1_End")
_TOE_END_PATTERNS = ("{S}Toe_End", "{S}ToeBase_End", "{s}Toe_End", "{S}Foot_End")
_TOE_HEIGHT_ABOVE_SOLE_M = 0.02  # the toe keypoint (ball of the foot) above the sole
_ANKLE_HEIGHT_RATIO = 0.039  # ankle joint above the sole, fraction of stature (Winter 2009)
_HEEL_BEHIND_ANKLE_RATIO = 0.2  # of the foot length: the heel's back behind the ankle joint
_PLAUSIBLE_END_M = (0.05, 0.35)  # accepted wrist->hand-end and ankle->toe-end distances


def _unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def _orthogonalise(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit part of ``v`` orthogonal to the unit vectors ``axis`` (both ``(N, 3)``)."""
    return _unit(v - np.einsum("ni,ni->n", v, axis)[:, None] * axis)


def _frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Columns ``[x', y, x' × y]`` with ``x'`` = ``x`` orthogonalised against the unit ``y``."""
    x = _orthogonalise(x, y)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _end_joint(body: BodyPoses, side: str, kind: str) -> np.ndarray | None:
    """World positions ``(N, 3)`` of the rig's hand-end / toe-end joint of one side, if any."""
    if body.joints_world_m is None or not body.joint_names:
        return None
    field_name = f"{side}_{kind}_end"
    candidates: list[str] = []
    if isinstance(body.meta.get(field_name), str):
        candidates.append(body.meta[field_name])
    rig = BUILTIN_RIGS.get(str(body.meta.get("rig", "")))
    if rig is not None and getattr(rig, field_name) is not None:
        candidates.append(getattr(rig, field_name))
    patterns = _HAND_END_PATTERNS if kind == "hand" else _TOE_END_PATTERNS
    S, s = side.capitalize(), side[0]
    candidates += [p.format(S=S, s=s) for p in patterns]
    lowered = {n.lower(): i for i, n in enumerate(body.joint_names)}
    for name in candidates:
        i = lowered.get(name.lower())
        if i is None:
            # Namespaced rigs ("mixamorig:LeftHand_End").
            matches = [
                j
                for n, j in lowered.items()
                if re.fullmatch(rf".*[:|]{re.escape(name.lower())}", n)
            ]
            i = matches[0] if matches else None
        if i is not None:
            return np.asarray(body.joints_world_m[:, i], dtype=np.float64)
    return None


def _plausible_direction(
    origin: np.ndarray, end: np.ndarray | None, fallback: np.ndarray
) -> np.ndarray:
    """Unit ``origin -> end`` where its length is plausible, else the unit ``fallback``."""
    if end is None:
        return _unit(fallback)
    d = end - origin
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    ok = (length > _PLAUSIBLE_END_M[0]) & (length < _PLAUSIBLE_END_M[1])
    return np.where(ok, _unit(d), _unit(fallback))


def _palm_normal(along: np.ndarray, bend: np.ndarray, x_body: np.ndarray) -> np.ndarray:
    """The hand's thickness axis ``(N, 3)``: the elbow's bend-plane normal, sign-free.

    A neutral forearm (thumb up) puts the palm's normal along the elbow's bend axis; a straight
    arm has none, so the body's lateral axis takes over (palms face the thighs). The two are
    blended as axes, not vectors (the principal axis of ``|bend|² n nᵀ + 0.04 x xᵀ`` in the
    plane across the hand), so the result is continuous and independent of either's sign.
    """
    e1 = _orthogonalise(x_body, along)
    e2 = np.cross(along, e1)
    bx, by = np.einsum("ni,ni->n", bend, e1), np.einsum("ni,ni->n", bend, e2)
    # bend = r (cos φ, sin φ): r² (cos 2φ, sin 2φ) = (bx² - by², 2 bx by).
    psi = 0.5 * np.arctan2(2.0 * bx * by, bx * bx - by * by + 0.04)
    return np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2


def build_primitives(
    body: BodyPoses, shape: BodyShape, *, rig: HeadRigConfig | None = None
) -> Primitives:
    """Pose ``shape`` on every frame of ``body``.

    Args:
        body: the wearer (height-normalised or not: sizes scale with ``body.height_m / 1.70``).
        shape: the subject's body and clothing sizes.
        rig: the head camera rig whose camera the head must not contain (default
            :class:`HeadRigConfig()`); its ``eye_forward_m`` places the front of the head.

    Returns:
        :class:`Primitives` with 16 capsules and 9 ellipsoids per frame.
    """
    rig = HeadRigConfig() if rig is None else rig
    if body.num_frames < 1:
        raise ValueError("body has no frames")
    k = body.height_m / REFERENCE_HEIGHT_M
    sh = shape
    kp = np.asarray(body.keypoints_world_m, dtype=np.float64)
    N = kp.shape[0]

    def K(name: str) -> np.ndarray:
        return kp[:, KEYPOINTS.index(name)]

    caps: list[tuple[str, str, np.ndarray, np.ndarray, float]] = []
    ells: list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray]] = []

    def ellipsoid(name: str, part: str, c: np.ndarray, R: np.ndarray, semi: np.ndarray) -> None:
        ells.append((name, part, c, R, np.broadcast_to(semi, (N, 3)).astype(np.float64)))

    # ---- trunk --------------------------------------------------------------------------
    lhip, rhip, spine, neck = K("left_hip"), K("right_hip"), K("spine"), K("neck")
    lsho, rsho = K("left_shoulder"), K("right_shoulder")
    hip_c = 0.5 * (lhip + rhip)
    trunk_len = np.linalg.norm(neck - hip_c, axis=-1)[:, None]
    up_chest = _unit(neck - spine)
    up_abd = _unit(spine - hip_c)
    hip_line, sho_line = _unit(lhip - rhip), _unit(lsho - rsho)
    R_chest = _frame(sho_line, up_chest)
    R_abd = _frame(sho_line + hip_line, up_abd)
    R_pelvis = _frame(hip_line, up_abd)
    top = sh.top_looseness_m
    bottoms = sh.trouser_looseness_m

    c_chest = neck - 0.26 * trunk_len * up_chest
    chest_semi = np.concatenate(
        [
            np.full((N, 1), (sh.chest_half_width_m + top) * k),
            0.30 * trunk_len + top * k,
            np.full((N, 1), (sh.chest_half_depth_m + top) * k),
        ],
        axis=1,
    )
    ellipsoid("chest", "torso", c_chest, R_chest, chest_semi)

    c_abd = hip_c + 0.36 * trunk_len * up_abd
    abd_half_h = 0.22 * trunk_len
    abd_semi = np.concatenate(
        [
            np.full((N, 1), (sh.waist_half_width_m + top) * k),
            abd_half_h + top * k,
            np.full((N, 1), (sh.waist_half_depth_m + top) * k),
        ],
        axis=1,
    )
    ellipsoid("abdomen", "torso", c_abd, R_abd, abd_semi)

    # The belly: an ellipsoid whose front lies belly_m in front of the abdomen's.
    fwd_abd = R_abd[:, :, 2]
    belly_half_depth = (0.6 * sh.waist_half_depth_m + sh.belly_m + top) * k
    front = (sh.waist_half_depth_m + top + sh.belly_m) * k
    c_belly = c_abd + (front - belly_half_depth) * fwd_abd - 0.25 * abd_half_h * up_abd
    belly_semi = np.concatenate(
        [
            np.full((N, 1), (0.85 * sh.waist_half_width_m + top) * k),
            0.85 * abd_half_h + (0.5 * sh.belly_m + top) * k,
            np.full((N, 1), belly_half_depth),
        ],
        axis=1,
    )
    ellipsoid("belly", "torso", c_belly, R_abd, belly_semi)

    c_pelvis = hip_c + 0.01 * k * up_abd
    ellipsoid(
        "pelvis",
        "pelvis",
        c_pelvis,
        R_pelvis,
        np.array([sh.hip_half_width_m + bottoms, 0.11, sh.hip_half_depth_m + bottoms]) * k,
    )

    # ---- head and neck ------------------------------------------------------------------
    R_head = np.asarray(body.Rs_world_head, dtype=np.float64)
    l_h, u_h, f_h = R_head[:, :, 0], R_head[:, :, 1], R_head[:, :, 2]
    p_pivot = np.asarray(body.p_world_head_m, dtype=np.float64)
    p_top = np.asarray(body.p_world_head_top_m, dtype=np.float64)
    top_above_pivot = np.einsum("ni,ni->n", p_top - p_pivot, u_h)[:, None]
    half_len = sh.head_half_length_m * k
    # Front of the head = camera plane minus the clearance (camera: eye_forward_m along f).
    centre_f = (rig.eye_forward_m - HEAD_CAMERA_CLEARANCE_M) * k - half_len
    c_head = p_pivot + (top_above_pivot - sh.head_half_height_m * k) * u_h + centre_f * f_h
    ellipsoid(
        "head",
        "head",
        c_head,
        np.stack([l_h, u_h, f_h], axis=-1),
        np.array([sh.head_half_width_m, sh.head_half_height_m, sh.head_half_length_m]) * k,
    )
    caps.append(("neck", "neck", neck, p_pivot, sh.neck_radius_m * k))
    caps.append(("shoulders", "torso", lsho, rsho, (sh.shoulder_radius_m + top) * k))

    # ---- arms ---------------------------------------------------------------------------
    x_body = np.asarray(body.Ts_world_body, dtype=np.float64)[:, :3, 0]
    sleeve = sh.sleeve_looseness_m
    for side in ("left", "right"):
        s, e, w = K(f"{side}_shoulder"), K(f"{side}_elbow"), K(f"{side}_wrist")
        caps.append(
            (f"{side}_upper_arm", f"{side}_upper_arm", s, e, (sh.upper_arm_radius_m + sleeve) * k)
        )
        caps.append((f"{side}_forearm", f"{side}_forearm", e, w, (sh.wrist_radius_m + sleeve) * k))
        caps.append(
            (
                f"{side}_forearm_bulk",
                f"{side}_forearm",
                e,
                e + 0.55 * (w - e),
                (sh.forearm_radius_m + sleeve) * k,
            )
        )
        # Hand: length along wrist -> hand end (or the forearm), width in the elbow's bend plane.
        along = _plausible_direction(w, _end_joint(body, side, "hand"), w - e)
        palm_normal = _palm_normal(along, np.cross(_unit(e - s), _unit(w - e)), x_body)
        width_axis = np.cross(palm_normal, along)
        hand_len = sh.hand_length_m * k
        c_hand = w + 0.45 * hand_len * along
        ellipsoid(
            f"{side}_hand",
            f"{side}_hand",
            c_hand,
            np.stack([width_axis, palm_normal, along], axis=-1),
            np.array([sh.hand_half_width_m * k, sh.hand_half_thickness_m * k, 0.55 * hand_len]),
        )

    # ---- legs ---------------------------------------------------------------------------
    for side in ("left", "right"):
        h, kn, a, t = K(f"{side}_hip"), K(f"{side}_knee"), K(f"{side}_ankle"), K(f"{side}_toe")
        caps.append((f"{side}_thigh", f"{side}_thigh", h, kn, (sh.knee_radius_m + bottoms) * k))
        caps.append(
            (
                f"{side}_thigh_bulk",
                f"{side}_thigh",
                h,
                h + 0.5 * (kn - h),
                (sh.thigh_radius_m + bottoms) * k,
            )
        )
        caps.append((f"{side}_shin", f"{side}_shin", kn, a, (sh.ankle_radius_m + bottoms) * k))
        caps.append(
            (
                f"{side}_calf",
                f"{side}_shin",
                kn + 0.12 * (a - kn),
                kn + 0.6 * (a - kn),
                (sh.calf_radius_m + bottoms) * k,
            )
        )
        # Foot: toe direction turned up by the ankle's height over the sole, so a standing
        # foot's sole is horizontal; the sole's up is the shin's direction made orthogonal.
        toe_end = _end_joint(body, side, "toe")
        to_toe = t - a
        dist = np.linalg.norm(to_toe, axis=-1, keepdims=True)
        v = _plausible_direction(a, toe_end, to_toe)
        shin_up = _orthogonalise(kn - a, v)
        ankle_h = _ANKLE_HEIGHT_RATIO * body.height_m
        sin_d = np.clip((ankle_h - _TOE_HEIGHT_ABOVE_SOLE_M * k) / np.maximum(dist, 0.06), 0, 0.7)
        fwd = _unit(np.sqrt(1.0 - sin_d**2) * v + sin_d * shin_up)
        up = _orthogonalise(kn - a, fwd)
        foot_len = sh.foot_length_m * k
        c_foot = (
            a
            + (0.5 - _HEEL_BEHIND_ANKLE_RATIO) * foot_len * fwd
            - (ankle_h - sh.foot_half_height_m * k) * up
        )
        ellipsoid(
            f"{side}_foot",
            f"{side}_foot",
            c_foot,
            np.stack([np.cross(up, fwd), up, fwd], axis=-1),
            np.array([sh.foot_half_width_m * k, sh.foot_half_height_m * k, 0.5 * foot_len]),
        )

    return Primitives(
        capsule_a_world_m=np.stack([c[2] for c in caps], axis=1),
        capsule_b_world_m=np.stack([c[3] for c in caps], axis=1),
        capsule_radius_m=np.array([c[4] for c in caps], dtype=np.float64),
        capsule_part_ids=np.array([part_id(c[1]) for c in caps], dtype=np.int64),
        ellipsoid_center_world_m=np.stack([e[2] for e in ells], axis=1),
        ellipsoid_Rs_world=np.stack([e[3] for e in ells], axis=1),
        ellipsoid_semi_axes_m=np.stack([e[4] for e in ells], axis=1),
        ellipsoid_part_ids=np.array([part_id(e[1]) for e in ells], dtype=np.int64),
        names=tuple(c[0] for c in caps) + tuple(e[0] for e in ells),
    )
