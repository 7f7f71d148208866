"""Mutation fuzzing of the BVH reader: any input gives a valid Motion or a BVHError, nothing else.

Two seeds: an inline fixture (always runs) and a tiny file cut at test time from a real CMU file
(its full header plus 5 motion lines; skipped without the shared data). Mutations delete,
duplicate or replace tokens and lines, swap lines and truncate the text at any character.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from egopose.motion.resample import resample_motion
from egopose.skeleton.bvh_header import BVHError
from egopose.skeleton.bvh_reader import parse_bvh
from egopose.skeleton.types import Motion

INLINE = """HIERARCHY
ROOT joint_Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 1 90 -40
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT Leg
    {
      OFFSET 10 -40 2
      CHANNELS 3 Xrotation Zrotation Yrotation
      End Site
      {
        OFFSET 0 -45 8
      }
    }
    JOINT Neck
    {
      OFFSET 0 50 0
      CHANNELS 2 Yrotation Yposition
      End Site
      {
        OFFSET 0 20 0
      }
    }
  }
}
MOTION
Frames: 4
Frame Time: 0.0333333
0 0 0 0 0 0 3 91 -5 80 -10 20 35 -170 89.999 5 50
0 0 0 0 0 0 4 92 -6 90 90 90 -35 170 -89.999 -5 51
0 0 0 0 0 0 5 93 -7 -179 45 1 0 90 0 120 52
0 0 0 0 0 0 6 94 -8 -178 44 2 1 91 1 121 53
"""

POOL = [
    "{", "}", "JOINT", "ROOT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame",
    "Time:", "HIERARCHY", "Xrotation", "Yposition", "Wrotation", "0", "-1", "1e999", "1e308",
    "nan", "-inf", "abc", "7", "6", "3", "0.0083333", "-0.5", "1_0", "--", "\x00", "\ufeff",
]  # fmt: skip


def cmu_seed(data_root: Path) -> str:
    lines = (data_root / "cmu_mocap" / "01" / "01_01.bvh").read_text().splitlines()
    m = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    head = lines[: m + 1] + ["Frames: 5", lines[m + 2]]
    return "\n".join(head + lines[m + 3 : m + 8]) + "\n"


@st.composite
def mutated(draw: st.DrawFn, seed: str) -> str:
    lines = [line.split() for line in seed.splitlines()]
    for _ in range(draw(st.integers(1, 4))):
        op = draw(
            st.sampled_from(["del_tok", "dup_tok", "rep_tok", "del_line", "dup_line", "swap"])
        )
        # Half the edits target the MOTION block (after the 'MOTION' line), which is small.
        first = next((i for i, toks in enumerate(lines) if toks[:1] == ["MOTION"]), 0)
        lo = first if draw(st.booleans()) else 0
        li = draw(st.integers(min(lo, len(lines) - 1), len(lines) - 1)) if lines else 0
        if op.endswith("tok") and lines and lines[li]:
            ti = draw(st.integers(0, len(lines[li]) - 1))
            if op == "del_tok":
                del lines[li][ti]
            elif op == "dup_tok":
                lines[li].insert(ti, lines[li][ti])
            else:
                lines[li][ti] = draw(st.sampled_from(POOL))
        elif op == "del_line" and lines:
            del lines[li]
        elif op == "dup_line" and lines:
            lines.insert(li, list(lines[li]))
        elif op == "swap" and len(lines) > 1:
            lj = draw(st.integers(0, len(lines) - 1))
            lines[li], lines[lj] = lines[lj], lines[li]
    text = "\n".join(" ".join(toks) for toks in lines) + "\n"
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]
    return text


def check_outcome(text: str, target_fps: float | None, units_to_m: float | None) -> None:
    try:
        m = parse_bvh(text, "fuzz.bvh", units_to_m=units_to_m)
        if target_fps is not None:
            m = resample_motion(m, target_fps)
    except BVHError as err:
        assert str(err).startswith("fuzz.bvh")
        return
    assert isinstance(m, Motion) and m.num_frames >= 1
    assert np.isfinite(m.local_translations_m).all()
    R = m.local_rotations
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )


SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
OPTIONS = st.tuples(st.sampled_from([None, 30.0, 24.0]), st.sampled_from([None, 0.01]))


def test_inline_seed_is_valid():
    m = parse_bvh(INLINE)
    assert m.num_frames == 4 and m.skeleton.names[-1] == "Neck_End"


def test_cmu_seed_is_valid(data_root: Path):
    m = parse_bvh(cmu_seed(data_root))
    assert m.num_frames == 5 and m.skeleton.num_joints == 38


@SETTINGS
@given(text=mutated(INLINE), options=OPTIONS)
def test_inline_mutations_give_motion_or_bvherror(text: str, options):
    check_outcome(text, *options)


@pytest.fixture(scope="module")
def cmu_text(data_root: Path) -> str:
    return cmu_seed(data_root)


@SETTINGS
@given(data=st.data(), options=OPTIONS)
def test_cmu_mutations_give_motion_or_bvherror(cmu_text: str, data, options):
    check_outcome(data.draw(mutated(cmu_text)), *options)
