"""Resumable runs of ``egopose`` commands, shared by benchmarks/paper_protocol.py and
benchmarks/pool_ablation.py.

A job is ``{"name", "args"}``: the arguments of one ``egopose`` command, printed before it runs.
:func:`run_jobs` runs them and records each finished one (its arguments and wall time) in a state
file, atomically; a rerun skips a job whose recorded arguments are the same, so an interrupted
benchmark continues where it stopped (an interrupted ``egopose train`` resumes from its
checkpoint, ``egopose synth`` reuses the sequences it wrote).

Lanes. With ``lanes=1`` the jobs run one after another, in order, their output on this process's.
With ``lanes=N`` (threads in all) up to N run at once, **each on one thread**
(``OMP_NUM_THREADS=1``): on the 2-core machine a training step on two threads is only about 1.35x
faster than on one (the networks are small), so two one-thread jobs side by side do about 1.5x the
work of one two-thread job. A job that is the only one ready when it starts takes every idle lane's
thread (and holds them until it ends). A job starts when the jobs it needs have finished
(:func:`dependencies`: those whose ``--out`` it reads, and for a ``--shape-run``, the first job
using that shape run, which fills its mask cache); ready jobs start in list order. Each job's output
goes to ``LOGS/NAME.log`` and its last line is printed when it ends. Jobs trained on one thread
differ from two-thread runs in the last float bits, which training amplifies to the run-to-run
spread (docs/paper_protocol.md). A failed job stops new starts; the running ones finish and are
recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from egopose.atomic import write_json_atomic

__all__ = [
    "add_lanes_option",
    "dependencies",
    "read_state",
    "run_job",
    "run_jobs",
    "select_jobs",
    "train_common",
]

Log = Callable[[str], None]


def _lanes(text: str) -> int:
    lanes = int(text)
    if lanes < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {lanes}")
    return lanes


def add_lanes_option(ap: argparse.ArgumentParser) -> None:
    """The ``--lanes N`` option of the scripts that run jobs (module docstring, "Lanes")."""
    ap.add_argument(
        "--lanes",
        type=_lanes,
        default=2,
        help="jobs at once, one thread each (benchmarks/protocol_jobs.py; 1: in order)",
    )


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
    cmd = _command(job)
    log("$ egopose " + " ".join(job["args"]))
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def dependencies(jobs: Sequence[dict]) -> dict[str, set[str]]:
    """Per job, the earlier jobs it needs: those whose ``--out`` is one of its arguments (or the
    path of a ``NAME=PATH`` argument, as ``egopose eval --runs`` takes), for a job with
    ``--shape-run S`` the first job with that same ``--shape-run S`` (its mask cache), and the
    earlier jobs its ``"after"`` list names."""
    out_of: dict[str, str] = {}
    first_user: dict[str, str] = {}
    deps: dict[str, set[str]] = {}
    for job in jobs:
        args = [str(a) for a in job["args"]]
        values = set(args) | {a.split("=", 1)[1] for a in args if "=" in a}
        need = {name for name, out in out_of.items() if out in values}
        for k, a in enumerate(args[:-1]):
            if a == "--shape-run":
                user = first_user.setdefault(args[k + 1], job["name"])
                if user != job["name"]:
                    need.add(user)
        deps[job["name"]] = need | (set(job.get("after", ())) & set(deps))
        if "--out" in args[:-1]:
            out_of[job["name"]] = args[args.index("--out") + 1]
    return deps


def _start(job: dict, logs: Path, threads: int = 1) -> tuple[subprocess.Popen, Any]:
    """Start one job on ``threads`` threads, its output to ``logs/NAME.log``."""
    logs.mkdir(parents=True, exist_ok=True)
    fh = open(logs / f"{job['name']}.log", "ab")  # noqa: SIM115 (closed when the job ends)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    return subprocess.Popen(_command(job), stdout=fh, stderr=subprocess.STDOUT, env=env), fh


def _command(job: dict) -> list[str]:
    return [sys.executable, "-m", "egopose.cli", *job["args"]]


def _last_line(path: Path) -> str:
    lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines() if ln]
    return lines[-1] if lines else ""


def _run_lanes(
    todo: list[dict], deps: dict[str, set[str]], lanes: int, logs: Path, log: Log,
    record: Callable[[dict, float, int], None],
) -> None:  # fmt: skip
    pending = list(todo)
    waiting_for = {j["name"] for j in todo}
    running: dict[str, tuple[dict, subprocess.Popen, Any, float, int]] = {}
    failed: list[str] = []
    while pending or running:
        while not failed and (free := lanes - sum(r[4] for r in running.values())) > 0:
            ready = [j for j in pending if not deps[j["name"]] & waiting_for]
            if not ready:
                break
            job = ready[0]
            threads = free if len(ready) == 1 else 1  # the only job ready takes the idle lanes
            pending.remove(job)
            proc, fh = _start(job, logs, threads)
            running[job["name"]] = (job, proc, fh, time.perf_counter(), threads)
            log(f"$ egopose {' '.join(job['args'])}  [{threads} thread(s), "
                f"log {logs / (job['name'] + '.log')}]")  # fmt: skip
        if not running:
            break
        time.sleep(0.2)
        for name, (job, proc, fh, t0, threads) in list(running.items()):
            if proc.poll() is None:
                continue
            fh.close()
            del running[name]
            seconds = time.perf_counter() - t0
            last = _last_line(logs / f"{name}.log")
            if proc.returncode != 0:
                failed.append(name)
                log(f"[{name}] failed (exit {proc.returncode}) after {seconds:.0f} s: {last}")
                continue
            waiting_for.discard(name)
            record(job, seconds, threads)
            log(f"[{name}] {seconds:.0f} s: {last}")
    if failed:
        raise subprocess.CalledProcessError(1, f"jobs {failed} (logs in {logs})")


def run_jobs(
    jobs: list[dict],
    state_path: Path,
    log: Log,
    *,
    resets: Sequence[str] = ("synth",),
    lanes: int = 1,
    logs: Path | None = None,
) -> dict[str, Any]:
    """Run ``jobs`` in order, skipping those ``state_path`` records as done with the same
    arguments; returns the state (``{name: {"args", "seconds"}}``). A job named in ``resets``
    (the dataset everything else reads) that runs again, e.g. with other sources, forgets every
    other finished job: they rerun (and ``egopose train`` refuses a run folder of the old data,
    asking for another ``--work``) instead of being reported from the old data. ``lanes``: jobs
    at once (module docstring), their logs in ``logs`` (default: beside ``state_path``)."""
    state = read_state(state_path)
    todo = []
    for job in jobs:
        done = state.get(job["name"])
        if done and done.get("args") == job["args"]:
            log(f"[done] {job['name']} ({done['seconds']:.0f} s)")
            continue
        if job["name"] in resets and len(state) > int(done is not None):
            log(f"[{job['name']}] runs again: the jobs recorded after it will rerun")
            state = {}
        todo.append(job)

    def record(job: dict, seconds: float, threads: int | None = None) -> None:
        state[job["name"]] = {"args": job["args"], "seconds": round(seconds, 1)}
        if threads is not None:
            state[job["name"]]["threads"] = threads
        write_json_atomic(state_path, state)

    if lanes > 1:
        _run_lanes(todo, dependencies(jobs), lanes, logs or state_path.parent / "logs", log, record)
        return state
    for job in todo:
        seconds = run_job(job, log)
        record(job, seconds)
        log(f"[{job['name']}] {seconds:.0f} s")
    return state
