"""Procedural full-body motion: the embedded default data source (no mocap files needed).

Design (docs/procedural_motion.md): a seeded subject (:mod:`egopose.motion.skeleton`) performs a
script of actions (:mod:`egopose.motion.actions`). Each action writes pose *channels* for its
segment in the frame of an anchor (where it starts) and starts and ends in the neutral stance
with zero velocity, so segments chain smoothly; walking and running move the anchor (a room
keeper steers walks back towards the origin beyond 2.5 m). Sequence-wide breathing and small head
movements are added on top, then :func:`egopose.motion.pose.assemble` solves arms and legs by
analytic IK with feet planted and writes a :class:`~egopose.skeleton.types.Motion`:
``local_rotations`` ``(N, J, 3, 3)`` (``R_parent_joint``), ``local_translations_m`` (the constant
offsets, the root's world position), at the subject's own height (1.5-1.95 m, not normalised).

``meta`` holds ``seed``, ``subject`` (proportions and style), ``actions`` (a label per frame),
``segments`` (name, frames, parameters), ``contacts`` (per foot, per frame: in stance),
``props`` (chairs, world frame) and ``height_m``. Geometry: docs/conventions.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from egopose.geometry import rot_y
from egopose.motion.action_base import ActionContext
from egopose.motion.actions import ACTION_FUNCTIONS, ACTIONS, DURATION_RANGE_S
from egopose.motion.curves import smooth_noise
from egopose.motion.pose import Channels, assemble
from egopose.motion.skeleton import (
    SubjectParams,
    body_dims,
    build_skeleton,
    sample_subject,
)
from egopose.skeleton.types import Motion

__all__ = [
    "ACTIONS",
    "ActionSpec",
    "generate_dataset",
    "generate_script",
    "generate_sequence",
    "subject_for_seed",
]

ROOM_RADIUS_M = 2.5
"""Beyond this distance from the origin a walk or run is steered back towards it."""

_GAP_S = (0.3, 1.0)


@dataclass(frozen=True)
class ActionSpec:
    """One scripted segment: an action name, its duration and parameter overrides.

    Attributes:
        name: one of :data:`ACTIONS`.
        duration_s: segment length; ``None`` draws it from :data:`DURATION_RANGE_S`.
        params: overrides of the action's drawn parameters (e.g. ``{"speed_mps": 1.2}`` for
            ``walk``, ``{"side": "left"}`` for ``wave``); see each action's docstring.
    """

    name: str
    duration_s: float | None = None
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.name not in ACTION_FUNCTIONS:
            raise ValueError(f"unknown action {self.name!r}; known: {', '.join(ACTIONS)}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"{self.name}: duration_s must be positive, got {self.duration_s}")


def _seeds(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    subject_ss, sequence_ss = np.random.SeedSequence(int(seed)).spawn(2)
    return np.random.default_rng(subject_ss), np.random.default_rng(sequence_ss)


def _subject_and_rng(
    seed: int, subject: SubjectParams | None
) -> tuple[SubjectParams, np.random.Generator]:
    """The performer (``subject``, else the one drawn for ``seed``) and the sequence's generator."""
    subject_rng, rng = _seeds(seed)
    return (sample_subject(subject_rng, seed=seed) if subject is None else subject), rng


def subject_for_seed(seed: int) -> SubjectParams:
    """The subject :func:`generate_sequence` draws for ``seed``."""
    return _subject_and_rng(seed, None)[0]


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _global_layer(
    ch: Channels, fps: float, subject: SubjectParams, rng: np.random.Generator
) -> None:
    """Breathing and small head/trunk movements over the whole sequence (continuous)."""
    n = ch.num_frames
    t = np.arange(n) / fps
    g = subject.gesture_scale
    breath_hz = float(rng.uniform(0.2, 0.33))
    ch.spine_pitch += np.deg2rad(0.8) * np.sin(
        2 * np.pi * breath_hz * t + rng.uniform(0, 2 * np.pi)
    )
    ch.clavicle_elev += np.deg2rad(1.0) * (0.5 + 0.5 * np.sin(2 * np.pi * breath_hz * t))[:, None]
    ch.spine_roll += np.deg2rad(1.0) * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.2)
    ch.head_yaw += np.deg2rad(4.0) * g * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.4)
    ch.head_pitch += np.deg2rad(3.0) * g * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.4)
    ch.head_roll += np.deg2rad(2.0) * smooth_noise(rng, t, f_min_hz=0.05, f_max_hz=0.3)


def _normalise_script(script: Sequence[ActionSpec | str]) -> list[ActionSpec]:
    return [s if isinstance(s, ActionSpec) else ActionSpec(str(s)) for s in script]


def generate_script(
    script: Sequence[ActionSpec | str],
    *,
    seed: int = 0,
    fps: float = 30.0,
    subject: SubjectParams | None = None,
    gaps: bool = False,
) -> Motion:
    """Perform the given actions in order.

    Args:
        script: action names or :class:`ActionSpec` (durations default to a draw).
        seed: seeds the subject (unless given) and every random choice.
        fps: frame rate.
        subject: the performer; default :func:`subject_for_seed`.
        gaps: insert a short ``idle`` (0.3-1 s) between consecutive actions.

    Returns:
        The motion (module docstring for ``meta``).
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    specs = _normalise_script(script)
    if not specs:
        raise ValueError("script is empty")
    subject, rng = _subject_and_rng(seed, subject)
    plan: list[tuple[ActionSpec, int]] = []
    for j, spec in enumerate(specs):
        if gaps and j > 0 and spec.name != "idle" and specs[j - 1].name != "idle":
            plan.append((ActionSpec("idle"), max(2, int(round(rng.uniform(*_GAP_S) * fps)))))
        d = (
            spec.duration_s
            if spec.duration_s is not None
            else rng.uniform(*DURATION_RANGE_S[spec.name])
        )
        plan.append((spec, max(2, int(round(d * fps)))))
    return _perform(plan, seed=seed, fps=fps, subject=subject, rng=rng)


def generate_sequence(
    seed: int,
    duration_s: float,
    fps: float = 30.0,
    actions: Sequence[str] | None = None,
    *,
    subject: SubjectParams | None = None,
) -> Motion:
    """A random sequence of exactly ``round(duration_s * fps)`` frames.

    Actions are drawn from ``actions`` (default: all of :data:`ACTIONS`) in shuffled rounds, so
    each one appears once per round; short idles separate them and the end is filled with idle.

    Args:
        seed: seeds the subject (unless given) and the sequence.
        duration_s: length of the sequence.
        fps: frame rate.
        actions: the pool of action names to draw from.
        subject: the performer; default :func:`subject_for_seed`.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    pool = list(ACTIONS if actions is None else actions)
    if not pool:
        raise ValueError("actions is empty")
    for a in pool:
        if a not in ACTION_FUNCTIONS:
            raise ValueError(f"unknown action {a!r}; known: {', '.join(ACTIONS)}")
    subject, rng = _subject_and_rng(seed, subject)
    total = max(2, int(round(duration_s * fps)))
    plan: list[tuple[ActionSpec, int]] = []
    used = 0
    order: list[str] = []
    while used < total:
        if not order:
            order = [pool[k] for k in rng.permutation(len(pool))]
        name = order.pop(0)
        lo, hi = DURATION_RANGE_S[name]
        n = int(round(rng.uniform(lo, hi) * fps))
        gap = int(round(rng.uniform(*_GAP_S) * fps)) if plan and name != "idle" else 0
        if used + gap + n > total:
            # Shrink to fit if still within the action's range, else fill the rest with idle.
            n = total - used - gap
            if n < int(np.ceil(lo * fps)):
                plan.append((ActionSpec("idle"), total - used))
                used = total
                break
        if gap >= 2:
            plan.append((ActionSpec("idle"), gap))
            used += gap
        plan.append((ActionSpec(name), n))
        used += n
    if plan[-1][1] < 2 and len(plan) > 1:  # merge a 1-frame tail into the previous idle/segment
        spec, n = plan.pop()
        plan[-1] = (plan[-1][0], plan[-1][1] + n)
    return _perform(plan, seed=seed, fps=fps, subject=subject, rng=rng)


def generate_dataset(
    n: int,
    seed: int,
    *,
    duration_s: float = 30.0,
    fps: float = 30.0,
    actions: Sequence[str] | None = None,
) -> list[Motion]:
    """``n`` sequences, each with its own subject (seeds spawned from ``seed``)."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    children = np.random.SeedSequence(int(seed)).spawn(n)
    return [
        generate_sequence(int(c.generate_state(1)[0]), duration_s, fps, actions) for c in children
    ]


def _perform(
    plan: list[tuple[ActionSpec, int]],
    *,
    seed: int,
    fps: float,
    subject: SubjectParams,
    rng: np.random.Generator,
) -> Motion:
    dims = body_dims(subject)
    skeleton = build_skeleton(subject)
    ctx = ActionContext(dims=dims, subject=subject, fps=fps, rng=rng)
    x, z, yaw = 0.0, 0.0, 0.0
    parts: list[Channels] = []
    labels: list[str] = []
    segments: list[dict[str, Any]] = []
    props: list[dict[str, Any]] = []
    start = 0
    for spec, n in plan:
        params = dict(spec.params)
        if (
            spec.name in ("walk", "run")
            and "turn_rad" not in params
            and np.hypot(x, z) > ROOM_RADIUS_M
        ):
            params["turn_rad"] = 0.8 * _wrap(float(np.arctan2(-x, -z)) - yaw)
        result = ACTION_FUNCTIONS[spec.name](ctx, n, params)
        parts.append(result.channels.placed(x, z, yaw))
        R = rot_y(yaw)
        for prop in result.props:
            p = dict(prop)
            if "position_m" in p:
                px, pz = p["position_m"]
                w = R @ np.array([px, 0.0, pz])
                p["position_m"] = [float(x + w[0]), float(z + w[2])]
                p["yaw"] = yaw
            props.append(p)
        seg: dict[str, Any] = {
            "action": spec.name,
            "start_frame": start,
            "end_frame": start + n,
            "params": result.params,
        }
        if result.steady is not None:
            seg["steady_frames"] = [start + result.steady[0], start + result.steady[1]]
        segments.append(seg)
        labels += [spec.name] * n
        start += n
        ex, ez, eyaw = result.end
        w = R @ np.array([ex, 0.0, ez])
        x, z, yaw = x + float(w[0]), z + float(w[2]), yaw + eyaw
    ch = Channels.concatenate(parts)
    _global_layer(ch, fps, subject, rng)
    R_loc, hips_pos, info = assemble(ch, dims, fps)
    N = ch.num_frames
    T_loc = np.broadcast_to(skeleton.offsets_m, (N, skeleton.num_joints, 3)).copy()
    T_loc[:, 0] = hips_pos
    meta = {
        "generator": "egopose.motion.procedural",
        "seed": int(seed),
        "height_m": float(subject.height_m),
        "subject": subject.to_dict(),
        "actions": labels,
        "segments": segments,
        "contacts": {
            "LeftFoot": ch.contact[:, 0].tolist(),
            "RightFoot": ch.contact[:, 1].tolist(),
        },
        "props": props,
        "max_ankle_ik_miss_m": float(info["ankle_miss_m"].max()),
        "max_pelvis_drop_m": float(info["pelvis_drop_m"].max()),
    }
    return Motion(
        skeleton=skeleton,
        local_rotations=R_loc,
        local_translations_m=T_loc,
        fps=float(fps),
        source=f"procedural:seed={int(seed)}",
        meta=meta,
    )
