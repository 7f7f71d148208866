"""Pose channels and their assembly into joint rotations (feet planted by leg IK).

Design: the action generators (:mod:`egopose.motion.actions`) do not write joint rotations. They
write a small set of *channels* per frame (:class:`Channels`): the pelvis pose, spine and head
angles, where each wrist should be (in the chest frame, or in the world), where each foot's ball
(``ToeBase``) is in the world with the foot's yaw and pitch, and which feet are in stance.
:func:`assemble` turns channels into local rotations, all frames at once:

1. the pelvis is lowered where a leg could not reach its foot (:func:`limit_pelvis_height`,
   a smoothed correction, so no velocity jump is introduced);
2. spine, neck and head angles are spread over their joints (``yaw @ pitch @ roll`` each);
3. the arms and legs are solved by analytic two-bone IK (:mod:`egopose.motion.ik`) with hinge
   limits, so a stance foot whose ``ToeBase`` channel is fixed stays fixed in the world;
4. the ankle takes the foot's world orientation ``yaw(foot_yaw) @ rot_x(foot_pitch)`` and the toe
   joint counter-rotates so the toes stay level (the foot can pivot on its ball).

Angles: radians. ``pitch`` is about the local x axis: positive tilts the trunk forward, looks the
head down and points the toes down. ``yaw`` is about +y: positive turns towards the wearer's left
(+x). Axes: docs/conventions.md. Side axes are ordered (left, right); ``SIDE_SIGN = (+1, -1)``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from egopose.geometry import normalize, rot_x, rot_y, rot_z
from egopose.motion.ik import hinge_distance, two_bone_ik
from egopose.motion.skeleton import JOINT_NAMES, BodyDims

__all__ = [
    "ELBOW_FLEX_RANGE_RAD",
    "KNEE_FLEX_RANGE_RAD",
    "SIDE_SIGN",
    "Channels",
    "assemble",
    "limit_pelvis_height",
    "rest_hand_targets",
]

SIDE_SIGN = np.array([1.0, -1.0])
KNEE_FLEX_RANGE_RAD = (np.deg2rad(3.0), np.deg2rad(145.0))
"""Hinge range the leg IK keeps to (the limits checked are 0-150 degrees)."""
ELBOW_FLEX_RANGE_RAD = (np.deg2rad(2.0), np.deg2rad(145.0))
"""Hinge range the arm IK keeps to (the limits checked are 0-150 degrees)."""

_SPINE_SHARE = (0.3, 0.35, 0.35)
_NECK_SHARE = (0.4, 0.6)
_STAND_KNEE_DROP = 0.003  # metres at 1.7 m: the neutral stance keeps the knees ~10 degrees soft
_REACH_FRACTION = 0.999


def rest_hand_targets(dims: BodyDims) -> tuple[np.ndarray, np.ndarray]:
    """Wrist targets and elbow poles (chest frame, ``(2, 3)`` each) for arms hanging relaxed."""
    s = dims.scale
    d = np.stack([np.array([sg * 0.04 * s, -1.0, 0.05 * s]) for sg in SIDE_SIGN])
    d = normalize(d) * 0.985 * dims.arm_m
    targets = dims.shoulders_chest_m + d
    poles = np.stack([np.array([sg * 0.3, -0.2, -1.0]) for sg in SIDE_SIGN])
    return targets, poles


@dataclass
class Channels:
    """Per-frame pose channels (module docstring). ``N`` frames; side axis (left, right).

    Attributes:
        hips_pos: ``(N, 3)`` ``Hips`` position.
        heading: ``(N,)`` body heading (yaw of the pelvis before ``pelvis_yaw``).
        pelvis_yaw, pelvis_pitch, pelvis_roll: ``(N,)`` pelvis angles relative to the heading.
        spine_yaw, spine_pitch, spine_roll: ``(N,)`` chest relative to pelvis (over 3 joints).
        head_yaw, head_pitch, head_roll: ``(N,)`` head relative to chest (over Neck and Head).
        hand_chest: ``(N, 2, 3)`` wrist targets in the ``Spine2`` frame.
        hand_world: ``(N, 2, 3)`` wrist targets in the world, used with weight ``hand_world_w``.
        hand_world_w: ``(N, 2)`` blend weight of ``hand_world`` (0: chest target only).
        elbow_pole: ``(N, 2, 3)`` direction the elbows point to, ``Spine2`` frame.
        wrist_flex: ``(N, 2)`` hand rotation about the forearm's hinge axis.
        clavicle_elev: ``(N, 2)`` shoulder shrug (rotation of the clavicle about z, outward-up).
        toe_pos: ``(N, 2, 3)`` ``ToeBase`` (ball of the foot) in the world.
        foot_yaw: ``(N, 2)`` foot heading in the world.
        foot_pitch: ``(N, 2)`` foot pitch about its ball (positive: heel up / toes down).
        knee_out: ``(N, 2)`` outward component of the knee pole (knees tracking out).
        contact: ``(N, 2)`` the foot is in stance (its ``ToeBase`` does not move).
    """

    hips_pos: np.ndarray
    heading: np.ndarray
    pelvis_yaw: np.ndarray
    pelvis_pitch: np.ndarray
    pelvis_roll: np.ndarray
    spine_yaw: np.ndarray
    spine_pitch: np.ndarray
    spine_roll: np.ndarray
    head_yaw: np.ndarray
    head_pitch: np.ndarray
    head_roll: np.ndarray
    hand_chest: np.ndarray
    hand_world: np.ndarray
    hand_world_w: np.ndarray
    elbow_pole: np.ndarray
    wrist_flex: np.ndarray
    clavicle_elev: np.ndarray
    toe_pos: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    knee_out: np.ndarray
    contact: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.heading.shape[0])

    @classmethod
    def neutral(cls, n: int, dims: BodyDims) -> Channels:
        """Relaxed standing at the origin facing +z, feet under the hips, arms hanging."""
        z = np.zeros(n)
        z2 = np.zeros((n, 2))
        hips = np.tile([0.0, dims.hips_rest_y_m - _STAND_KNEE_DROP * dims.scale, 0.0], (n, 1))
        hands, poles = rest_hand_targets(dims)
        toe = np.stack(
            [
                np.array([dims.upleg_offsets_m[i, 0], dims.toe_base_y_m, dims.toe_offset_m[2]])
                for i in range(2)
            ]
        )
        return cls(
            hips_pos=hips,
            heading=z.copy(),
            pelvis_yaw=z.copy(),
            pelvis_pitch=z.copy(),
            pelvis_roll=z.copy(),
            spine_yaw=z.copy(),
            spine_pitch=z.copy(),
            spine_roll=z.copy(),
            head_yaw=z.copy(),
            head_pitch=z.copy(),
            head_roll=z.copy(),
            hand_chest=np.tile(hands, (n, 1, 1)),
            hand_world=np.zeros((n, 2, 3)),
            hand_world_w=z2.copy(),
            elbow_pole=np.tile(poles, (n, 1, 1)),
            wrist_flex=np.full((n, 2), np.deg2rad(5.0)),
            clavicle_elev=z2.copy(),
            toe_pos=np.tile(toe, (n, 1, 1)),
            foot_yaw=z2.copy(),
            foot_pitch=z2.copy(),
            knee_out=np.full((n, 2), 0.08),
            contact=np.ones((n, 2), dtype=bool),
        )

    def placed(self, x_m: float, z_m: float, yaw: float) -> Channels:
        """These channels (in an anchor's frame) moved into the world: rotated by ``yaw`` about
        +y, then shifted by ``(x_m, 0, z_m)``."""
        R = rot_y(yaw)
        shift = np.array([x_m, 0.0, z_m])
        out = Channels(**{f.name: getattr(self, f.name).copy() for f in fields(self)})
        out.hips_pos = self.hips_pos @ R.T + shift
        out.toe_pos = self.toe_pos @ R.T + shift
        out.hand_world = self.hand_world @ R.T + shift
        out.heading = self.heading + yaw
        out.foot_yaw = self.foot_yaw + yaw
        return out

    @staticmethod
    def concatenate(parts: list[Channels]) -> Channels:
        """Frames of several channel sets, in order."""
        if not parts:
            raise ValueError("no channel sets to concatenate")
        return Channels(
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(Channels)
            }
        )


def _ypr(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    return rot_y(yaw) @ rot_x(pitch) @ rot_z(roll)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R @ v`` for ``(N, 3, 3)`` and ``(N, 3)`` or ``(3,)``."""
    return np.einsum("nij,...j->n...i", R, v) if v.ndim == 1 else np.einsum("nij,nj->ni", R, v)


def foot_rotations(ch: Channels) -> np.ndarray:
    """``R_world_foot`` ``(N, 2, 3, 3)`` from the foot yaw and pitch channels."""
    return rot_y(ch.foot_yaw) @ rot_x(ch.foot_pitch)


def ankle_targets(ch: Channels, dims: BodyDims) -> np.ndarray:
    """Ankle positions ``(N, 2, 3)`` that put each ``ToeBase`` at its channel position."""
    R_f = foot_rotations(ch)
    return ch.toe_pos - np.einsum("nsij,j->nsi", R_f, dims.toe_offset_m)


def pelvis_rotations(ch: Channels) -> np.ndarray:
    """``R_world_hips`` ``(N, 3, 3)``."""
    return _ypr(ch.heading + ch.pelvis_yaw, ch.pelvis_pitch, ch.pelvis_roll)


def limit_pelvis_height(
    hips_pos: np.ndarray,
    R_world_hips: np.ndarray,
    ankles: np.ndarray,
    dims: BodyDims,
    fps: float,
    contact: np.ndarray | None = None,
) -> np.ndarray:
    """Lower the pelvis where a hip is too far above its stance ankle for the leg to reach.

    Only stance feet (``contact``, ``(N, 2)``; default all) constrain the pelvis: a swinging foot
    that is out of reach is missed by the IK instead (it touches nothing).

    The needed drop per frame (the larger over both legs) is widened by a max filter over
    0.1 s and smoothed with a 0.05 s Gaussian, then never taken below the needed drop, so the
    correction is smooth where it acts and exact where it is zero.

    Returns:
        The corrected ``(N, 3)`` pelvis positions.
    """
    hips = np.einsum("nij,sj->nsi", R_world_hips, dims.upleg_offsets_m) + hips_pos[:, None]
    reach = _REACH_FRACTION * hinge_distance(dims.thigh_m, dims.shank_m, KNEE_FLEX_RANGE_RAD[0])
    dxz = np.linalg.norm((hips - ankles)[..., [0, 2]], axis=-1)
    y_max = ankles[..., 1] + np.sqrt(np.maximum(reach**2 - dxz**2, 0.0))
    need = np.maximum(hips[..., 1] - y_max, 0.0)
    if contact is not None:
        need = np.where(contact, need, 0.0)
    need = need.max(axis=1)
    if not np.any(need > 0):
        return hips_pos.copy()
    half = max(1, int(round(0.1 * fps)))
    widened = maximum_filter1d(need, size=2 * half + 1, mode="nearest")
    drop = np.maximum(gaussian_filter1d(widened, sigma=0.05 * fps, mode="nearest"), need)
    out = hips_pos.copy()
    out[:, 1] -= drop
    return out


def assemble(ch: Channels, dims: BodyDims, fps: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """Local rotations ``(N, J, 3, 3)`` and root translations of the procedural skeleton.

    Args:
        ch: the channels (world frame).
        dims: the subject's dimensions.
        fps: frame rate (for the pelvis correction's smoothing).

    Returns:
        ``(local_rotations, hips_pos, info)``: ``hips_pos`` ``(N, 3)`` is the root translation
        after the pelvis correction; ``info`` holds the IK misses in metres (``ankle_miss_m``,
        ``wrist_miss_m``, ``(N, 2)`` each) and the pelvis drop applied.
    """
    N = ch.num_frames
    J = len(JOINT_NAMES)
    ix = JOINT_NAMES.index
    R_loc = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()

    R_hips = pelvis_rotations(ch)
    ankles = ankle_targets(ch, dims)
    hips_pos = limit_pelvis_height(ch.hips_pos, R_hips, ankles, dims, fps, ch.contact)
    R_loc[:, ix("Hips")] = R_hips

    # Spine chain.
    R_w = R_hips
    p_w = hips_pos
    for share, name, off in zip(
        _SPINE_SHARE, ("Spine", "Spine1", "Spine2"), dims.spine_offsets_m, strict=True
    ):
        R_j = _ypr(share * ch.spine_yaw, share * ch.spine_pitch, share * ch.spine_roll)
        R_loc[:, ix(name)] = R_j
        p_w = p_w + _apply(R_w, off)
        R_w = R_w @ R_j
    R_chest, p_chest = R_w, p_w
    for share, name in zip(_NECK_SHARE, ("Neck", "Head"), strict=True):
        R_loc[:, ix(name)] = _ypr(share * ch.head_yaw, share * ch.head_pitch, share * ch.head_roll)

    # Arms.
    wrist_miss = np.zeros((N, 2))
    for i, side in enumerate(("Left", "Right")):
        R_clav = rot_z(SIDE_SIGN[i] * ch.clavicle_elev[:, i])
        R_loc[:, ix(f"{side}Shoulder")] = R_clav
        R_w_clav = R_chest @ R_clav
        p_clav = p_chest + _apply(R_chest, dims.clavicle_offsets_m[i])
        p_sh = p_clav + _apply(R_w_clav, dims.arm_offsets_m[i])
        w = ch.hand_world_w[:, i, None]
        target = (1.0 - w) * (p_chest + _apply(R_chest, ch.hand_chest[:, i])) + w * ch.hand_world[
            :, i
        ]
        pole = _apply(R_chest, ch.elbow_pole[:, i])
        R_ua, flex, reached = two_bone_ik(
            p_sh,
            target,
            pole,
            dims.upper_arm_m,
            dims.forearm_m,
            bend=1.0,
            min_flex=ELBOW_FLEX_RANGE_RAD[0],
            max_flex=ELBOW_FLEX_RANGE_RAD[1],
        )
        wrist_miss[:, i] = np.linalg.norm(reached - target, axis=-1)
        R_loc[:, ix(f"{side}Arm")] = np.swapaxes(R_w_clav, -1, -2) @ R_ua
        R_loc[:, ix(f"{side}ForeArm")] = rot_x(-flex)
        R_loc[:, ix(f"{side}Hand")] = rot_x(-ch.wrist_flex[:, i])

    # Legs.
    R_feet = foot_rotations(ch)
    ankle_miss = np.zeros((N, 2))
    R_hips_T = np.swapaxes(R_hips, -1, -2)
    for i, side in enumerate(("Left", "Right")):
        p_hip = hips_pos + _apply(R_hips, dims.upleg_offsets_m[i])
        pole = np.stack(
            [
                np.sin(ch.foot_yaw[:, i])
                + SIDE_SIGN[i] * ch.knee_out[:, i] * np.cos(ch.foot_yaw[:, i]),
                np.zeros(N),
                np.cos(ch.foot_yaw[:, i])
                - SIDE_SIGN[i] * ch.knee_out[:, i] * np.sin(ch.foot_yaw[:, i]),
            ],
            axis=-1,
        )
        R_thigh, flex, reached = two_bone_ik(
            p_hip,
            ankles[:, i],
            pole,
            dims.thigh_m,
            dims.shank_m,
            bend=-1.0,
            min_flex=KNEE_FLEX_RANGE_RAD[0],
            max_flex=KNEE_FLEX_RANGE_RAD[1],
        )
        ankle_miss[:, i] = np.linalg.norm(reached - ankles[:, i], axis=-1)
        R_knee = rot_x(flex)
        R_loc[:, ix(f"{side}UpLeg")] = R_hips_T @ R_thigh
        R_loc[:, ix(f"{side}Leg")] = R_knee
        R_shank = R_thigh @ R_knee
        R_loc[:, ix(f"{side}Foot")] = np.swapaxes(R_shank, -1, -2) @ R_feet[:, i]
        p = ch.foot_pitch[:, i]
        eps = 0.05
        toe_level = 0.5 * (p + np.sqrt(p * p + eps * eps)) - 0.5 * eps  # smooth max(p, 0)
        R_loc[:, ix(f"{side}ToeBase")] = rot_x(-toe_level)
    info = {
        "ankle_miss_m": ankle_miss,
        "wrist_miss_m": wrist_miss,
        "pelvis_drop_m": ch.hips_pos[:, 1] - hips_pos[:, 1],
    }
    return R_loc, hips_pos, info
