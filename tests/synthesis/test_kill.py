"""``egopose synth`` killed by SIGKILL at two points, then rerun: the result is byte for byte an
uninterrupted build's, and no half-written file is ever at a final name.

Kill 1: a seeded random short delay after the first sequence file appears. Kill 2: while a
sequence file is being written (its temporary file exists). Real renderer, ``procedural:3`` at
64 px, 24 frames per sequence, one worker; about 25 s, most of it three interpreter starts.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

from egopose.synthesis.config import SynthConfig
from egopose.synthesis.dataset import build_dataset
from egopose.synthesis.integrity import check_sequence_file

from ..training.test_kill import _kill_when

FRAMES = 24
ARGS = ["--source", "procedural:3", "--image-size", "64", "--seed", "1"]
ARGS += ["--max-frames-per-sequence", str(FRAMES), "--workers", "1", "--no-progress"]

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")


def _start(out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "egopose.cli", "synth", *ARGS, "--out", str(out)]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)


def _names(folder: Path) -> list[str]:
    try:
        return sorted(e.name for e in os.scandir(folder))
    except FileNotFoundError:
        return []


def _assert_nothing_half_written(out: Path) -> None:
    """Every file at a final name is complete; a manifest, if any, parses."""
    for name in _names(out / "sequences"):
        if name.endswith(".npz"):
            check = check_sequence_file(out / "sequences" / name, frames=FRAMES, deep=True)
            assert check.ok, (name, check.problems)
    if (out / "manifest.json").exists():
        json.loads((out / "manifest.json").read_text())


def test_synth_killed_twice_then_rerun_equals_an_uninterrupted_build(tmp_path: Path) -> None:
    reference = tmp_path / "reference"
    config = SynthConfig(image_size=64, seed=1, max_frames_per_sequence=FRAMES)
    build_dataset(["procedural:3"], reference, config, progress=False)
    out = tmp_path / "killed"
    seqs = out / "sequences"
    rng = random.Random(20240501)

    # Kill 1: a random short delay after the first sequence file is in place.
    proc = _start(out)
    delay = rng.uniform(0.0, 0.3)
    first_seen: list[float] = []

    def after_first_file() -> bool:
        if not first_seen and any(
            n.endswith(".npz") and not n.startswith(".") for n in _names(seqs)
        ):
            first_seen.append(time.monotonic())
        return bool(first_seen) and time.monotonic() - first_seen[0] >= delay

    killed_1 = _kill_when(proc, after_first_file)
    _assert_nothing_half_written(out)
    # The kill may land after the last write (while the interpreter exits): a manifest, if any,
    # only ever follows every sequence file.
    if (out / "manifest.json").exists():
        assert _names(seqs) == _names(reference / "sequences")

    # Kill 2: mid-write, while a temporary sequence file exists.
    proc = _start(out)
    killed_2 = _kill_when(proc, lambda: any(n.endswith(".tmp") for n in _names(seqs)))
    _assert_nothing_half_written(out)
    assert killed_1 or killed_2, "neither kill point was reached"

    # The rerun finishes, and its output is the uninterrupted build's, byte for byte.
    proc = _start(out)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr.decode()
    assert _names(seqs) == _names(reference / "sequences")  # no temporaries left
    for name in _names(reference / "sequences"):
        assert (seqs / name).read_bytes() == (reference / "sequences" / name).read_bytes(), name
    for name in ("manifest.json", "splits.json"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
