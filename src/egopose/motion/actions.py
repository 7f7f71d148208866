"""The actions: each writes the pose channels of one segment in its anchor's frame.

Design: an action is a pure function ``(ctx, n, params) -> ActionResult``. It works in the frame
of its *anchor* (where the segment starts: origin on the floor between the feet, facing +z) and
starts and ends in the neutral stance (:meth:`Channels.neutral`) with zero velocity, so segments
chain without jumps; everything in between is written with quintic ramps, bumps, arcs and
keyframes (:mod:`egopose.motion.curves`). Walking and running move the anchor; the others return
to it. Randomness comes only from ``ctx.rng``; ``params`` overrides any drawn value.

Lengths scale with the subject's height (``s = H / 1.7``); angle channels are radians. Frames and
axes: docs/conventions.md (+y up, the wearer faces +z, +x is their left).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import brentq

from egopose.geometry import rot_x, rot_y
from egopose.motion.curves import bump, keyframes, ramp, smooth_noise, smootherstep, window
from egopose.motion.pose import SIDE_SIGN, Channels, rest_hand_targets
from egopose.motion.skeleton import BodyDims, SubjectParams

__all__ = [
    "ACTIONS",
    "ACTION_FUNCTIONS",
    "DURATION_RANGE_S",
    "ActionContext",
    "ActionResult",
    "kneel_leg_geometry",
    "step_frequency_hz",
]

D = np.deg2rad

DURATION_RANGE_S: dict[str, tuple[float, float]] = {
    "idle": (1.5, 4.0),
    "walk": (5.0, 10.0),
    "run": (4.5, 8.0),
    "sit": (5.0, 8.0),
    "squat": (4.0, 6.0),
    "kneel_one": (5.5, 8.0),
    "kneel_both": (5.5, 8.0),
    "pick_up": (3.5, 5.0),
    "reach": (2.5, 4.0),
    "wave": (3.0, 4.5),
    "point": (2.5, 4.0),
    "look_around": (3.5, 5.5),
    "look_up": (2.5, 3.5),
    "look_down": (2.5, 3.5),
}
"""Duration range of each action when a sequence draws it (seconds)."""

ACTIONS: tuple[str, ...] = tuple(DURATION_RANGE_S)

KNEE_ON_FLOOR_M = 0.018
"""Height of a kneeling knee joint above the floor at 1.7 m (scaled with height)."""


@dataclass(frozen=True)
class ActionContext:
    """What every action needs: the body, the style, the frame rate and a random stream."""

    dims: BodyDims
    subject: SubjectParams
    fps: float
    rng: np.random.Generator


@dataclass
class ActionResult:
    """One segment's channels (anchor frame), where the anchor moves to, and its provenance.

    Attributes:
        channels: the segment's channels in the anchor frame.
        end: ``(x_m, z_m, yaw)`` of the next anchor in this anchor's frame.
        params: the parameters used (drawn or given), JSON-ready.
        props: scene objects the motion implies (a chair), anchor frame.
        steady: ``(first, last)`` frame of steady locomotion, if any.
    """

    channels: Channels
    end: tuple[float, float, float] = (0.0, 0.0, 0.0)
    params: dict[str, Any] = field(default_factory=dict)
    props: list[dict[str, Any]] = field(default_factory=list)
    steady: tuple[int, int] | None = None


def _get(params: Mapping[str, Any], key: str, default: Callable[[], Any]) -> Any:
    return params[key] if key in params else default()


def _time(ctx: ActionContext, n: int) -> tuple[np.ndarray, float]:
    t = np.arange(n) / ctx.fps
    return t, float(t[-1]) if n > 1 else 0.0


def _fit(needed_s: float, available_s: float) -> float:
    """Factor (<= 1) that shrinks transition times to fit a segment."""
    return min(1.0, available_s / needed_s) if needed_s > 0 else 1.0


def _there_and_back(
    t: np.ndarray, T: float, profile: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """``profile(t)`` on the way in and ``profile(T - t)`` on the way out (a time mirror).

    ``profile`` must reach its final value by ``T / 2``.
    """
    tau = np.minimum(t, T - t)
    return profile(tau)


def _arc(p0: np.ndarray, c: np.ndarray, p1: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Quadratic Bezier from ``p0`` via control ``c`` to ``p1`` at parameters ``q`` ``(N,)``."""
    q = q[:, None]
    return (1 - q) ** 2 * p0 + 2 * q * (1 - q) * c + q**2 * p1


def _hips_for_hip_joint(dims: BodyDims, side: int, p_hip: np.ndarray, pitch: float) -> np.ndarray:
    """``Hips`` position that puts hip joint ``side`` at ``p_hip`` for a pelvis pitched by
    ``pitch`` (no yaw or roll)."""
    return p_hip - rot_x(pitch) @ dims.upleg_offsets_m[side]


def _blend_pole(ch: Channels, i: int, goal: np.ndarray, w: np.ndarray) -> None:
    """Move arm ``i``'s elbow pole from its rest direction towards ``goal`` with weight ``w``."""
    rest = ch.elbow_pole[0, i].copy()
    ch.elbow_pole[:, i] = rest + (goal - rest) * w[:, None]


def _stance_toe(dims: BodyDims) -> np.ndarray:
    """``(2, 3)`` balls of the feet in the neutral stance (left, right)."""
    return Channels.neutral(1, dims).toe_pos[0]


def _stance_ankle(dims: BodyDims) -> np.ndarray:
    """``(2, 3)`` ankles in the neutral stance (left, right)."""
    return _stance_toe(dims) - dims.toe_offset_m


def _look_at_angles(target_chest: np.ndarray, dims: BodyDims) -> tuple[float, float]:
    """Head yaw and pitch (chest frame) that look at a point given in the chest frame."""
    head = np.array([0.0, dims.head_rest_y_m - dims.chest_rest_y_m, 0.0])
    d = target_chest - head
    yaw = float(np.arctan2(d[0], d[2]))
    pitch = float(-np.arctan2(d[1], np.hypot(d[0], d[2])))
    return float(np.clip(yaw, -D(70), D(70))), float(np.clip(pitch, -D(55), D(55)))


# -- standing ------------------------------------------------------------------------------------


def idle(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Standing: weight shifts and sway, small glances (breathing is added sequence-wide)."""
    dims, s, g = ctx.dims, ctx.dims.scale, ctx.subject.gesture_scale
    t, T = _time(ctx, n)
    ch = Channels.neutral(n, dims)
    edge = min(0.6, T / 3)
    w = window(t, 0.0, edge, T - edge, T) if T > 0 else np.zeros(n)
    sway = _get(params, "sway_m", lambda: float(ctx.rng.uniform(0.006, 0.015)) * s * g)
    rng = ctx.rng
    ch.hips_pos[:, 0] += sway * w * smooth_noise(rng, t, f_min_hz=0.1, f_max_hz=0.35)
    ch.hips_pos[:, 2] += 0.4 * sway * w * smooth_noise(rng, t, f_min_hz=0.1, f_max_hz=0.3)
    ch.pelvis_roll += -D(2.0) * w * smooth_noise(rng, t, f_min_hz=0.1, f_max_hz=0.3)
    ch.pelvis_yaw += D(2.0) * w * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.25)
    ch.head_yaw += D(12.0) * g * w * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.3)
    ch.head_pitch += D(6.0) * g * w * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.3)
    for i in range(2):
        ch.hand_chest[:, i, 2] += 0.03 * s * w * smooth_noise(rng, t, f_min_hz=0.1, f_max_hz=0.4)
    return ActionResult(ch, params={"sway_m": sway})


# -- locomotion ----------------------------------------------------------------------------------


LIFT_PEAK = 0.35
"""Swing fraction at which the ball of the swinging foot is highest (early: knee flexes)."""
HEEL_DROP = 0.7
"""Swing fraction over which the heel comes down from its toe-off pitch."""


def _skewed_bump(s: np.ndarray, peak: float) -> np.ndarray:
    """``s^2 (1 - s)^k`` scaled to peak 1 at ``peak`` (zero value and slope at 0 and 1)."""
    k = 2.0 / peak - 2.0
    s = np.clip(s, 0.0, 1.0)
    return s**2 * (1.0 - s) ** k / (peak**2 * (1.0 - peak) ** k)


def step_frequency_hz(speed_mps: float, height_m: float, *, run: bool) -> float:
    """Steps per second for a speed: ~1.85 Hz walking at 1.3 m/s, ~2.7 Hz running at 3 m/s,
    slower for taller people (leg length)."""
    tall = (1.70 / height_m) ** 0.5
    if run:
        return 2.7 * (max(speed_mps, 0.5) / 3.0) ** 0.3 * tall
    return 1.85 * (max(speed_mps, 0.3) / 1.3) ** 0.4 * tall


def _locomotion(
    ctx: ActionContext, n: int, params: Mapping[str, Any], *, run: bool
) -> ActionResult:
    dims, subj, rng, fps = ctx.dims, ctx.subject, ctx.rng, ctx.fps
    s = dims.scale
    t, T = _time(ctx, n)
    dt = 1.0 / fps
    lo, hi = (2.4, 3.8) if run else (0.8, 1.6)
    v_target = float(_get(params, "speed_mps", lambda: rng.uniform(lo, hi) * subj.speed_scale))
    curv = float(_get(params, "curvature_per_m", lambda: rng.uniform(0.0, 0.15 if run else 0.4)))
    turn = float(params.get("turn_rad", 0.0))
    jitter = float(_get(params, "speed_jitter", lambda: 0.05))
    first = int(_get(params, "first_foot", lambda: int(rng.integers(2))))
    f_step = step_frequency_hz(v_target, dims.height_m, run=run) * subj.cadence_scale
    Ts = 1.0 / f_step
    sw_walk = 0.8 * Ts
    t_heel = (0.35 if run else 0.6) * Ts
    t_first = 0.15 + t_heel  # the first heel-off starts after the segment does
    settle = 0.4
    K = int(np.floor((T - settle - sw_walk - t_first) / Ts)) + 1
    if K < 4:
        raise ValueError(
            f"{'run' if run else 'walk'} segment of {T:.2f} s is too short for "
            f"{v_target:.2f} m/s (needs at least {t_first + 3 * Ts + sw_walk + settle:.2f} s)"
        )
    a = t_first + np.arange(K) * Ts
    t_stop = a[K - 2] + sw_walk
    t_go = t_first - 0.1
    t_acc = (3.0 if run else 2.0) * Ts
    k = _fit(2 * t_acc, t_stop - t_go)
    t_acc *= k
    env = ramp(t, t_go, t_go + t_acc) - ramp(t, t_stop - t_acc, t_stop)
    v = v_target * env * (1.0 + jitter * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2))
    steady = (int(np.ceil((t_go + t_acc) * fps)), int(np.floor((t_stop - t_acc) * fps)))

    # The path: heading from curvature (random bends plus a constant bias for `turn_rad`).
    kappa = curv * smooth_noise(rng, t, f_min_hz=0.03, f_max_hz=0.12)
    path_len = float(np.sum(v) * dt)
    if path_len > 0.5:
        kappa = kappa + turn / path_len
    kappa = np.clip(kappa, -1.0 / 1.2, 1.0 / 1.2)
    psi = np.concatenate([[0.0], np.cumsum(kappa[:-1] * v[:-1] * dt)])
    fwd = np.stack([np.sin(psi), np.cos(psi)], axis=-1)
    P = np.concatenate(
        [
            [[0.0, 0.0]],
            np.cumsum(0.5 * (fwd[:-1] * v[:-1, None] + fwd[1:] * v[1:, None]) * dt, axis=0),
        ]
    )

    def P_at(tau: float) -> tuple[np.ndarray, float]:
        return np.array([np.interp(tau, t, P[:, 0]), np.interp(tau, t, P[:, 1])]), float(
            np.interp(tau, t, psi)
        )

    # Footsteps: step k swings foot side[k] over [a_k, b_k] to the footprint under the pelvis at
    # its mid-stance time (the last two steps land side by side at the stop).
    side = (first + np.arange(K)) % 2
    v_at = np.interp(a, t, v)
    sw = np.full(K, sw_walk)
    if run:
        sw[: K - 2] = Ts * (0.8 + 0.5 * np.clip(v_at[: K - 2] / v_target, 0.0, 1.0))
    b = a + sw
    w_stand = float(dims.upleg_offsets_m[0, 0])
    w_walk = subj.step_width_m * (0.8 if run else 1.0)
    toe_z = float(dims.toe_offset_m[2])
    stance0 = _stance_toe(dims)
    mid_frac = 0.45 if run else 0.4  # the pelvis passes over the ankle at this stance fraction
    prints: list[list[tuple[np.ndarray, float]]] = [[(stance0[i], 0.0)] for i in range(2)]
    swings: list[list[tuple[float, float]]] = [[], []]
    for k_ in range(K):
        nxt = a[k_ + 2] if k_ + 2 < K else np.inf
        tau = min(b[k_] + mid_frac * (nxt - b[k_]), t_stop)
        c, h = P_at(tau)
        lam = float(np.clip(np.interp(tau, t, v) / v_target, 0.0, 1.0))
        lat = SIDE_SIGN[side[k_]] * (w_stand + (w_walk - w_stand) * lam)
        R = rot_y(h)
        toe = np.array([c[0], dims.toe_base_y_m, c[1]]) + R @ np.array([lat, 0.0, toe_z])
        prints[side[k_]].append((toe, h))
        swings[side[k_]].append((a[k_], b[k_]))

    stride_nom = 2.0 * v_target / f_step
    p_off_nom = D(50.0 if run else 45.0)
    p_land = D(8.0)
    lift_nom = (0.16 if run else 0.055) * s
    ch = Channels.neutral(n, dims)
    for i in range(2):
        fp, sws = prints[i], swings[i]
        toe = np.tile(fp[0][0], (n, 1))
        yaw = np.zeros(n)
        pitch = np.zeros(n)
        contact = np.ones(n, dtype=bool)
        for j, (ta, tb) in enumerate(sws):
            (p0, h0), (p1, h1) = fp[j], fp[j + 1]
            dist = float(np.linalg.norm((p1 - p0)[[0, 2]]))
            rel = float(np.clip(dist / stride_nom, 0.0, 1.0))
            p_off = p_off_nom * rel
            lift = lift_nom * max(rel, 0.4)
            pre = (t >= (sws[j - 1][1] if j else -np.inf)) & (t < ta)
            pitch[pre] = p_off * ramp(t[pre], ta - t_heel, ta)
            m = (t >= ta) & (t < tb)
            sn = (t[m] - ta) / (tb - ta)
            q = smootherstep(sn)
            toe[m] = p0 + (p1 - p0) * q[:, None]
            toe[m, 1] += lift * _skewed_bump(sn, LIFT_PEAK)
            yaw[m] = h0 + (h1 - h0) * q
            pitch[m] = p_off * (1.0 - smootherstep(sn / HEEL_DROP)) - p_land * rel * bump(
                sn, 0.4, 1.0
            )
            contact[m] = False
            after = t >= tb
            toe[after] = p1
            yaw[after] = h1
            pitch[after] = 0.0
        ch.toe_pos[:, i], ch.foot_yaw[:, i], ch.foot_pitch[:, i], ch.contact[:, i] = (
            toe,
            yaw,
            pitch,
            contact,
        )

    # Pelvis: over the path, swaying towards the single-support foot, leaning with speed.
    fade = 1.0 - ramp(t, b[-1], min(T, b[-1] + settle - 0.05))
    single = ch.contact[:, 0].astype(float) - ch.contact[:, 1].astype(float)
    sway = (
        gaussian_filter1d(single, sigma=0.12 * fps, mode="nearest") * (0.008 if run else 0.022) * s
    )
    sway *= fade * ramp(t, 0.0, t_first)
    R_path = rot_y(psi)
    lateral = np.einsum("nij,j->ni", R_path, np.array([1.0, 0.0, 0.0])) * sway[:, None]
    ch.hips_pos[:, 0] = P[:, 0] + lateral[:, 0]
    ch.hips_pos[:, 2] = P[:, 1] + lateral[:, 2]
    y0 = ch.hips_pos[0, 1]
    drop = (0.05 if run else 0.012) * s
    ch.hips_pos[:, 1] = y0 - drop * env
    if run:
        stance = ch.contact.any(axis=1).astype(float)
        ch.hips_pos[:, 1] -= 0.03 * s * env * gaussian_filter1d(stance - stance.mean(), 0.05 * fps)
    ch.heading = psi
    lean = D(subj.lean_deg + (6.0 if run else 0.0))
    ch.pelvis_pitch = lean * env
    ch.spine_pitch = D(2.0) * env
    fwd3 = np.stack([np.sin(psi), np.zeros(n), np.cos(psi)], axis=-1)
    rel = np.stack(
        [np.sum((ch.toe_pos[:, i] - ch.hips_pos) * fwd3, axis=-1) - toe_z for i in range(2)], axis=1
    )
    step_nom = 0.5 * stride_nom
    ch.pelvis_yaw = -D(5.0) * np.clip((rel[:, 0] - rel[:, 1]) / (2 * step_nom), -1.5, 1.5) * fade
    ch.spine_yaw = -1.4 * ch.pelvis_yaw
    ch.pelvis_roll = -D(2.0) * sway / (0.022 * s)
    hands, _ = rest_hand_targets(dims)
    swing = subj.arm_swing * (0.18 if run else 0.25) * (rel[:, 1] - rel[:, 0]) / (2 * step_nom) * s
    if run:
        bent = hands.copy()
        bent[:, 1] = dims.shoulders_chest_m[:, 1] - 0.8 * dims.upper_arm_m
        bent[:, 2] = 0.75 * dims.forearm_m
        ch.hand_chest = hands + (bent - hands)[None] * ramp(env, 0.0, 0.6)[:, None, None]
    for i in range(2):
        z = swing * (1 if i == 0 else -1) * np.abs(fade)
        ch.hand_chest[:, i, 2] += z
        ch.hand_chest[:, i, 1] += 0.5 * z**2 / dims.arm_m
    look = D(float(_get(params, "look_yaw_deg", lambda: rng.uniform(5, 25)))) * subj.gesture_scale
    wl = window(t, 0.0, 1.0, T - 1.0, T)
    ch.head_yaw += look * wl * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2)
    ch.head_pitch += D(8.0 if not run else 4.0) * env
    end_c, end_h = P_at(T)
    return ActionResult(
        ch,
        end=(float(end_c[0]), float(end_c[1]), float(end_h)),
        params={
            "speed_mps": v_target,
            "curvature_per_m": curv,
            "turn_rad": turn,
            "speed_jitter": jitter,
            "step_frequency_hz": f_step,
            "steps": K,
            "first_foot": first,
        },
        steady=steady,
    )


def walk(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Start, walk along a bending path at ``speed_mps`` (0.8-1.6 m/s x style), stop."""
    return _locomotion(ctx, n, params, run=False)


def run(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Start, run (2.4-3.8 m/s x style, flight phases), stop."""
    return _locomotion(ctx, n, params, run=True)


# -- lowering the pelvis -------------------------------------------------------------------------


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
    t, T = _time(ctx, n)
    ch = Channels.neutral(n, ctx.dims)
    td = min(t_down, 0.45 * T)
    start = ch.hips_pos[0].copy()
    wz = _there_and_back(t, T, lambda x: ramp(x, 0.0, (1.0 - z_lead) * td))
    wy = _there_and_back(t, T, lambda x: ramp(x, z_lead * td, td))
    ch.hips_pos[:, 0] = start[0] + (hips_goal[0] - start[0]) * wz
    ch.hips_pos[:, 2] = start[2] + (hips_goal[2] - start[2]) * wz
    ch.hips_pos[:, 1] = start[1] + (hips_goal[1] - start[1]) * wy
    hold = _there_and_back(t, T, lambda x: ramp(x, 0.0, td))
    lean = _there_and_back(t, T, lambda x: bump(x, 0.0, td))
    ch.pelvis_pitch = pitch_goal * hold + 0.5 * lean_extra * lean
    ch.spine_pitch = spine_goal * hold + 0.5 * lean_extra * lean
    return ch, t, T, td


def sit(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Sit down onto a chair behind, stay seated (hands on the thighs, glancing), stand up.

    The seated ``Hips`` height is ``pelvis_height_m`` (0.44-0.49 m x H/1.7); the feet stay planted.
    """
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    h = float(_get(params, "pelvis_height_m", lambda: rng.uniform(0.44, 0.49) * s))
    shin = D(float(_get(params, "shin_angle_deg", lambda: rng.uniform(0.0, 12.0))))
    pitch, spine = D(-4.0), D(float(rng.uniform(4.0, 14.0)))
    A = _stance_ankle(dims)[0]
    knee = A + dims.shank_m * np.array([0.0, np.cos(shin), np.sin(shin)])
    hip_y = h + (rot_x(pitch) @ dims.upleg_offsets_m[0])[1]
    dy = float(np.clip(knee[1] - hip_y, -0.9 * dims.thigh_m, 0.9 * dims.thigh_m))
    hip = np.array([A[0], hip_y, knee[2] - np.sqrt(dims.thigh_m**2 - dy**2)])
    goal = _hips_for_hip_joint(dims, 0, hip, pitch)
    goal[0] = 0.0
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
    seated = _there_and_back(t, T, lambda x: ramp(x, 0.8 * td, td + 0.4))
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
    h = float(_get(params, "pelvis_height_m", lambda: rng.uniform(0.37, 0.43) * s))
    shin = D(float(_get(params, "shin_angle_deg", lambda: rng.uniform(30.0, 36.0))))
    pitch, spine = D(8.0), D(float(rng.uniform(20.0, 30.0)))
    A = _stance_ankle(dims)[0]
    knee = A + dims.shank_m * np.array([0.0, np.cos(shin), np.sin(shin)])
    hip_y = h + (rot_x(pitch) @ dims.upleg_offsets_m[0])[1]
    dy = float(np.clip(knee[1] - hip_y, -0.9 * dims.thigh_m, 0.9 * dims.thigh_m))
    hip = np.array([A[0], knee[1] - dy, knee[2] - np.sqrt(dims.thigh_m**2 - dy**2)])
    goal = _hips_for_hip_joint(dims, 0, hip, pitch)
    goal[0] = 0.0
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
    low = _there_and_back(t, T, lambda x: ramp(x, 0.2 * td, td))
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
    hands_sel = str(_get(params, "hands", lambda: ["left", "right", "both"][int(rng.integers(3))]))
    drop = float(_get(params, "drop_m", lambda: rng.uniform(0.22, 0.32) * s))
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
    reach = _there_and_back(t, T, lambda x: ramp(x, 0.35 * td, td))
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
    k = int(_get(params, "knee", lambda: int(rng.integers(2))))  # 0: left knee down
    geo = kneel_leg_geometry(dims)
    t, T = _time(ctx, n)
    tempo = ctx.subject.tempo
    t_step, t_low = 0.8 * tempo, 1.3 * tempo
    f = _fit(t_step + t_low, 0.42 * T)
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
    w_step = _there_and_back(t, T, lambda x_: ramp(x_, 0.0, t_step))
    lift = _there_and_back(t, T, lambda x_: bump(x_, 0.0, t_step))
    ch.toe_pos[:, k] = toe0 + (toe_goal - toe0) * w_step[:, None]
    ch.toe_pos[:, k, 1] += 0.06 * s * lift
    p_step = D(35.0)
    ch.foot_pitch[:, k] = _there_and_back(
        t,
        T,
        lambda x_: (
            p_step * ramp(x_, 0.2 * t_step, t_step)
            + (geo["foot_pitch"] - p_step) * ramp(x_, t_step, t_step + 0.8 * t_low)
        ),
    )
    ch.contact[:, k] = _there_and_back(t, T, lambda x_: (x_ <= 0.0) | (x_ >= t_step)).astype(bool)
    wz = _there_and_back(t, T, lambda x_: ramp(x_, 0.1 * t_step, t_step + 0.6 * t_low))
    wy = _there_and_back(t, T, lambda x_: ramp(x_, 0.5 * t_step, t_step + t_low))
    ch.hips_pos[:, 0] = start[0] + (goal[0] - start[0]) * wz
    ch.hips_pos[:, 2] = start[2] + (goal[2] - start[2]) * wz
    ch.hips_pos[:, 1] = start[1] + (goal[1] - start[1]) * wy
    down = _there_and_back(t, T, lambda x_: ramp(x_, 0.5 * t_step, t_step + t_low))
    ch.pelvis_pitch = pitch * down + D(12.0) * _there_and_back(
        t, T, lambda x_: bump(x_, 0.3 * t_step, t_step + t_low)
    )
    ch.spine_pitch = D(6.0) * down
    g = ctx.subject.gesture_scale
    held = _there_and_back(t, T, lambda x_: ramp(x_, t_step + t_low, t_step + t_low + 0.5))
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
    t, T = _time(ctx, n)
    td = 1.8 * ctx.subject.tempo
    td *= _fit(td, 0.42 * T)
    ch = Channels.neutral(n, dims)
    alpha = D(5.0)
    toe0 = ch.toe_pos[0].copy()
    knees = toe0 - geo["toe_from_knee"]
    hips_j = knees + dims.thigh_m * np.array([0.0, np.cos(alpha), np.sin(alpha)])
    goal = np.mean([_hips_for_hip_joint(dims, i, hips_j[i], 0.0) for i in range(2)], axis=0)
    start = ch.hips_pos[0].copy()
    wp = _there_and_back(t, T, lambda x_: ramp(x_, 0.0, 0.75 * td))
    wz = _there_and_back(t, T, lambda x_: ramp(x_, 0.1 * td, td))
    wy = _there_and_back(t, T, lambda x_: ramp(x_, 0.0, td))
    for i in range(2):
        ch.foot_pitch[:, i] = geo["foot_pitch"] * wp
    ch.hips_pos[:, 0] = start[0] + (goal[0] - start[0]) * wz
    ch.hips_pos[:, 2] = start[2] + (goal[2] - start[2]) * wz
    ch.hips_pos[:, 1] = start[1] + (goal[1] - start[1]) * wy
    ch.pelvis_pitch = D(15.0) * _there_and_back(t, T, lambda x_: bump(x_, 0.0, td))
    ch.spine_pitch = D(10.0) * _there_and_back(t, T, lambda x_: bump(x_, 0.0, td))
    held = _there_and_back(t, T, lambda x_: ramp(x_, td, td + 0.5))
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


# -- arm gestures --------------------------------------------------------------------------------


def _side(ctx: ActionContext, params: Mapping[str, Any]) -> int:
    v = _get(params, "side", lambda: ["left", "right"][int(ctx.rng.integers(2))])
    if v not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {v!r}")
    return 0 if v == "left" else 1


def _gesture(
    ctx: ActionContext,
    n: int,
    i: int,
    goal: np.ndarray,
    control: np.ndarray,
    pole_goal: np.ndarray,
    t_move: float,
) -> tuple[Channels, np.ndarray, np.ndarray, float]:
    """Arm ``i`` moves along an arc from rest to ``goal`` (chest frame), holds, returns."""
    t, T = _time(ctx, n)
    ch = Channels.neutral(n, ctx.dims)
    tm = min(t_move, 0.4 * T)
    q = _there_and_back(t, T, lambda x_: ramp(x_, 0.0, tm))
    rest = ch.hand_chest[0, i].copy()
    ch.hand_chest[:, i] = _arc(rest, control, goal, q)
    pole0 = ch.elbow_pole[0, i]
    ch.elbow_pole[:, i] = pole0 + (pole_goal - pole0) * q[:, None]
    held = _there_and_back(t, T, lambda x_: ramp(x_, 0.6 * tm, tm))
    ch.clavicle_elev[:, i] = D(6.0) * held
    return ch, t, held, T


def reach(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Reach one hand to a point in front of the chest or face (the head follows it)."""
    dims, rng, s, g = ctx.dims, ctx.rng, ctx.dims.scale, ctx.subject.gesture_scale
    i = _side(ctx, params)
    sgn = SIDE_SIGN[i]
    sh = dims.shoulders_chest_m[i]
    rel = np.array(
        _get(
            params,
            "target_rel_m",
            lambda: [
                float(sgn * rng.uniform(-0.2, 0.1) * s),
                float(rng.uniform(-0.15, 0.25) * s),
                float(rng.uniform(0.3, 0.5) * s),
            ],
        ),
        dtype=np.float64,
    )
    dist = np.linalg.norm(rel)
    if dist > 0.92 * dims.arm_m:
        rel *= 0.92 * dims.arm_m / dist
    goal = sh + rel
    control = sh + np.array([sgn * 0.12 * s, -0.35 * s, 0.3 * s])
    ch, t, held, _ = _gesture(
        ctx, n, i, goal, control, np.array([sgn * 0.6, -1.0, -0.1]), 0.8 * ctx.subject.tempo
    )
    drift = (
        0.03
        * s
        * g
        * held[:, None]
        * np.stack([smooth_noise(rng, t, f_min_hz=0.2, f_max_hz=0.6) for _ in range(3)], axis=-1)
    )
    ch.hand_chest[:, i] += drift
    yaw, pitch = _look_at_angles(goal, dims)
    ch.head_yaw += 0.8 * yaw * held
    ch.head_pitch += 0.8 * pitch * held
    ch.wrist_flex[:, i] += D(-15.0) * held
    return ActionResult(
        ch, params={"side": "left" if i == 0 else "right", "target_rel_m": rel.tolist()}
    )


def wave(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Raise one hand beside the head and wave it side to side (2-3 Hz)."""
    dims, rng, s, g = ctx.dims, ctx.rng, ctx.dims.scale, ctx.subject.gesture_scale
    i = _side(ctx, params)
    sgn = SIDE_SIGN[i]
    sh = dims.shoulders_chest_m[i]
    freq = float(_get(params, "frequency_hz", lambda: rng.uniform(1.8, 2.8)))
    goal = sh + np.array([sgn * 0.1 * s, 0.28 * s, 0.22 * s])
    control = sh + np.array([sgn * 0.4 * s, -0.15 * s, 0.15 * s])
    ch, t, held, T = _gesture(
        ctx, n, i, goal, control, np.array([sgn * 0.8, -1.0, 0.1]), 0.8 * ctx.subject.tempo
    )
    amp = 0.08 * s * g
    osc = np.sin(2 * np.pi * freq * t) * _there_and_back(t, T, lambda x_: ramp(x_, 0.5, 1.0))
    ch.hand_chest[:, i, 0] += amp * osc * held
    ch.wrist_flex[:, i] += D(10.0) * osc * held
    ch.head_yaw += D(8.0) * sgn * held
    return ActionResult(ch, params={"side": "left" if i == 0 else "right", "frequency_hz": freq})


def point(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Point with one straight arm towards a direction; the head looks that way."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    i = _side(ctx, params)
    sgn = SIDE_SIGN[i]
    yaw = D(float(_get(params, "yaw_deg", lambda: sgn * rng.uniform(-10.0, 55.0))))
    pitch = D(float(_get(params, "pitch_deg", lambda: rng.uniform(-20.0, 25.0))))
    d = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
    sh = dims.shoulders_chest_m[i]
    goal = sh + 0.96 * dims.arm_m * d
    control = sh + np.array([sgn * 0.15 * s, -0.3 * s, 0.35 * s])
    ch, t, held, _ = _gesture(
        ctx, n, i, goal, control, np.array([sgn * 0.3, -1.0, -0.2]), 0.7 * ctx.subject.tempo
    )
    far = sh + 3.0 * d
    hy, hp = _look_at_angles(far, dims)
    ch.head_yaw += 0.9 * hy * held
    ch.head_pitch += 0.9 * hp * held
    ch.spine_yaw += 0.15 * yaw * held
    return ActionResult(
        ch,
        params={
            "side": "left" if i == 0 else "right",
            "yaw_deg": float(np.rad2deg(yaw)),
            "pitch_deg": float(np.rad2deg(pitch)),
        },
    )


# -- looking -------------------------------------------------------------------------------------


def _gaze(ctx: ActionContext, n: int, yaws: np.ndarray, pitches: np.ndarray) -> Channels:
    """Head through a list of gaze keys (evenly spread, each held briefly), then forward."""
    t, T = _time(ctx, n)
    ch = Channels.neutral(n, ctx.dims)
    k = len(yaws)
    move = min(0.7 * ctx.subject.tempo, T / (2 * k + 2))
    times, yv, pv = [0.0], [0.0], [0.0]
    slot = (T - move) / k
    for j in range(k):
        t0 = j * slot + move
        times += [t0, min(t0 + slot - move, T - move - 1e-3) if j == k - 1 else t0 + slot - move]
        yv += [yaws[j]] * 2
        pv += [pitches[j]] * 2
    times.append(T)
    yv.append(0.0)
    pv.append(0.0)
    times_a = np.maximum.accumulate(np.asarray(times))
    keep = np.concatenate([[True], np.diff(times_a) > 1e-6])
    ch.head_yaw = keyframes(t, times_a[keep], np.asarray(yv)[keep])
    ch.head_pitch = keyframes(t, times_a[keep], np.asarray(pv)[keep])
    ch.spine_yaw = 0.2 * ch.head_yaw
    return ch


def look_around(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Look left and right (up to 72 deg of head yaw, the chest helps a little), up and down."""
    rng, g = ctx.rng, ctx.subject.gesture_scale
    k = int(_get(params, "glances", lambda: int(rng.integers(2, 5))))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    yaws = np.array(
        [sign * (-1) ** j * rng.uniform(35.0, min(72.0, 55.0 * g + 15.0)) for j in range(k)]
    )
    pitches = rng.uniform(-25.0, 25.0, size=k)
    ch = _gaze(ctx, n, D(yaws), D(pitches))
    return ActionResult(ch, params={"yaw_deg": yaws.tolist(), "pitch_deg": pitches.tolist()})


def look_up(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Look up (head pitch -45 to -62 deg, the back extends a little) and back."""
    rng = ctx.rng
    p = float(_get(params, "pitch_deg", lambda: -rng.uniform(45.0, 62.0)))
    y = float(rng.uniform(-20.0, 20.0))
    ch = _gaze(ctx, n, D(np.array([y])), D(np.array([p])))
    ch.spine_pitch = D(-8.0) * ch.head_pitch / D(p)
    return ActionResult(ch, params={"pitch_deg": p, "yaw_deg": y})


def look_down(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Look down at the floor or the body (head pitch 45 to 62 deg) and back."""
    rng = ctx.rng
    p = float(_get(params, "pitch_deg", lambda: rng.uniform(45.0, 62.0)))
    y = float(rng.uniform(-20.0, 20.0))
    ch = _gaze(ctx, n, D(np.array([y])), D(np.array([p])))
    ch.spine_pitch = D(10.0) * ch.head_pitch / D(p)
    return ActionResult(ch, params={"pitch_deg": p, "yaw_deg": y})


ACTION_FUNCTIONS: dict[str, Callable[[ActionContext, int, Mapping[str, Any]], ActionResult]] = {
    "idle": idle,
    "walk": walk,
    "run": run,
    "sit": sit,
    "squat": squat,
    "kneel_one": kneel_one,
    "kneel_both": kneel_both,
    "pick_up": pick_up,
    "reach": reach,
    "wave": wave,
    "point": point,
    "look_around": look_around,
    "look_up": look_up,
    "look_down": look_down,
}
"""The action generators by name (same keys and order as :data:`DURATION_RANGE_S`)."""
