"""Standing in place: idle sway and weight shifts, and looking around, up and down.

Each action starts and ends in the neutral stance (:meth:`Channels.neutral`) at its anchor, with
zero velocity (:mod:`egopose.motion.action_base`). Angles in radians; frames and axes:
docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from egopose.motion.action_base import ActionContext, ActionResult, D, param, segment_time
from egopose.motion.curves import keyframes, smooth_noise, window
from egopose.motion.pose import Channels

__all__ = ["idle", "look_around", "look_down", "look_up"]


def idle(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Standing: weight shifts and sway, small glances (breathing is added sequence-wide)."""
    dims, s, g = ctx.dims, ctx.dims.scale, ctx.subject.gesture_scale
    t, T = segment_time(ctx, n)
    ch = Channels.neutral(n, dims)
    edge = min(0.6, T / 3)
    w = window(t, 0.0, edge, T - edge, T) if T > 0 else np.zeros(n)
    sway = param(params, "sway_m", lambda: float(ctx.rng.uniform(0.006, 0.015)) * s * g)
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


def _gaze(ctx: ActionContext, n: int, yaws: np.ndarray, pitches: np.ndarray) -> Channels:
    """Head through a list of gaze keys (evenly spread, each held briefly), then forward."""
    t, T = segment_time(ctx, n)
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
    k = int(param(params, "glances", lambda: int(rng.integers(2, 5))))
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
    p = float(param(params, "pitch_deg", lambda: -rng.uniform(45.0, 62.0)))
    y = float(rng.uniform(-20.0, 20.0))
    ch = _gaze(ctx, n, D(np.array([y])), D(np.array([p])))
    ch.spine_pitch = D(-8.0) * ch.head_pitch / D(p)
    return ActionResult(ch, params={"pitch_deg": p, "yaw_deg": y})


def look_down(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Look down at the floor or the body (head pitch 45 to 62 deg) and back."""
    rng = ctx.rng
    p = float(param(params, "pitch_deg", lambda: rng.uniform(45.0, 62.0)))
    y = float(rng.uniform(-20.0, 20.0))
    ch = _gaze(ctx, n, D(np.array([y])), D(np.array([p])))
    ch.spine_pitch = D(10.0) * ch.head_pitch / D(p)
    return ActionResult(ch, params={"pitch_deg": p, "yaw_deg": y})
