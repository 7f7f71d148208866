"""A volumetric body driven by the skeleton: capsules for limbs and neck, ellipsoids for the rest.

Design (the ranges and their sources: docs/body_model.md; geometry: docs/conventions.md).

* **Primitives** (:class:`~egopose.synthesis.primitives.Primitives`). Two closed-form shapes,
  both exact under ray casting (render.py): *capsules* (a segment swept by a sphere) for the
  neck, the shoulder girdle and every limb segment, with a second, shorter and thicker capsule
  over the upper half of the thigh, the calf and the forearm so that limbs taper towards the
  joints; *ellipsoids* (centre, principal axes, semi-axes) for the head, the chest, the abdomen,
  the belly, the pelvis, the hands (palm and fingers as one flat block) and the feet (shoes).
  16 capsules + 9 ellipsoids.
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
* **Shape** (:mod:`egopose.synthesis.body_shape`): the sizes of a
  :class:`~egopose.synthesis.body_shape.BodyShape` are for the 1.70 m reference body and are
  scaled by ``body.height_m / 1.70`` here; clothing looseness thickens sleeves, trousers and
  the top.
"""

from __future__ import annotations

import re

import numpy as np

from egopose.camera.rig import HeadRigConfig
from egopose.skeleton.builtin_rigs import BUILTIN_RIGS
from egopose.skeleton.height import REFERENCE_HEIGHT_M
from egopose.skeleton.keypoints import KEYPOINTS
from egopose.skeleton.types import BodyPoses
from egopose.synthesis.body_shape import BodyShape
from egopose.synthesis.primitives import Primitives, part_id

__all__ = ["HEAD_CAMERA_CLEARANCE_M", "build_primitives"]

HEAD_CAMERA_CLEARANCE_M = 0.02
"""Gap between the front of the head ellipsoid and the camera, along the face's forward axis.

Larger than 3 sigma of the rig's forward-offset jitter (egopose.camera.rig, 5 mm), so even a
jittered camera stays in front of the head."""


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
