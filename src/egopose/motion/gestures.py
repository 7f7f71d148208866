"""Arm gestures: reaching, waving and pointing with one hand, looking where the hand goes.

Frames and axes: docs/conventions.md (the hand targets are in the chest frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from egopose.motion.action_base import (
    ActionContext,
    ActionResult,
    D,
    param,
    segment_time,
    there_and_back,
)
from egopose.motion.curves import ramp, smooth_noise
from egopose.motion.pose import SIDE_SIGN, Channels
from egopose.motion.skeleton import BodyDims

__all__ = ["point", "reach", "wave"]


def _arc(p0: np.ndarray, c: np.ndarray, p1: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Quadratic Bezier from ``p0`` via control ``c`` to ``p1`` at parameters ``q`` ``(N,)``."""
    q = q[:, None]
    return (1 - q) ** 2 * p0 + 2 * q * (1 - q) * c + q**2 * p1


def _look_at_angles(target_chest: np.ndarray, dims: BodyDims) -> tuple[float, float]:
    """Head yaw and pitch (chest frame) that look at a point given in the chest frame."""
    head = np.array([0.0, dims.head_rest_y_m - dims.chest_rest_y_m, 0.0])
    d = target_chest - head
    yaw = float(np.arctan2(d[0], d[2]))
    pitch = float(-np.arctan2(d[1], np.hypot(d[0], d[2])))
    return float(np.clip(yaw, -D(70), D(70))), float(np.clip(pitch, -D(55), D(55)))


def _side(ctx: ActionContext, params: Mapping[str, Any]) -> int:
    v = param(params, "side", lambda: ["left", "right"][int(ctx.rng.integers(2))])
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
    t, T = segment_time(ctx, n)
    ch = Channels.neutral(n, ctx.dims)
    tm = min(t_move, 0.4 * T)
    q = there_and_back(t, T, lambda x_: ramp(x_, 0.0, tm))
    rest = ch.hand_chest[0, i].copy()
    ch.hand_chest[:, i] = _arc(rest, control, goal, q)
    pole0 = ch.elbow_pole[0, i]
    ch.elbow_pole[:, i] = pole0 + (pole_goal - pole0) * q[:, None]
    held = there_and_back(t, T, lambda x_: ramp(x_, 0.6 * tm, tm))
    ch.clavicle_elev[:, i] = D(6.0) * held
    return ch, t, held, T


def reach(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Reach one hand to a point in front of the chest or face (the head follows it)."""
    dims, rng, s, g = ctx.dims, ctx.rng, ctx.dims.scale, ctx.subject.gesture_scale
    i = _side(ctx, params)
    sgn = SIDE_SIGN[i]
    sh = dims.shoulders_chest_m[i]
    rel = np.array(
        param(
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
    freq = float(param(params, "frequency_hz", lambda: rng.uniform(1.8, 2.8)))
    goal = sh + np.array([sgn * 0.1 * s, 0.28 * s, 0.22 * s])
    control = sh + np.array([sgn * 0.4 * s, -0.15 * s, 0.15 * s])
    ch, t, held, T = _gesture(
        ctx, n, i, goal, control, np.array([sgn * 0.8, -1.0, 0.1]), 0.8 * ctx.subject.tempo
    )
    amp = 0.08 * s * g
    osc = np.sin(2 * np.pi * freq * t) * there_and_back(t, T, lambda x_: ramp(x_, 0.5, 1.0))
    ch.hand_chest[:, i, 0] += amp * osc * held
    ch.wrist_flex[:, i] += D(10.0) * osc * held
    ch.head_yaw += D(8.0) * sgn * held
    return ActionResult(ch, params={"side": "left" if i == 0 else "right", "frequency_hz": freq})


def point(ctx: ActionContext, n: int, params: Mapping[str, Any]) -> ActionResult:
    """Point with one straight arm towards a direction; the head looks that way."""
    dims, rng, s = ctx.dims, ctx.rng, ctx.dims.scale
    i = _side(ctx, params)
    sgn = SIDE_SIGN[i]
    yaw = D(float(param(params, "yaw_deg", lambda: sgn * rng.uniform(-10.0, 55.0))))
    pitch = D(float(param(params, "pitch_deg", lambda: rng.uniform(-20.0, 25.0))))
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
