"""What the real-video path (:mod:`egopose.runtime.infer`) reports about its inputs' faults.

Design. No fault of the inputs passes silently, and none is bridged by made-up data
(docs/reliability.md, "The real-video path"): a tick that has no trustworthy input gets a row
with a status saying why and no pose (:data:`~egopose.runtime.stream_config.STATUSES`), the
summary counts each status, and each fault is one human-readable line of the summary's
``warnings`` (``egopose infer`` prints them as ``warning: ...``). The thresholds:

* a trajectory *hole*: two consecutive samples more than ``max_trajectory_gap_s`` apart
  (default the motion window, ``mhi_window / fps``: an interpolated pose across more than a
  window would fill the whole motion history image with made-up motion);
* the lens remap: filling less than :data:`MIN_REMAP_COVERAGE` of the training camera's image
  circle is a warning (the networks only saw full circles), none of it an error;
* the video: fewer decoded frames than its header says, or a last frame before the trajectory's
  end (the trajectory's ticks after it are ``"video_missing"``).

These are pure functions of counts and spans; :func:`~egopose.runtime.infer.infer_video`
applies them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["MIN_REMAP_COVERAGE", "coverage_warning", "missing_ticks", "stream_warnings"]

MIN_REMAP_COVERAGE = 0.5
"""A lens remap filling less of the training camera's image circle than this is warned about."""


def coverage_warning(coverage: float) -> str | None:
    """The warning line of a remap filling ``coverage`` of the training camera's image circle
    (``None``: at least :data:`MIN_REMAP_COVERAGE`)."""
    if coverage >= MIN_REMAP_COVERAGE:
        return None
    return (
        f"the video's lens fills only {100 * coverage:.1f}% of the training camera's image "
        f"circle (below {100 * MIN_REMAP_COVERAGE:.0f}%): estimates may be poor; check the "
        "camera JSON's centre, focal length and fov_deg"
    )


def missing_ticks(last_tick_s: float, end_s: float, fps: float, budget: int | None) -> list[float]:
    """The ticks ``last_tick_s + k / fps`` (``k >= 1``) up to ``end_s``: where the trajectory
    goes on after the last video frame (at most ``budget`` of them; ``None``: no limit)."""
    out: list[float] = []
    k = 1
    while last_tick_s + k / fps <= end_s + 1e-9 and (budget is None or len(out) < budget):
        out.append(last_tick_s + k / fps)
        k += 1
    return out


def stream_warnings(
    counts: dict[str, int],
    holes: np.ndarray,
    max_gap_s: float,
    decoded: list[Any],
    info: dict[str, Any],
    ends_after: bool,
    offset_s: float,
) -> list[str]:
    """The warning lines of the faults met in the stream.

    Args:
        counts: ticks per status.
        holes: ``(K, 2)`` the trajectory's holes (:meth:`~egopose.device.Trajectory.holes`).
        max_gap_s: the hole threshold.
        decoded: ``[frames decoded, first time, last time, frames before the trajectory]``.
        info: :func:`~egopose.device.video_info` of the video (``"frames"``: the header's).
        ends_after: the video goes on after the trajectory's end.
        offset_s: ``--time-offset-s``.
    """
    out = []
    if len(holes):
        longest = float(np.max(holes[:, 1] - holes[:, 0]))
        out.append(
            f"the trajectory has {len(holes)} hole(s) longer than {max_gap_s:g} s (longest "
            f"{longest:.3f} s, the first after {float(holes[0, 0])!r} s): "
            f"{counts['trajectory_gap']} frame(s) marked trajectory_gap, no pose interpolated "
            "across a hole (--max-trajectory-gap-s sets the threshold)"
        )
    if info["frames"] > 0 and decoded[0] < info["frames"]:
        out.append(
            f"the video decoded {decoded[0]} of the {info['frames']} frames its header says "
            "(a truncated or damaged file?)"
        )
    if counts["video_missing"]:
        last = f"{decoded[2]:.3f}" if math.isfinite(decoded[2]) else "none"
        out.append(
            f"the video ends (last frame at {last} s video time) before the trajectory: "
            f"{counts['video_missing']} frame(s) marked video_missing"
        )
    if decoded[3]:
        out.append(f"{decoded[3]} video frame(s) before the trajectory's start were left out")
    if ends_after:
        out.append(
            "the video goes on after the trajectory's end: its last frames were left out "
            f"(check --time-offset-s {offset_s:g})"
        )
    return out
