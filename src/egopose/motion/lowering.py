"""Lowering the pelvis: sitting, squatting, picking up, kneeling on one or both knees.

The feet stay planted while the pelvis goes down and comes back up; the seated, squatting and
kneeling heights scale with the subject's height (``H / 1.7``). Frames and axes:
docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.optimize import brentq

from egopose.geometry import rot_x
from egopose.motion.action_base import (
    ActionContext,
    ActionResult,
    D,
    fit_factor,
    param,
    segment_time,
    stance_toe,
    there_and_back,
)
from egopose.motion.curves import bump, ramp, smooth_noise
from egopose.motion.pose import SIDE_SIGN, Channels, rest_hand_targets
from egopose.motion.skeleton import BodyDims

__all__ = [
    "KNEE_ON_FLOOR_M",
    "kneel_both",
    "kneel_leg_geometry",
    "kneel_one",
    "pick_up",
    "sit",
    "squat",
]

KNEE_ON_FLOOR_M = 0.018
"""Height of a kneeling knee joint above the floor at 1.7 m (scaled with height)."""


def _hips_for_hip_joint(dims: BodyDims, side: int, p_hip: np.ndarray, pitch: float) -> np.ndarray:
    """``Hips`` position that puts hip joint ``side`` at ``p_hip`` for a pelvis pitched by
    ``pitch`` (no yaw or roll)."""
    return p_hip - rot_x(pitch) @ dims.upleg_offsets_m[side]


def _blend_pole(ch: Channels, i: int, goal: np.ndarray, w: np.ndarray) -> None:
    """Move arm ``i``'s elbow pole from its rest direction towards ``goal`` with weight ``w``."""
    rest = ch.elbow_pole[0, i].copy()
    ch.elbow_pole[:, i] = rest + (goal - rest) * w[:, None]


def _stance_ankle(dims: BodyDims) -> np.ndarray:
    """``(2, 3)`` ankles in the neutral stance (left, right)."""
    return stance_toe(dims) - dims.toe_offset_m


def _move_hips(
    ch: Channels, start: np.ndarray, goal: np.ndarray, wz: np.ndarray, wy: np.ndarray
) -> None:
    """Move ``Hips`` from ``start`` towards ``goal``: in x/z by weight ``wz``, in y by ``wy``."""
    ch.hips_pos[:, 0] = start[0] + (goal[0] - start[0]) * wz
    ch.hips_pos[:, 2] = start[2] + (goal[2] - start[2]) * wz
    ch.hips_pos[:, 1] = start[1] + (goal[1] - start[1]) * wy


def _bent_legs(
    dims: BodyDims, h: float, shin: float, pitch: float, *, hip_on_thigh: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left knee, left hip joint and the ``Hips`` goal (x = 0) for a pelvis lowered to ``h``.

    The foot stays at its stance ankle and the shank leans forward by ``shin``; the hip joint's
    height is that of ``Hips`` at ``h`` pitched by ``pitch``, kept within reach of the thigh.
    ``hip_on_thigh``: place the hip joint at the knee height minus the clipped drop (squat)
    rather than at the pelvis height (sit); the two differ when the drop is clipped.
    """
    A = _stance_ankle(dims)[0]
    knee = A + dims.shank_m * np.array([0.0, np.cos(shin), np.sin(shin)])
    hip_y = h + (rot_x(pitch) @ dims.upleg_offsets_m[0])[1]
    dy = float(np.clip(knee[1] - hip_y, -0.9 * dims.thigh_m, 0.9 * dims.thigh_m))
    y = knee[1] - dy if hip_on_thigh else hip_y
    hip = np.array([A[0], y, knee[2] - np.sqrt(dims.thigh_m**2 - dy**2)])
    goal = _hips_for_hip_joint(dims, 0, hip, pitch)
    goal[0] = 0.0
    return knee, hip, goal


def _lowered(
    ctx: ActionContext,
    n: int,
    *,
    hips_goal: np.ndarray,
    pitch_goal: float,
    spine_goal: float,
    t_down: float,
    lean_extra: float,
    z_lead: float,
) -> tuple[Channels, np.ndarray, float, float]:
    """Shared timeline of sit/squat/pick-up: down over ``t_down``, hold, up (mirrored).

    ``z_lead`` in [0, 1): the horizontal part of the pelvis path runs ahead of the vertical one by
    this fraction of ``t_down`` (hips back first when sitting).
    """
    t, T = segment_time(ctx, n)
    ch = Channels.neutral(n, ctx.dims)
    td = min(t_down, 0.45 * T)
    start = ch.hips_pos[0].copy()
    wz = there_and_back(t, T, lambda x: ramp(x, 0.0, (1.0 - z_lead) * td))
    wy = there_and_back(t, T, lambda x: ramp(x, z_lead * td, td))
    _move_hips(ch, start, hips_goal, wz, wy)
    hold = there_and_back(t, T, lambda x: ramp(x, 0.0, td))
    lean = there_and_back(t, T, lambda x: bump(x, 0.0, td))
    ch.pelvis_pitch = pitch_goal * hold + 0.5 * lean_extra * lean
    ch.spine_pitch = spine_goal * hold + 0.5 * lean_extra * lean
    return ch, t, T, td


def sit(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Sit down onto a chair behind, stay seated (hands on the thighs, glancing), stand up.

    The seated ``Hips`` height is ``pelvis_height_m`` (0.44-0.49 m x H/1.7); the feet stay planted.
    """
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    h = float(param(params, "pelvis_height_m", lambda: rng.uniform(0.44, 0.49) * s))
    shin = D(float(param(params, "shin_angle_deg", lambda: rng.uniform(0.0, 12.0))))
    pitch, spine = D(-4.0), D(float(rng.uniform(4.0, 14.0)))
    knee, hip, goal = _bent_legs(dims, h, shin, pitch, hip_on_thigh=False)
    td = 1.4 * ctx.subject.tempo
    ch, t, T, td = _lowered(
        ctx,
        n,
        hips_goal=goal,
        pitch_goal=pitch,
        spine_goal=spine,
        t_down=td,
        lean_extra=D(45.0),
        z_lead=0.25,
    )
    seated = there_and_back(t, T, lambda x: ramp(x, 0.8 * td, td + 0.4))
    for i in range(2):
        sgn = SIDE_SIGN[i]
        k_i = np.array([sgn * abs(knee[0]), knee[1], knee[2]])
        h_i = np.array([sgn * abs(hip[0]), hip[1], hip[2]])
        ch.hand_world[:, i] = 0.45 * h_i + 0.55 * k_i + np.array([sgn * 0.03 * s, 0.09 * s, 0.0])
        ch.hand_world_w[:, i] = 0.9 * seated
        _blend_pole(ch, i, np.array([sgn * 0.6, -0.3, -1.0]), seated)
    g = ctx.subject.gesture_scale
    ch.head_yaw += D(20.0) * g * seated * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.25)
    ch.head_pitch += (
        D(10.0) * seated * (0.5 + 0.5 * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2))
    )
    seat = {
        "type": "chair",
        "seat_height_m": float(h - 0.05 * s),
        "position_m": [0.0, float(goal[2])],
    }
    return ActionResult(
        ch, params={"pelvis_height_m": h, "shin_angle_deg": float(np.rad2deg(shin))}, props=[seat]
    )


def squat(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Deep squat with planted feet (``Hips`` at 0.37-0.43 m x H/1.7), arms forward, stand up."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    h = float(param(params, "pelvis_height_m", lambda: rng.uniform(0.37, 0.43) * s))
    shin = D(float(param(params, "shin_angle_deg", lambda: rng.uniform(30.0, 36.0))))
    pitch, spine = D(8.0), D(float(rng.uniform(20.0, 30.0)))
    _, _, goal = _bent_legs(dims, h, shin, pitch, hip_on_thigh=True)
    td = 1.3 * ctx.subject.tempo
    ch, t, T, td = _lowered(
        ctx,
        n,
        hips_goal=goal,
        pitch_goal=pitch,
        spine_goal=spine,
        t_down=td,
        lean_extra=D(10.0),
        z_lead=0.0,
    )
    low = there_and_back(t, T, lambda x: ramp(x, 0.2 * td, td))
    ch.knee_out = ch.knee_out + 0.2 * low[:, None]
    hands, poles = rest_hand_targets(dims)
    for i in range(2):
        sgn = SIDE_SIGN[i]
        fwd = dims.shoulders_chest_m[i] + np.array([-sgn * 0.06 * s, -0.12 * s, 0.42 * s])
        ch.hand_chest[:, i] = hands[i] + (fwd - hands[i]) * low[:, None]
        ch.elbow_pole[:, i] = (
            poles[i] + (np.array([sgn * 0.5, -1.0, 0.0]) - poles[i]) * low[:, None]
        )
    ch.head_pitch += D(-10.0) * low
    return ActionResult(
        ch, params={"pelvis_height_m": h, "shin_angle_deg": float(np.rad2deg(shin))}
    )


def pick_up(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Bend (hip hinge with knees bent) and reach to an object low in front, straighten up."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    hands_sel = str(param(params, "hands", lambda: ["left", "right", "both"][int(rng.integers(3))]))
    drop = float(param(params, "drop_m", lambda: rng.uniform(0.22, 0.32) * s))
    obj = np.array(
        [
            float(rng.uniform(-0.1, 0.1)) * s,
            float(rng.uniform(0.08, 0.2)) * s,
            float(rng.uniform(0.38, 0.5)) * s,
        ]
    )
    start = Channels.neutral(1, dims).hips_pos[0]
    goal = start + np.array([0.0, -drop, -0.14 * s])
    td = 1.1 * ctx.subject.tempo
    ch, t, T, td = _lowered(
        ctx,
        n,
        hips_goal=goal,
        pitch_goal=D(35.0),
        spine_goal=D(float(rng.uniform(35.0, 45.0))),
        t_down=td,
        lean_extra=0.0,
        z_lead=0.0,
    )
    reach = there_and_back(t, T, lambda x: ramp(x, 0.35 * td, td))
    use = {"left": (0,), "right": (1,), "both": (0, 1)}[hands_sel]
    for i in use:
        sgn = SIDE_SIGN[i]
        ch.hand_world[:, i] = obj + np.array([sgn * (0.1 * s if len(use) == 2 else 0.0), 0.0, 0.0])
        ch.hand_world_w[:, i] = reach
        _blend_pole(ch, i, np.array([sgn * 1.0, -0.2, -0.3]), reach)
    ch.head_pitch += D(-20.0) * reach
    return ActionResult(ch, params={"hands": hands_sel, "drop_m": drop, "object_m": obj.tolist()})


def kneel_leg_geometry(
    dims: BodyDims, ankle_dorsi_deg: float = 20.0
) -> dict[str, float | np.ndarray]:
    """Leg pose with the knee on the floor and the toes tucked under (ball of the foot down).

    The knee joint is ``KNEE_ON_FLOOR_M * s`` above the floor, the shank rises backwards by
    ``beta`` and the foot is pitched ``90 deg + beta - ankle_dorsi`` so its ball touches the floor.

    Returns:
        ``beta`` (rad), ``foot_pitch`` (rad), ``knee_y`` and ``toe_from_knee`` (``(3,)``, the
        ``ToeBase`` relative to the knee in the leg's sagittal plane, facing +z).
    """
    s = dims.scale
    knee_y = KNEE_ON_FLOOR_M * s
    v = dims.toe_offset_m
    rho = D(-ankle_dorsi_deg)

    def toe_from_knee(beta: float) -> np.ndarray:
        ankle = dims.shank_m * np.array([0.0, np.sin(beta), -np.cos(beta)])
        return ankle + rot_x(np.pi / 2 + beta + rho) @ v

    beta = brentq(lambda b_: knee_y + toe_from_knee(b_)[1] - dims.toe_base_y_m, 0.0, D(80.0))
    return {
        "beta": float(beta),
        "foot_pitch": float(np.pi / 2 + beta + rho),
        "knee_y": float(knee_y),
        "toe_from_knee": toe_from_knee(beta),
    }


def kneel_one(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Step one foot back and go down onto that knee (the other foot stays planted), get up."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    k = int(param(params, "knee", lambda: int(rng.integers(2))))  # 0: left knee down
    geo = kneel_leg_geometry(dims)
    t, T = segment_time(ctx, n)
    tempo = ctx.subject.tempo
    t_step, t_low = 0.8 * tempo, 1.3 * tempo
    f = fit_factor(t_step + t_low, 0.42 * T)
    t_step, t_low = t_step * f, t_low * f
    ch = Channels.neutral(n, dims)
    sgn = SIDE_SIGN[k]
    alpha = D(8.0)
    x = sgn * float(dims.upleg_offsets_m[0, 0])
    knee = np.array([x, geo["knee_y"], -0.9 * dims.thigh_m])
    hip = knee + dims.thigh_m * np.array([0.0, np.cos(alpha), np.sin(alpha)])
    pitch = D(3.0)
    goal = _hips_for_hip_joint(dims, k, hip, pitch)
    toe_goal = knee + geo["toe_from_knee"]
    toe0 = ch.toe_pos[0, k].copy()
    start = ch.hips_pos[0].copy()
    # Way in: the back foot swings back (toes level), then pivots on its ball while the pelvis
    # comes down; the way out is the time mirror.
    w_step = there_and_back(t, T, lambda x_: ramp(x_, 0.0, t_step))
    lift = there_and_back(t, T, lambda x_: bump(x_, 0.0, t_step))
    ch.toe_pos[:, k] = toe0 + (toe_goal - toe0) * w_step[:, None]
    ch.toe_pos[:, k, 1] += 0.06 * s * lift
    p_step = D(35.0)
    ch.foot_pitch[:, k] = there_and_back(
        t,
        T,
        lambda x_: (
            p_step * ramp(x_, 0.2 * t_step, t_step)
            + (geo["foot_pitch"] - p_step) * ramp(x_, t_step, t_step + 0.8 * t_low)
        ),
    )
    ch.contact[:, k] = there_and_back(t, T, lambda x_: (x_ <= 0.0) | (x_ >= t_step)).astype(bool)
    wz = there_and_back(t, T, lambda x_: ramp(x_, 0.1 * t_step, t_step + 0.6 * t_low))
    wy = there_and_back(t, T, lambda x_: ramp(x_, 0.5 * t_step, t_step + t_low))
    _move_hips(ch, start, goal, wz, wy)
    down = there_and_back(t, T, lambda x_: ramp(x_, 0.5 * t_step, t_step + t_low))
    ch.pelvis_pitch = pitch * down + D(12.0) * there_and_back(
        t, T, lambda x_: bump(x_, 0.3 * t_step, t_step + t_low)
    )
    ch.spine_pitch = D(6.0) * down
    g = ctx.subject.gesture_scale
    held = there_and_back(t, T, lambda x_: ramp(x_, t_step + t_low, t_step + t_low + 0.5))
    ch.head_pitch += (
        D(25.0) * held * (0.6 + 0.4 * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2))
    )
    ch.head_yaw += D(15.0) * g * held * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2)
    # The other hand rests on the front knee (above the planted ankle, the shin near vertical).
    other = 1 - k
    ankle_f = _stance_ankle(dims)[other]
    front_knee = ankle_f + np.array([0.0, dims.shank_m, 0.05 * s])
    ch.hand_world[:, other] = front_knee + np.array([0.0, 0.08 * s, 0.0])
    ch.hand_world_w[:, other] = 0.8 * held
    _blend_pole(ch, other, np.array([SIDE_SIGN[other] * 0.7, -0.3, -1.0]), held)
    return ActionResult(ch, params={"knee": "left" if k == 0 else "right"})


def kneel_both(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Go down onto both knees, pivoting the feet onto their balls (they do not slide), get up."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    geo = kneel_leg_geometry(dims)
    t, T = segment_time(ctx, n)
    td = 1.8 * ctx.subject.tempo
    td *= fit_factor(td, 0.42 * T)
    ch = Channels.neutral(n, dims)
    alpha = D(5.0)
    toe0 = ch.toe_pos[0].copy()
    knees = toe0 - geo["toe_from_knee"]
    hips_j = knees + dims.thigh_m * np.array([0.0, np.cos(alpha), np.sin(alpha)])
    goal = np.mean([_hips_for_hip_joint(dims, i, hips_j[i], 0.0) for i in range(2)], axis=0)
    start = ch.hips_pos[0].copy()
    wp = there_and_back(t, T, lambda x_: ramp(x_, 0.0, 0.75 * td))
    wz = there_and_back(t, T, lambda x_: ramp(x_, 0.1 * td, td))
    wy = there_and_back(t, T, lambda x_: ramp(x_, 0.0, td))
    for i in range(2):
        ch.foot_pitch[:, i] = geo["foot_pitch"] * wp
    _move_hips(ch, start, goal, wz, wy)
    ch.pelvis_pitch = D(15.0) * there_and_back(t, T, lambda x_: bump(x_, 0.0, td))
    ch.spine_pitch = D(10.0) * there_and_back(t, T, lambda x_: bump(x_, 0.0, td))
    held = there_and_back(t, T, lambda x_: ramp(x_, td, td + 0.5))
    g = ctx.subject.gesture_scale
    ch.head_pitch += (
        D(20.0) * held * (0.5 + 0.5 * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2))
    )
    ch.head_yaw += D(20.0) * g * held * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2)
    for i in range(2):
        sgn = SIDE_SIGN[i]
        thigh_top = 0.5 * (hips_j[i] + knees[i]) + np.array([sgn * 0.02 * s, 0.0, 0.1 * s])
        ch.hand_world[:, i] = thigh_top + np.array([0.0, 0.0, 0.05 * s])
        ch.hand_world_w[:, i] = 0.85 * held
        _blend_pole(ch, i, np.array([sgn * 0.6, -0.3, -1.0]), held)
    return ActionResult(ch, params={})
