"""Running a build's sequences: in-process, or in a spawn pool of worker processes.

Design. A :class:`SequenceTask` is everything one sequence needs (its source, the config, the
backend, its file, its config hash and the file's sha256 as the previous manifest recorded it); it
pickles, so a ``spawn`` pool can run it. :func:`run_task` keeps a sequence file whose
``config_hash`` matches and that passes :func:`~egopose.synthesis.integrity.check_sequence_file`
(its sha256 against the recorded one; without one, its structure and every member's CRC), and
otherwise renders and writes it (atomically); it returns the sequence's manifest record (with the
file's sha256 and size), the reason it was skipped, or, when the file cannot be written (disk
full), a ``write_error`` naming the file; the previous file is then untouched. A file rebuilt
because it was damaged is named in the result's ``damaged``. :func:`iter_results` yields the
results in task order; a pool starts the costliest tasks first (longest processing time first), so
that no worker is left rendering one long sequence alone at the end. Every process renders with one
thread in each native pool (torch, OpenBLAS, OpenCV: :mod:`egopose.synthesis.threads`; the
in-process path too, for the time of the build), so float reductions, and therefore the bytes
written, do not depend on the number of workers, and no worker's threads compete with the others
for the cores.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from egopose.synthesis import storage
from egopose.synthesis.backend import SynthBackend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.integrity import check_sequence_file, file_digest
from egopose.synthesis.provenance import manifest_record
from egopose.synthesis.sequence import SkipSequence, synthesize_sequence
from egopose.synthesis.sources import SequenceSource
from egopose.synthesis.threads import single_threaded, use_one_thread

__all__ = ["SequenceTask", "iter_results", "run_task"]


@dataclass(frozen=True)
class SequenceTask:
    """One sequence to build: ``path`` is its file, ``config_hash`` what that file must record,
    ``file_sha256`` its hash in the previous manifest (``None``: not recorded there)."""

    src: SequenceSource
    config: SynthConfig
    backend: SynthBackend
    path: Path
    config_hash: str
    file_sha256: str | None = None


def _existing(task: SequenceTask) -> tuple[dict[str, Any] | None, str | None]:
    """``(manifest record, None)`` when the task's file exists with the task's config hash and
    is undamaged; ``(None, what is wrong)`` when it exists damaged; ``(None, None)`` when it is
    missing or holds other content (it is rebuilt either way)."""
    if not task.path.is_file():
        return None, None
    meta = storage.read_sequence_meta(task.path)
    if meta is not None and meta.get("config_hash") != task.config_hash:
        return None, None
    size = (task.config.image_size, task.config.image_size)
    check = check_sequence_file(
        task.path, sha256=task.file_sha256, config_hash=task.config_hash, image_size=size
    )
    if not check.ok or check.frames is None or check.sha256 is None or check.nbytes is None:
        return None, "; ".join(check.problems) or "unreadable"
    digest = (check.sha256, check.nbytes)
    loaded = check.meta.get("loaded_frames") if check.meta is not None else None
    loaded = loaded if isinstance(loaded, int) else None  # files of builds before strides
    record = manifest_record(task.src, check.frames, task.path, task.config_hash, digest, loaded)
    return record, None


def run_task(task: SequenceTask, progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Build (or reuse) one sequence; returns its manifest record, or ``{"skipped": reason}``."""
    done, damage = _existing(task)
    if done is not None:
        return {**done, "reused": True}
    try:
        arrays, meta = synthesize_sequence(task.src, task.config, task.backend, progress=progress)
    except SkipSequence as exc:
        return {"id": task.src.id, "source": task.src.source, "skipped": str(exc)}
    meta["config_hash"] = task.config_hash
    try:
        storage.write_sequence(task.path, arrays, meta)
        digest = file_digest(task.path)
    except OSError as exc:
        return {"id": task.src.id, "write_error": f"{task.path}: could not write: {_reason(exc)}"}
    return {
        **manifest_record(
            task.src, meta["num_frames"], task.path, task.config_hash, digest, meta["loaded_frames"]
        ),
        "reused": False,
        **({"damaged": damage} if damage else {}),
    }


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _init_worker() -> None:
    use_one_thread()


def _run_indexed(item: tuple[int, SequenceTask]) -> tuple[int, dict[str, Any]]:
    return item[0], run_task(item[1])


def iter_results(
    tasks: list[SequenceTask],
    workers: int,
    bar: Any,
    cost: Sequence[int] | None = None,
    urgent: Callable[[dict[str, Any]], bool] | None = None,
) -> Iterator[tuple[SequenceTask, dict[str, Any]]]:
    """``(task, run_task(task))`` in task order, with ``workers`` spawn processes (1: here);
    ``bar`` (a tqdm bar) advances by every frame rendered, kept or skipped. With a pool, the
    tasks start in decreasing ``cost`` (e.g. their frames; default: task order) and their
    results are held back until every earlier task's result has been yielded, except those
    ``urgent`` marks (an error the caller stops on), which are yielded as soon as they come."""
    if workers <= 1 or len(tasks) <= 1:
        with single_threaded():
            for task in tasks:
                result = run_task(task, progress=bar.update)
                if result.get("reused") or "skipped" in result:
                    bar.update(result.get("frames", 0))
                yield task, result
        return
    ctx = multiprocessing.get_context("spawn")
    # Scripts that call build_dataset(workers > 1) need an ``if __name__ == "__main__":`` guard.
    if cost is not None and len(cost) != len(tasks):
        raise ValueError(f"cost has {len(cost)} entries for {len(tasks)} tasks")
    order = sorted(range(len(tasks)), key=lambda i: -cost[i]) if cost is not None else None
    items = [(i, tasks[i]) for i in (order if order is not None else range(len(tasks)))]
    done: dict[int, dict[str, Any] | None] = {}
    next_index = 0
    with ctx.Pool(workers, initializer=_init_worker) as pool:
        for index, result in pool.imap_unordered(_run_indexed, items):
            bar.update(result.get("frames", 0))
            if urgent is not None and urgent(result):
                yield tasks[index], result
                done[index] = None  # given already: the ordered ones after it go on
            else:
                done[index] = result
            while next_index in done:
                held = done.pop(next_index)
                if held is not None:
                    yield tasks[next_index], held
                next_index += 1
