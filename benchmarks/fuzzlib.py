"""Fuzzing machinery for the readers of user files, shared by ``benchmarks/fuzz.py`` (thousands of
cases) and ``tests/fuzz/`` (a bounded number per reader).

Design. Each reader has a valid **seed** file made in code (:data:`READERS`; the seeds are in
``fuzz_seeds.py``), a **read** function and a **plausibility check** of what it returns. A case
is the seed after one to three seeded mutations (``fuzz_mutations.mutate``: byte flips,
deletions, insertions, truncation, line duplication/deletion/swaps, number tokens replaced by
nan/inf/huge/negative/empty values, and, for JSON seeds, structure-aware mutations: a key
dropped, a value of the wrong type, nested garbage, deep nesting, huge integers). Case ``i`` of
reader ``r`` with seed ``s`` is fully determined by ``random.Random(f"{s}:{r}:{i}")``, so any
reported case can be replayed with :func:`run_case`.

Each case ends in one of:

* ``clear``: the reader raised its own egopose error class (a ``ValueError`` subclass:
  :class:`BVHError`, :class:`AsfAmcError` (ASF and AMC), :class:`TrajectoryError`,
  :class:`CameraFileError`, :class:`CheckpointError`, :class:`DatasetError`) and the message
  names the file (its folder path appears in it);
* ``accepted``: the reader returned, and the result passed the reader's plausibility check
  (finite arrays, sane sizes); a check may attach a *note* (why an odd but finite result is
  accepted by design), counted in ``notes``;
* ``implausible``: accepted, but the check failed (a failure);
* ``traceback``: any other exception, or the reader's class without the file in its message;
* ``hang``: the case ran over :data:`CASE_TIMEOUT_S` (``signal.setitimer``; main thread only).
"""

from __future__ import annotations

import math
import random
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import json_dumps
from egopose.data.manifest import DatasetError, load_manifest
from egopose.device.camera_file import CameraFileError, read_camera_json
from egopose.device.readers import read_trajectory
from egopose.device.trajectory import TrajectoryError
from egopose.runs.folder import read_run_config
from egopose.runs.tensors import CheckpointError
from egopose.skeleton.amc_reader import load_amc
from egopose.skeleton.asf_reader import AsfAmcError, parse_asf, read_asf
from egopose.skeleton.bvh_header import BVHError
from egopose.skeleton.bvh_reader import load_bvh

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fuzz_seeds as seeds  # noqa: E402
from fuzz_mutations import mutate  # noqa: E402

CASE_TIMEOUT_S = 2.0
OUTCOMES = ("clear", "accepted", "implausible", "traceback", "hang")


# -- readers -----------------------------------------------------------------------------------


def _finite(*arrays: Any) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=np.float64))) for a in arrays)


def _check_motion(m: Any) -> str | None:
    if not _finite(m.local_rotations, m.local_translations_m, m.skeleton.offsets_m):
        return "non-finite motion"
    if not (math.isfinite(m.fps) and m.fps > 0) or m.local_rotations.shape[0] < 1:
        return f"fps {m.fps} or {m.local_rotations.shape[0]} frames"
    if np.abs(m.local_translations_m).max() > 1e3:
        return "note: lengths over 1 km (finite; the reader bounds speed, not size)"
    return None


def _check_trajectory(t: Any) -> str | None:
    if not _finite(t.timestamps_s, t.Ts_world_cam) or t.num_frames < 1:
        return "non-finite or empty trajectory"
    if not np.all(np.diff(t.timestamps_s) > 0):
        return "timestamps do not increase"
    R = t.Ts_world_cam[:, :3, :3]
    if not np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-5):
        return "rotations are not orthonormal"
    if np.abs(t.Ts_world_cam[:, :3, 3]).max() > 1e6 or t.timestamps_s[-1] - t.timestamps_s[0] > 1e7:
        return "note: positions over 1e6 or a span over 1e7 s (finite; no bound by design)"
    return None


def _check_camera(c: Any) -> str | None:
    vals = [c.fx, c.fy, c.cx, c.cy, *c.k, c.fov_deg]
    if not _finite(vals):
        return f"non-finite intrinsics {vals}"
    if not (0 < c.width <= 100_000 and 0 < c.height <= 100_000):
        return f"image size {c.width}x{c.height}"
    if not (c.fx > 0 and c.fy > 0 and 0 < c.fov_deg <= 360):
        return f"fx {c.fx} fy {c.fy} fov {c.fov_deg}"
    return None


def _check_run_config(c: Any) -> str | None:
    json_dumps(c.to_dict())  # must serialise back
    if c.step is not None and c.step < 0:
        return f"step {c.step} < 0"
    return None


def _check_manifest(result: Any) -> str | None:
    merged, ordered = result
    if merged["totals"]["sequences"] != len(ordered):
        return "totals disagree with the sequences"
    if any(rec["frames"] < 0 for _, rec in ordered):
        return "negative frame count"
    if merged["totals"]["frames"] > 10**9:
        return "note: frame counts over 1e9 (the files are checked by egopose check, not here)"
    return None


def _check_asf(a: Any) -> str | None:
    if not _finite(a.offsets, a.root_C, *[b.C for b in a.bones]) or a.num_joints < 2:
        return "non-finite skeleton or no bones"
    Cs = np.array([b.C for b in a.bones])
    if not np.allclose(Cs @ np.swapaxes(Cs, -1, -2), np.eye(3), atol=1e-9):
        return "bone axes are not rotations"
    if not (math.isfinite(a.units_to_m) and a.units_to_m > 0):
        return f"units_to_m {a.units_to_m}"
    if np.abs(a.offsets * a.units_to_m).max() > 1e3:
        return "note: lengths over 1 km (finite; no bound on size by design)"
    return None


def _read_bvh(path: Path) -> Any:
    return load_bvh(path)


def _read_asf(path: Path) -> Any:
    return read_asf(path)


def _read_amc(path: Path) -> Any:
    # the AMC is mutated, its skeleton is the seed ASF (fuzzed on its own as "asf")
    return load_amc(path, parse_asf(seeds.asf_seed(), "seed.asf"))


def _trajectory_reader(fmt: str) -> Callable[[Path], Any]:
    def read(path: Path) -> Any:
        kwargs: dict[str, Any] = {"fps": 30.0} if fmt == "colmap" else {}
        return read_trajectory(path, fmt, **kwargs)  # type: ignore[arg-type]

    return read


def _read_camera(path: Path) -> Any:
    return read_camera_json(path)


def _read_run_config(path: Path) -> Any:
    return read_run_config(path.parent)


def _read_manifest(path: Path) -> Any:
    return load_manifest(path.parent)


def _errors(name: str) -> tuple[type[BaseException], ...]:
    """The reader's own error classes (a clear error is one of these naming the file)."""
    if name == "bvh":
        return (BVHError,)
    if name in ("asf", "amc"):
        return (AsfAmcError,)
    if name in ("tum", "aria", "euroc", "colmap"):
        return (TrajectoryError,)
    return {"camera_json": (CameraFileError,), "run_config": (CheckpointError,)}.get(
        name, (DatasetError,)
    )


@dataclass(frozen=True)
class Reader:
    """One reader under fuzzing: its seed, the file name it reads, and how to check a result."""

    name: str
    filename: str
    seed: Callable[[], str]
    read: Callable[[Path], Any]
    check: Callable[[Any], str | None]
    is_json: bool = False


_TRAJECTORY = _check_trajectory
READERS: dict[str, Reader] = {
    r.name: r
    for r in (
        Reader("bvh", "clip.bvh", seeds.bvh_seed, _read_bvh, _check_motion),
        Reader("asf", "skeleton.asf", seeds.asf_seed, _read_asf, _check_asf),
        Reader("amc", "clip_001_120.amc", seeds.amc_seed, _read_amc, _check_motion),
        Reader("tum", "traj.txt", seeds.tum_seed, _trajectory_reader("tum"), _TRAJECTORY),
        Reader("aria", "closed_loop_trajectory.csv", seeds.aria_seed, _trajectory_reader("aria"),
               _TRAJECTORY),
        Reader("euroc", "data.csv", seeds.euroc_seed, _trajectory_reader("euroc"), _TRAJECTORY),
        Reader("colmap", "images.txt", seeds.colmap_seed, _trajectory_reader("colmap"),
               _TRAJECTORY),
        Reader("camera_json", "camera.json", seeds.camera_seed, _read_camera, _check_camera, True),
        Reader("run_config", "config.json", seeds.run_config_seed, _read_run_config,
               _check_run_config, True),
        Reader("manifest", "manifest.json", seeds.manifest_seed, _read_manifest, _check_manifest,
               True),
    )
}  # fmt: skip


# -- mutations ---------------------------------------------------------------------------------
# -- running -----------------------------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the timer; a BaseException so that a reader's ``except Exception`` lets it by."""


def _alarm(signum: int, frame: Any) -> None:
    raise _Hang


@dataclass
class CaseResult:
    reader: str
    index: int
    mutations: list[str]
    outcome: str
    detail: str = ""
    seconds: float = 0.0


@dataclass
class ReaderSummary:
    cases: int = 0
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))
    notes: dict[str, int] = field(default_factory=dict)
    failures: list[CaseResult] = field(default_factory=list)
    max_case_s: float = 0.0


def classify(reader: Reader, path: Path, call: Callable[[], Any]) -> tuple[str, str]:
    """``(outcome, detail)`` of one call of a reader on ``path`` (module docstring)."""
    old = signal.signal(signal.SIGALRM, _alarm)
    start = time.monotonic()
    outer = signal.setitimer(signal.ITIMER_REAL, CASE_TIMEOUT_S)  # e.g. pytest-timeout's
    try:
        try:
            result = call()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old)
            if outer[0] > 0:  # give the outer timer back what is left of it
                left = max(outer[0] - (time.monotonic() - start), 1e-3)
                signal.setitimer(signal.ITIMER_REAL, left, outer[1])
        problem = reader.check(result)
    except _Hang:
        return "hang", f"over {CASE_TIMEOUT_S} s"
    except _errors(reader.name) as exc:
        if str(path.parent) not in str(exc):
            return "traceback", f"{type(exc).__name__} without the file: {exc}"[:500]
        return "clear", str(exc)[:300]
    except Exception as exc:  # noqa: BLE001 - anything else is a failure to report
        tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
        return "traceback", f"{type(exc).__name__}: {str(exc)[:300]}\n{''.join(tb[-3:])}"[:1500]
    if problem is not None and not problem.startswith("note: "):
        return "implausible", problem
    return "accepted", (problem or "")[6:]


def run_case(reader: Reader, index: int, seed: int, workdir: Path) -> CaseResult:
    """Case ``index`` of ``reader`` under fuzz seed ``seed``, in a fresh folder of ``workdir``."""
    rng = random.Random(f"{seed}:{reader.name}:{index}")
    data, names = mutate(rng, reader.seed().encode(), reader.is_json)
    folder = workdir / f"{reader.name}_{index}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / reader.filename
    path.write_bytes(data)
    start = time.perf_counter()
    outcome, detail = classify(reader, path, lambda: reader.read(path))
    seconds = time.perf_counter() - start
    path.unlink()
    folder.rmdir()
    return CaseResult(reader.name, index, names, outcome, detail, seconds)


def fuzz_reader(reader: Reader, cases: int, seed: int = 0) -> ReaderSummary:
    """Run ``cases`` cases of ``reader``; failures (implausible, traceback, hang) are kept."""
    summary = ReaderSummary()
    with tempfile.TemporaryDirectory(prefix=f"fuzz_{reader.name}_") as tmp:
        for i in range(cases):
            res = run_case(reader, i, seed, Path(tmp))
            summary.cases += 1
            summary.counts[res.outcome] += 1
            summary.max_case_s = max(summary.max_case_s, res.seconds)
            if res.outcome in ("implausible", "traceback", "hang"):
                summary.failures.append(res)
            elif res.detail and res.outcome == "accepted":
                summary.notes[res.detail] = summary.notes.get(res.detail, 0) + 1
    return summary


def check_seed(reader: Reader) -> tuple[str, str]:
    """The outcome of the unmutated seed (must be ``accepted``)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / reader.filename
        path.write_text(reader.seed(), encoding="utf-8")
        return classify(reader, path, lambda: reader.read(path))
