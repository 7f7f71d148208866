"""Phase and playback-speed resampling (``time_offset_s``, ``speed``) of the BVH reader.

The reference for a phase is the reader itself with more leading frames dropped, which must give
the same arrays bit for bit; the reference for a speed is a root moving at constant velocity and
turning at a constant rate, whose per-frame steps scale with the speed.
"""

from __future__ import annotations

import numpy as np
import pytest

from egopose.geometry import rot_y
from egopose.skeleton.bvh import parse_bvh, resample_motion
from egopose.skeleton.types import Motion, Skeleton


def root_series_bvh(x_m: np.ndarray, yrot_deg: np.ndarray, fps: float) -> str:
    """One root joint (position + Y rotation) and an End Site, one row per value."""
    rows = "\n".join(f"{x:.9f} 0 0 {r:.9f}" for x, r in zip(x_m, yrot_deg, strict=True))
    return f"""HIERARCHY
ROOT R
{{
  OFFSET 0 0 0
  CHANNELS 4 Xposition Yposition Zposition Yrotation
  End Site
  {{
    OFFSET 0 0 1
  }}
}}
MOTION
Frames: {len(x_m)}
Frame Time: {1 / fps:.7f}
{rows}
"""


def wiggly_120fps_text(n: int = 61) -> str:
    rng = np.random.default_rng(5)
    return root_series_bvh(
        np.cumsum(rng.uniform(-0.01, 0.02, n)), np.cumsum(rng.uniform(-3, 5, n)), 120.0
    )


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_phase_equals_dropping_k_more_leading_frames(k: int) -> None:
    text = wiggly_120fps_text()
    kw = {"units_to_m": 1.0, "target_fps": 30.0}
    phased = parse_bvh(text, drop_leading_frames=1, time_offset_s=k / 120.0, **kw)
    dropped = parse_bvh(text, drop_leading_frames=1 + k, **kw)
    assert phased.fps == dropped.fps == 30.0
    assert phased.num_frames == dropped.num_frames == len(range(1 + k, 61, 4))
    np.testing.assert_array_equal(phased.local_translations_m, dropped.local_translations_m)
    np.testing.assert_array_equal(phased.local_rotations, dropped.local_rotations)
    # ... and both are the file's frames 1 + k, 5 + k, ... exactly.
    raw = parse_bvh(text, units_to_m=1.0, target_fps=None)
    np.testing.assert_array_equal(phased.local_translations_m, raw.local_translations_m[1 + k :: 4])
    assert phased.meta.get("resample_time_offset_s", 0.0) == k / 120.0


@pytest.mark.parametrize("speed", [0.8, 1.25, 1.6, 2.0])
def test_speed_scales_the_per_frame_step_of_a_constant_velocity_root(speed: float) -> None:
    n = 121  # 1 s at 120 fps
    text = root_series_bvh(0.01 * np.arange(n), 0.5 * np.arange(n), 120.0)  # 1.2 m/s, 60 deg/s
    m = parse_bvh(text, units_to_m=1.0, target_fps=30.0, speed=speed)
    assert m.fps == 30.0 and m.meta["playback_speed"] == speed
    assert m.num_frames == int(np.floor(30.0 / speed + 1e-9)) + 1  # 1 s of motion in 1/speed s
    step = np.diff(m.local_translations_m[:, 0, 0])
    np.testing.assert_allclose(step, speed * 1.2 / 30.0, rtol=0, atol=1e-9)
    t_s = speed * np.arange(m.num_frames) / 30.0
    np.testing.assert_allclose(m.local_rotations[:, 0], rot_y(np.deg2rad(60.0 * t_s)), atol=1e-9)
    plain = parse_bvh(text, units_to_m=1.0, target_fps=30.0)
    np.testing.assert_allclose(step / np.diff(plain.local_translations_m[:, 0, 0])[0], speed)


def test_speed_and_phase_without_a_target_rate_keep_the_file_rate() -> None:
    text = wiggly_120fps_text()
    raw = parse_bvh(text, units_to_m=1.0, target_fps=None)
    fast = parse_bvh(text, units_to_m=1.0, target_fps=None, speed=2.0, time_offset_s=3 / 120)
    assert fast.fps == 120.0
    np.testing.assert_array_equal(fast.local_translations_m, raw.local_translations_m[3::2])


def test_resample_motion_offset_speed_and_errors() -> None:
    sk = Skeleton(("root",), (-1,), np.zeros((1, 3)))
    x = np.arange(31.0)[:, None, None] * np.array([0.1, 0.0, 0.0])
    m = Motion(sk, np.tile(np.eye(3), (31, 1, 1, 1)), x, fps=30.0)
    assert resample_motion(m, 30.0) is m
    # 30 fps source played at 0.5: midpoints between frames, starting 0.25 s in.
    slow = resample_motion(m, 30.0, time_offset_s=0.25, speed=0.5)
    np.testing.assert_allclose(slow.local_translations_m[:4, 0, 0], [0.75, 0.8, 0.85, 0.9])
    assert slow.num_frames == 2 * (30 - 7.5) + 1
    for bad in ({"speed": 0.0}, {"speed": float("nan")}, {"time_offset_s": -0.1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            resample_motion(m, 30.0, **bad)
    with pytest.raises(ValueError, match="past the last frame"):
        resample_motion(m, 30.0, time_offset_s=1.01)
    with pytest.raises(ValueError, match="speed"):
        parse_bvh(wiggly_120fps_text(), speed=-1.0)
