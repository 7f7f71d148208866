"""The actions: each writes the pose channels of one segment in its anchor's frame.

Design: an action is a pure function ``(ctx, n, params) -> ActionResult``. It works in the frame
of its *anchor* (where the segment starts: origin on the floor between the feet, facing +z) and
starts and ends in the neutral stance (:meth:`Channels.neutral`) with zero velocity, so segments
chain without jumps; everything in between is written with quintic ramps, bumps, arcs and
keyframes (:mod:`egopose.motion.curves`). Walking and running move the anchor; the others return
to it. Randomness comes only from ``ctx.rng``; ``params`` overrides any drawn value.

This module is the registry: every action by name with the duration range a sequence draws it
from. The actions live by family: :mod:`egopose.motion.standing` (idle, looking around / up /
down), :mod:`egopose.motion.locomotion` (walk, run), :mod:`egopose.motion.lowering` (sit, squat,
pick up, kneel), :mod:`egopose.motion.gestures` (reach, wave, point); what they share is in
:mod:`egopose.motion.action_base`.

Lengths scale with the subject's height (``s = H / 1.7``); angle channels are radians. Frames and
axes: docs/conventions.md (+y up, the wearer faces +z, +x is their left).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from egopose.motion.action_base import ActionContext, ActionResult
from egopose.motion.gestures import point, reach, wave
from egopose.motion.locomotion import run, walk
from egopose.motion.lowering import kneel_both, kneel_one, pick_up, sit, squat
from egopose.motion.standing import idle, look_around, look_down, look_up

__all__ = ["ACTIONS", "ACTION_FUNCTIONS", "DURATION_RANGE_S"]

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
