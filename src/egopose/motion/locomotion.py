"""Locomotion: walking and running, which move the anchor.

The step frequency follows the speed and the subject's leg length (:func:`step_frequency_hz`);
the swinging foot's ball peaks at :data:`LIFT_PEAK` of the swing and the heel comes down over
:data:`HEEL_DROP`. Lengths scale with the subject's height; frames and axes: docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d

from egopose.geometry import rot_y
from egopose.motion.action_base import (
    ActionContext,
    ActionResult,
    D,
    fit_factor,
    param,
    segment_time,
    stance_toe,
)
from egopose.motion.curves import bump, ramp, smooth_noise, smootherstep, window
from egopose.motion.pose import SIDE_SIGN, Channels, rest_hand_targets
from egopose.skeleton.height import REFERENCE_HEIGHT_M

__all__ = ["HEEL_DROP", "LIFT_PEAK", "run", "step_frequency_hz", "walk"]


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
    tall = (REFERENCE_HEIGHT_M / height_m) ** 0.5
    if run:
        return 2.7 * (max(speed_mps, 0.5) / 3.0) ** 0.3 * tall
    return 1.85 * (max(speed_mps, 0.3) / 1.3) ** 0.4 * tall


def _locomotion(
    ctx: ActionContext, n: int, params: Mapping[str, Any], *, run: bool
) -> ActionResult:
    dims, subj, rng, fps = ctx.dims, ctx.subject, ctx.rng, ctx.fps
    s = dims.scale
    t, T = segment_time(ctx, n)
    dt = 1.0 / fps
    lo, hi = (2.4, 3.8) if run else (0.8, 1.6)
    v_target = float(param(params, "speed_mps", lambda: rng.uniform(lo, hi) * subj.speed_scale))
    curv = float(param(params, "curvature_per_m", lambda: rng.uniform(0.0, 0.15 if run else 0.4)))
    turn = float(params.get("turn_rad", 0.0))
    jitter = float(param(params, "speed_jitter", lambda: 0.05))
    first = int(param(params, "first_foot", lambda: int(rng.integers(2))))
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
    k = fit_factor(2 * t_acc, t_stop - t_go)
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
    stance0 = stance_toe(dims)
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
            stride_frac = float(np.clip(dist / stride_nom, 0.0, 1.0))
            p_off = p_off_nom * stride_frac
            lift = lift_nom * max(stride_frac, 0.4)
            pre = (t >= (sws[j - 1][1] if j else -np.inf)) & (t < ta)
            pitch[pre] = p_off * ramp(t[pre], ta - t_heel, ta)
            m = (t >= ta) & (t < tb)
            sn = (t[m] - ta) / (tb - ta)
            q = smootherstep(sn)
            toe[m] = p0 + (p1 - p0) * q[:, None]
            toe[m, 1] += lift * _skewed_bump(sn, LIFT_PEAK)
            yaw[m] = h0 + (h1 - h0) * q
            pitch[m] = p_off * (1.0 - smootherstep(sn / HEEL_DROP)) - p_land * stride_frac * bump(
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
    look = D(float(param(params, "look_yaw_deg", lambda: rng.uniform(5, 25)))) * subj.gesture_scale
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
