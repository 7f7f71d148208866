"""Resampling a motion in time (:func:`resample_motion`) and reading BVH files at a target rate
(:func:`load_motion`): rate changes, phase (``time_offset_s``) and playback speed (``speed``).

The reference for a phase is the reader itself with more leading frames dropped, which must give
the same arrays bit for bit; the reference for a speed is a root moving at constant velocity and
turning at a constant rate, whose per-frame steps scale with the speed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from egopose.geometry import rot_y
from egopose.motion.bvh_loading import load_motion
from egopose.motion.resample import resample_motion
from egopose.skeleton.bvh_reader import parse_bvh
from egopose.skeleton.types import Motion, Skeleton

from ..skeleton.test_bvh import _root_series_bvh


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


@pytest.fixture
def load(tmp_path: Path):
    """``load(text, **kw)``: :func:`load_motion` of ``text`` written to a file."""

    def _load(text: str, **kw) -> Motion:
        path = tmp_path / "m.bvh"
        path.write_text(text)
        return load_motion(path, **kw)

    return _load


def test_resample_120_to_30_picks_every_fourth_frame():
    text = _root_series_bvh(13, 0.0083333, lambda i: 0.01 * i, lambda i: 7 * i)
    m = resample_motion(parse_bvh(text, units_to_m=1.0), 30.0)
    assert m.meta["source_fps"] == 120.0 and m.fps == 30.0
    assert m.num_frames == 4
    np.testing.assert_array_equal(m.local_translations_m[:, 0, 0], [0, 0.04, 0.08, 0.12])
    np.testing.assert_allclose(
        m.local_rotations[:, 0], rot_y(np.deg2rad([0, 28, 56, 84])), atol=1e-14
    )


def test_resample_60_to_30_exact_and_midpoints():
    text60 = _root_series_bvh(7, 1 / 60, lambda i: 0.05 * i, lambda i: 10 * i)
    m = resample_motion(parse_bvh(text60, units_to_m=1.0), 30.0)
    assert m.num_frames == 4
    np.testing.assert_allclose(m.local_rotations[:, 0], rot_y(np.deg2rad([0, 20, 40, 60])))
    # 60 -> 40 fps: output frame 1 at t = 1/40 s is halfway between 60 fps frames 1 and 2.
    m40 = resample_motion(parse_bvh(text60, units_to_m=1.0), 40.0)
    assert m40.num_frames == 5  # t = 0, .025, .05, .075, .1 (= the last frame)
    np.testing.assert_allclose(m40.local_rotations[1, 0], rot_y(np.deg2rad(15.0)), atol=1e-12)
    np.testing.assert_allclose(m40.local_translations_m[:, 0, 0], [0, 0.075, 0.15, 0.225, 0.3])
    # 30 -> 60 fps: every other output frame is the midpoint angle; last sample = last frame.
    text30 = _root_series_bvh(3, 1 / 30, lambda i: 0.1 * i, lambda i: 40 * i)
    m60 = resample_motion(parse_bvh(text30, units_to_m=1.0), 60.0)
    assert m60.num_frames == 5
    np.testing.assert_allclose(
        m60.local_rotations[:, 0], rot_y(np.deg2rad([0, 20, 40, 60, 80])), atol=1e-12
    )
    # The End Site follows the slerped rotation: it stays at unit distance from the root.
    _, p = m60.forward_kinematics()
    np.testing.assert_allclose(np.linalg.norm(p[:, 1] - p[:, 0], axis=1), 1.0, atol=1e-12)
    assert resample_motion(m60, 60.0) is m60


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_phase_equals_dropping_k_more_leading_frames(k: int, load) -> None:
    text = wiggly_120fps_text()
    kw = {"units_to_m": 1.0, "target_fps": 30.0}
    phased = load(text, drop_leading_frames=1, time_offset_s=k / 120.0, **kw)
    dropped = load(text, drop_leading_frames=1 + k, **kw)
    assert phased.fps == dropped.fps == 30.0
    assert phased.num_frames == dropped.num_frames == len(range(1 + k, 61, 4))
    np.testing.assert_array_equal(phased.local_translations_m, dropped.local_translations_m)
    np.testing.assert_array_equal(phased.local_rotations, dropped.local_rotations)
    # ... and both are the file's frames 1 + k, 5 + k, ... exactly.
    raw = parse_bvh(text, units_to_m=1.0)
    np.testing.assert_array_equal(phased.local_translations_m, raw.local_translations_m[1 + k :: 4])
    assert phased.meta.get("resample_time_offset_s", 0.0) == k / 120.0


@pytest.mark.parametrize("speed", [0.8, 1.25, 1.6, 2.0])
def test_speed_scales_the_per_frame_step_of_a_constant_velocity_root(speed: float, load) -> None:
    n = 121  # 1 s at 120 fps
    text = root_series_bvh(0.01 * np.arange(n), 0.5 * np.arange(n), 120.0)  # 1.2 m/s, 60 deg/s
    m = load(text, units_to_m=1.0, target_fps=30.0, speed=speed)
    assert m.fps == 30.0 and m.meta["playback_speed"] == speed
    assert m.num_frames == int(np.floor(30.0 / speed + 1e-9)) + 1  # 1 s of motion in 1/speed s
    step = np.diff(m.local_translations_m[:, 0, 0])
    np.testing.assert_allclose(step, speed * 1.2 / 30.0, rtol=0, atol=1e-9)
    t_s = speed * np.arange(m.num_frames) / 30.0
    np.testing.assert_allclose(m.local_rotations[:, 0], rot_y(np.deg2rad(60.0 * t_s)), atol=1e-9)
    plain = load(text, units_to_m=1.0, target_fps=30.0)
    np.testing.assert_allclose(step / np.diff(plain.local_translations_m[:, 0, 0])[0], speed)


def test_speed_and_phase_without_a_target_rate_keep_the_file_rate(load) -> None:
    text = wiggly_120fps_text()
    raw = load(text, units_to_m=1.0, target_fps=None)
    assert raw.fps == 120.0 and "resampled_from_fps" not in raw.meta
    fast = load(text, units_to_m=1.0, target_fps=None, speed=2.0, time_offset_s=3 / 120)
    assert fast.fps == 120.0
    np.testing.assert_array_equal(fast.local_translations_m, raw.local_translations_m[3::2])


def test_load_motion_defaults_to_30_fps_like_resampling_the_reader(load, tmp_path) -> None:
    text = wiggly_120fps_text()
    m = load(text, units_to_m=1.0)
    ref = resample_motion(parse_bvh(text, str(tmp_path / "m.bvh"), units_to_m=1.0), 30.0)
    assert m.fps == 30.0 and m.source == ref.source and m.meta == ref.meta
    np.testing.assert_array_equal(m.local_translations_m, ref.local_translations_m)
    np.testing.assert_array_equal(m.local_rotations, ref.local_rotations)


def test_resample_motion_offset_speed_and_errors(load) -> None:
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
        load(wiggly_120fps_text(), speed=-1.0)
    with pytest.raises(ValueError, match="target_fps"):
        load(wiggly_120fps_text(), target_fps=0.0)
