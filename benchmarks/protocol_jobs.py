"""Resumable runs of ``egopose`` commands, shared by benchmarks/paper_protocol.py and
benchmarks/pool_ablation.py.

A job is ``{"name", "args"}``: the arguments of one ``egopose`` command, printed before it runs.
:func:`run_jobs` runs them in order and records each finished one (its arguments and wall time)
in a state file, atomically; a rerun skips a job whose recorded arguments are the same, so an
interrupted benchmark continues where it stopped (an interrupted ``egopose train`` resumes from
its checkpoint, ``egopose synth`` reuses the sequences it wrote).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from egopose.atomic import write_json_atomic

__all__ = ["read_state", "run_job", "run_jobs", "select_jobs", "train_common"]

Log = Callable[[str], None]


def train_common(ds: Path, args: argparse.Namespace) -> list[str]:
    """``egopose train`` arguments every job shares: the data, the ``cpu`` preset, and for a
    smoke run (``args.max_steps``) a few steps with one validation of 16 frames."""
    out = ["--data", str(ds), "--preset", "cpu"]
    if args.max_steps:  # a smoke run of the whole pipeline, not the benchmark
        out += ["--max-steps", str(args.max_steps), "--val-every", str(args.max_steps),
                "--val-max-frames", "16"]  # fmt: skip
    if not args.progress:
        out.append("--no-progress")
    return out


def read_state(path: Path) -> dict[str, Any]:
    """The finished jobs recorded in ``path`` (``{}`` when it does not exist yet)."""
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def select_jobs(jobs: list[dict], only: Sequence[str] | None) -> list[dict]:
    """``jobs`` restricted to the names in ``only`` (``None``: all); exits on an unknown name."""
    if only is None:
        return jobs
    unknown = sorted(set(only) - {j["name"] for j in jobs})
    if unknown:
        sys.exit(f"error: unknown jobs {unknown}; jobs are {[j['name'] for j in jobs]}")
    return [j for j in jobs if j["name"] in only]


def run_job(job: dict, log: Log) -> float:
    """Run one job's ``egopose`` command (it must succeed); its wall time in seconds."""
    cmd = [sys.executable, "-m", "egopose.cli", *job["args"]]
    log("$ egopose " + " ".join(job["args"]))
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def run_jobs(
    jobs: list[dict], state_path: Path, log: Log, *, resets: Sequence[str] = ("synth",)
) -> dict[str, Any]:
    """Run ``jobs`` in order, skipping those ``state_path`` records as done with the same
    arguments; returns the state (``{name: {"args", "seconds"}}``). A job named in ``resets``
    (the dataset everything else reads) that runs again, e.g. with other sources, forgets every
    other finished job: they rerun (and ``egopose train`` refuses a run folder of the old data,
    asking for another ``--work``) instead of being reported from the old data."""
    state = read_state(state_path)
    for job in jobs:
        done = state.get(job["name"])
        if done and done.get("args") == job["args"]:
            log(f"[done] {job['name']} ({done['seconds']:.0f} s)")
            continue
        if job["name"] in resets and len(state) > int(done is not None):
            log(f"[{job['name']}] runs again: the jobs recorded after it will rerun")
            state = {}
        seconds = run_job(job, log)
        state[job["name"]] = {"args": job["args"], "seconds": round(seconds, 1)}
        write_json_atomic(state_path, state)
        log(f"[{job['name']}] {seconds:.0f} s")
    return state
