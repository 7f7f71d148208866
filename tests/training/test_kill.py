"""``egopose train`` and ``egopose eval`` killed by SIGKILL at two points each, then rerun: the
result is an uninterrupted run's, bit for bit, and a killed process never leaves an output that
looks complete.

Train (the ``head_only`` baseline, the cheapest stage that checkpoints; 12 steps, a checkpoint
every 2): kill 1 a seeded random short delay after the first checkpoint is complete, kill 2 while
a checkpoint is being written (its temporary folder exists). After each kill every complete
checkpoint reads with its recorded checksums, and the run folder's config is an unfinished run's
(``step`` < ``max_steps``) unless the last step's checkpoint is complete. Eval: kill 1 a seeded
random delay after the start, kill 2 once the first figure is written (before
``results.json``); after each, ``results.json`` is absent or complete. The killed commands run
as subprocesses (one torch thread); the reference and the reruns run in-process on one thread.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from safetensors import safe_open
from typer.testing import CliRunner

from egopose.cli import app
from egopose.runs import checkpoint_dirs, read_run_config, read_tensors

pytestmark = [
    pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL"),
    pytest.mark.usefixtures("one_torch_thread"),
]

STEPS = 12


def _train_args(data: Path, out: Path, steps: int = STEPS) -> list[str]:
    return ["train", "head_only", "--data", str(data), "--out", str(out), "--preset", "cpu",
            "--max-steps", str(steps), "--batch-size", "4", "--val-every", str(steps),
            "--checkpoint-every", "2", "--val-max-frames", "4", "--seed", "3",
            "--no-progress"]  # fmt: skip


def _eval_args(data: Path, run: Path, out: Path) -> list[str]:
    return ["eval", "--data", str(data), "--runs", f"HeadOnly={run}", "--out", str(out),
            "--max-frames", "16", "--figure-frames", "2", "--no-progress"]  # fmt: skip


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "egopose.cli", *args]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)


def _invoke(args: list[str]) -> None:
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output


def _names(folder: Path) -> list[str]:
    try:
        return sorted(e.name for e in os.scandir(folder))
    except FileNotFoundError:
        return []


def _kill_when(proc: subprocess.Popen, ready: Callable[[], bool], timeout_s: float = 120) -> bool:
    """SIGKILL ``proc`` once ``ready()`` holds; ``False`` if it finished first."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            assert proc.returncode == 0, proc.stderr.read().decode() if proc.stderr else ""
            return False
        if ready():
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(0.001)
    proc.kill()
    raise AssertionError("the command neither finished nor reached the kill point in time")


def _after(delay_s: float, seen: Callable[[], bool]) -> Callable[[], bool]:
    """Ready ``delay_s`` after ``seen()`` first holds."""
    first: list[float] = []

    def ready() -> bool:
        if not first and seen():
            first.append(time.monotonic())
        return bool(first) and time.monotonic() - first[0] >= delay_s

    return ready


def _tensors(path: Path) -> tuple[dict[str, str], dict[str, bytes]]:
    """A safetensors file's metadata and each tensor's dtype, shape and bytes (the header's key
    order is not fixed: safetensors writes its metadata from a hash map)."""
    with safe_open(str(path), "pt") as fh:
        meta = dict(fh.metadata() or {})
        raw = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (not a dict)
    return meta, {k: f"{t.dtype}{tuple(t.shape)}".encode() + t.numpy().tobytes()
                  for k, t in raw.items()}  # fmt: skip


def _assert_run_not_finished(run: Path) -> None:
    """A killed training: checkpoints are whole, and its config (if any) is an unfinished run's
    unless the kill came after the last step's checkpoint (then that checkpoint is complete)."""
    steps = [step for step, _ in checkpoint_dirs(run)]
    for step, folder in checkpoint_dirs(run):
        state = json.loads((folder / "state.json").read_text())
        assert state["step"] == step <= STEPS
        for name, sha in state["sha256"].items():
            read_tensors(folder / name, expected_sha256=sha)
    if (run / "config.json").exists():
        config = read_run_config(run)
        assert config.step is not None and config.step in steps
        assert config.finished == (config.step == STEPS)


def test_train_killed_twice_then_rerun_equals_an_uninterrupted_run(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    reference, out = tmp_path / "reference", tmp_path / "killed"
    _invoke(_train_args(tiny_dataset, reference))
    rng = random.Random(20240502)

    def first_checkpoint() -> bool:
        return any(step >= 2 for step, _ in checkpoint_dirs(out))

    killed_1 = _kill_when(_start(_train_args(tiny_dataset, out)),
                          _after(rng.uniform(0.0, 0.3), first_checkpoint))  # fmt: skip
    _assert_run_not_finished(out)

    def mid_checkpoint() -> bool:
        return any(n.startswith(".tmp-step-") for n in _names(out / "checkpoints"))

    killed_2 = _kill_when(_start(_train_args(tiny_dataset, out)), mid_checkpoint)
    assert killed_1 or killed_2, "neither kill point was reached"
    if killed_2:
        _assert_run_not_finished(out)

    _invoke(_train_args(tiny_dataset, out))
    for name in ("model.safetensors", f"checkpoints/step-{STEPS:08d}/model.safetensors",
                 f"checkpoints/step-{STEPS:08d}/optimizer.safetensors"):  # fmt: skip
        assert _tensors(out / name) == _tensors(reference / name), name
    ours, theirs = (json.loads((r / "config.json").read_text()) for r in (out, reference))
    ours["dataset"]["roots"] = theirs["dataset"]["roots"]
    del ours["weights_sha256"], theirs["weights_sha256"]  # of the header too: compared above
    assert ours == theirs and read_run_config(out).finished
    assert not any(n.startswith(".tmp") for n in _names(out / "checkpoints"))


def test_eval_killed_twice_then_rerun_equals_an_uninterrupted_run(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    run, reference, out = tmp_path / "run", tmp_path / "reference", tmp_path / "killed"
    _invoke(_train_args(tiny_dataset, run, steps=2))
    _invoke(_eval_args(tiny_dataset, run, reference))
    rng = random.Random(20240503)

    def results_complete_or_absent() -> None:
        if (out / "results.json").exists():
            assert (out / "results.json").read_bytes() == (reference / "results.json").read_bytes()

    killed_1 = _kill_when(_start(_eval_args(tiny_dataset, run, out)),
                          _after(rng.uniform(0.5, 2.0), lambda: True))  # fmt: skip
    results_complete_or_absent()
    killed_2 = _kill_when(
        _start(_eval_args(tiny_dataset, run, out)),
        lambda: any(n.endswith(".png") for n in _names(out)),
    )
    assert killed_1 or killed_2, "neither kill point was reached"
    if killed_2:
        assert not (out / "results.json").exists()
    results_complete_or_absent()

    _invoke(_eval_args(tiny_dataset, run, out))
    for name in ("results.json", "results.md"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
