"""The training loop: explicit, bounded by ``max_steps``, seeded, resumable, DDP-ready.

Design. :func:`train` knows nothing about poses: a :class:`TrainTask` supplies the module, the
number of training frames, a batch builder, a loss and a validation pass, and the loop does the
rest in one readable pass (AdamW, the schedule of :func:`egopose.training.schedule.learning_rate`,
gradient clipping, a tqdm bar with loss and ETA, ``metrics.jsonl``, ``metrics.png``, safe
checkpoints via :mod:`egopose.runs.checkpoint`).

Determinism and resume. Everything random in a step is a pure function of ``(seed, step)``:

* the data order (:func:`step_indices`): the global sample stream is a concatenation of epochs,
  each a permutation drawn from ``(seed, epoch)``; step ``k`` takes positions
  ``k·B … (k+1)·B - 1`` of that stream;
* the augmentation draws (:func:`step_mirror_flags`), from ``(seed, step)``;
* torch's global generator (dropout, if a model has any) is reseeded from ``(seed, step, rank)``
  before each step.

Precision. ``TrainConfig.precision="bf16"`` runs each step's ``task.loss`` (the forward pass) under
``torch.autocast`` with bfloat16; the weights, the gradients' accumulation, the optimiser and the
checkpoints stay fp32, so a bf16 run's weights load and run in fp32 like any other.

Batches are built one step ahead, in a background thread, while the current step computes
(:func:`_batches`): a batch is a pure function of ``(seed, step)`` that draws nothing from torch's
global generator, so this changes no number, and the composites, JPEG decoding and resizing of a
shape-net step (numpy, OpenCV and torch kernels that release the GIL) overlap the network's
forward and backward passes instead of adding to them.

The optimiser state is checkpointed exactly, so a run that is killed and rerun with the same
command continues from its last checkpoint and ends with the same weights as an uninterrupted run
(``tests/training/test_loop.py`` asserts bitwise equality on CPU).

Distributed. Under ``torchrun`` (``WORLD_SIZE > 1``) the same entry point initialises a process
group (gloo on CPU, NCCL on CUDA), wraps the module in ``DistributedDataParallel`` and gives rank
``r`` the positions ``r, r + W, …`` of each global batch, so the global batch, and with DDP's
gradient averaging the update, is that of a single process (up to float summation order). Rank 0
alone validates, logs and checkpoints.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Generator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from egopose.atomic import atomic_open, json_dumps
from egopose.runs.checkpoint import (
    latest_checkpoint,
    load_checkpoint,
    publish_checkpoint,
    save_checkpoint,
)
from egopose.runs.config import RunConfig, TrainOutcome
from egopose.runs.folder import check_resumable, read_run_config
from egopose.runs.train_config import TrainConfig
from egopose.training.schedule import learning_rate

__all__ = [
    "DistContext",
    "TrainResult",
    "TrainTask",
    "device_type",
    "init_distributed",
    "plot_metrics",
    "read_metrics",
    "step_indices",
    "step_mirror_flags",
    "train",
]

METRICS_NAME = "metrics.jsonl"
PLOT_NAME = "metrics.png"


@runtime_checkable  # checked at run time under the test suite's jaxtyping/beartype hook
class TrainTask(Protocol):
    """What :func:`train` needs from a stage (the ``*_task`` modules, the baselines' tasks)."""

    # Read-only properties, so a task may hold a narrower module type (Stage1, ShapeNet, ...).
    @property
    def model(self) -> torch.nn.Module:
        """The trainable module (unwrapped); frozen upstream networks live inside the task."""
        ...

    @property
    def num_train(self) -> int:
        """Frames in the training pool (the epoch length)."""
        ...

    @property
    def run_config(self) -> RunConfig:
        """The run's config without ``train``/``code`` (the loop adds them); stored in
        ``config.json`` and checked on resume."""
        ...

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        """The batch of training frames ``indices``, mirrored where ``mirror`` is True."""
        ...

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        """Scalar loss (mean over the batch) and named terms for the log."""
        ...

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        """Metrics on the held-out subjects (``loss`` included)."""
        ...


@dataclass(frozen=True)
class DistContext:
    """This process's place in a (possibly single-process) job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def device_type(device: str | None = None) -> str:
    """The type of the device that trains for a ``--device`` value: ``"cuda"`` for ``cuda`` or
    ``cuda:N``, ``"cpu"`` for ``cpu``; ``None`` picks CUDA where it is available.

    Raises:
        ValueError: another device (the loop trains on CPUs and CUDA GPUs only).
    """
    if device is None:
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cpu":
        return "cpu"
    if device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit()):
        return "cuda"
    raise ValueError(f"device {device!r}: want cpu, cuda or cuda:N")


def init_distributed(device: str | None = None) -> DistContext:
    """Read ``torchrun``'s environment and initialise the process group when ``WORLD_SIZE > 1``.

    Args:
        device: ``"cpu"``, ``"cuda"`` or ``None`` (CUDA when available).
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = device_type(device) == "cuda"
    if use_cuda:
        torch.cuda.set_device(local_rank)
        dev = torch.device("cuda", local_rank)
    else:
        dev = torch.device("cpu")
    if world > 1:
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group(backend="nccl" if use_cuda else "gloo")
        if not use_cuda:
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // world))
    return DistContext(rank=rank, world_size=world, local_rank=local_rank, device=dev)


def _seed_int(*words: int) -> int:
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(1, np.uint64)[0])


def step_indices(seed: int, step: int, batch_size: int, num_frames: int) -> np.ndarray:
    """Frame indices of the global batch of optimiser step ``step`` (a pure function).

    The sample stream is epoch after epoch, each a permutation of ``range(num_frames)`` drawn
    from ``(seed, epoch)``; step ``k`` takes stream positions ``k·B … (k+1)·B - 1``.
    """
    if num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    start = step * batch_size
    positions = np.arange(start, start + batch_size, dtype=np.int64)
    epochs = positions // num_frames
    out = np.empty(batch_size, dtype=np.int64)
    for e in np.unique(epochs):
        perm = np.random.default_rng([seed, 0x5EED, int(e)]).permutation(num_frames)
        sel = epochs == e
        out[sel] = perm[positions[sel] % num_frames]
    return out


def step_mirror_flags(seed: int, step: int, batch_size: int, enabled: bool) -> np.ndarray:
    """Which frames of step ``step``'s global batch are mirrored (probability 1/2)."""
    if not enabled:
        return np.zeros(batch_size, dtype=bool)
    return np.random.default_rng([seed, 0xA06, step]).random(batch_size) < 0.5


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or already finished) run reports."""

    run_dir: Path
    step: int
    resumed_from: int
    train_loss: float
    val: dict[str, float]
    seconds: float
    step_time_s: float


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The lines of ``RUN/metrics.jsonl`` (a last line without its newline, torn by a kill
    while it was appended, is left out)."""
    path = Path(run_dir) / METRICS_NAME
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8")
    whole = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    return [json.loads(line) for line in whole.splitlines() if line]


def _truncate_metrics(run_dir: Path, step: int) -> None:
    """Drop log lines after ``step`` (an interrupted run logged steps it must now redo)."""
    path = Path(run_dir) / METRICS_NAME
    if not path.is_file():
        return
    keep = [m for m in read_metrics(run_dir) if int(m["step"]) <= step]
    with atomic_open(path, "w") as fh:
        fh.write("".join(json_dumps(m) + "\n" for m in keep))


def plot_metrics(run_dir: Path) -> Path:
    """Write ``RUN/metrics.png``: training and validation loss, and every other validation
    metric, against the step (atomic: saved to a temporary file and renamed)."""
    from matplotlib.figure import Figure

    from egopose.viz import save_figure

    lines = read_metrics(run_dir)
    train = [m for m in lines if m["split"] == "train"]
    val = [m for m in lines if m["split"] == "val"]
    extra = sorted({k for m in val for k in m if k not in ("step", "split", "loss", "time_s")})
    fig = Figure(figsize=(11, 4), dpi=90)
    axes = fig.subplots(1, 2)
    ax = axes[0]
    if train:
        ax.plot([m["step"] for m in train], [m["loss"] for m in train], label="train", lw=1)
    if val:
        ax.plot([m["step"] for m in val], [m["loss"] for m in val], "o-", label="val (held-out)")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log" if train and min(m["loss"] for m in train) > 0 else "linear")
    ax.legend()
    ax.grid(alpha=0.3)
    ax = axes[1]
    for k in extra:
        ax.plot([m["step"] for m in val if k in m], [m[k] for m in val if k in m], "o-", label=k)
    ax.set_xlabel("step")
    ax.set_title("validation metrics")
    if extra:
        ax.legend()
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.9, wspace=0.25)
    return save_figure(fig, Path(run_dir) / PLOT_NAME)


def _append_metrics(run_dir: Path, record: Mapping[str, Any]) -> None:
    with open(Path(run_dir) / METRICS_NAME, "a", encoding="utf-8") as fh:
        fh.write(json_dumps(dict(record)) + "\n")


def _all_reduce_mean(values: list[float], ctx: DistContext) -> list[float]:
    if not ctx.distributed:
        return values
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t)
    return (t / ctx.world_size).tolist()


def _barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        import torch.distributed as dist

        dist.barrier()


def _batches(make: Callable[[int], Any], start: int, stop: int) -> Generator[Any, None, None]:
    """``make(step)`` for ``step = start … stop - 1``, each built in a background thread while
    the caller works on the one before (one batch ahead; an error is raised where its batch is
    taken). The thread stops with the generator."""
    from concurrent.futures import ThreadPoolExecutor

    if start >= stop:
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="egopose-batch") as pool:
        pending = pool.submit(make, start)
        for step in range(start + 1, stop + 1):
            batch = pending.result()
            if step < stop:
                pending = pool.submit(make, step)
            yield batch


def train(
    task: TrainTask,
    cfg: TrainConfig,
    run_dir: Path,
    *,
    ctx: DistContext | None = None,
    progress: bool = True,
    on_step: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train ``task.model`` for ``cfg.max_steps`` steps, resuming from ``run_dir`` if it holds a
    checkpoint of the same run.

    Args:
        task: the stage (module, data, loss, validation).
        cfg: the training config.
        run_dir: the run folder (created).
        ctx: the distributed context (default: single process on CPU).
        progress: show a tqdm bar (rank 0).
        on_step: called with the number of finished steps after each step (tests use it to
            simulate a crash).

    Returns:
        A :class:`TrainResult`.

    Raises:
        CheckpointError: the folder holds a different run, or a checkpoint is unusable.
    """
    from tqdm import tqdm

    ctx = DistContext() if ctx is None else ctx
    if cfg.batch_size % ctx.world_size:
        raise ValueError(
            f"TrainConfig.batch_size={cfg.batch_size} does not divide by the world size "
            f"{ctx.world_size}"
        )
    run_dir = Path(run_dir)
    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
    _barrier(ctx)
    t0 = time.perf_counter()
    model = task.model.to(ctx.device)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    from egopose.synthesis.provenance import code_version

    run_config = dataclasses.replace(task.run_config, train=cfg, code=code_version())

    start = 0
    ckpt = latest_checkpoint(run_dir)
    if ckpt is not None and ctx.is_main:
        publish_checkpoint(run_dir, ckpt)  # a kill after its rename left the root stale
    _barrier(ctx)
    if ckpt is not None:
        check_resumable(run_dir, run_config)
        start = load_checkpoint(ckpt, model, optimizer)
    if ctx.is_main:
        _truncate_metrics(run_dir, start)
    _barrier(ctx)

    stepped: torch.nn.Module = model
    if ctx.distributed:
        from torch.nn.parallel import DistributedDataParallel

        stepped = DistributedDataParallel(
            model, device_ids=[ctx.local_rank] if ctx.device.type == "cuda" else None
        )

    last_val: dict[str, float] = {}
    last_loss = math.nan
    step_times: list[float] = []
    bar = tqdm(
        total=cfg.max_steps,
        initial=start,
        desc=f"train {task.run_config.stage}",
        disable=not (progress and ctx.is_main),
        dynamic_ncols=True,
    )

    def checkpoint(step: int, *, validate: bool) -> None:
        nonlocal last_val
        if validate:
            model.eval()
            if ctx.is_main:
                with torch.no_grad():
                    last_val = {k: float(v) for k, v in task.validate(model, ctx.device).items()}
                _append_metrics(
                    run_dir,
                    {"step": step, "split": "val", **last_val, "time_s": time.perf_counter() - t0},
                )
            model.train()
        if ctx.is_main:
            result = TrainOutcome(train_loss=last_loss, val=dict(last_val))
            save_checkpoint(
                run_dir, step, model, optimizer, dataclasses.replace(run_config, result=result)
            )
            if validate:
                plot_metrics(run_dir)
        _barrier(ctx)

    def make_batch(step: int) -> Any:
        indices = step_indices(cfg.seed, step, cfg.batch_size, task.num_train)
        mirror = step_mirror_flags(cfg.seed, step, cfg.batch_size, cfg.mirror)
        return task.train_batch(
            indices[ctx.rank :: ctx.world_size], mirror[ctx.rank :: ctx.world_size], ctx.device
        )

    bf16 = cfg.precision == "bf16"
    model.train()
    batches = _batches(make_batch, start, cfg.max_steps)
    try:
        for step in range(start, cfg.max_steps):
            t_step = time.perf_counter()
            lr = learning_rate(
                step,
                lr=cfg.lr,
                warmup_steps=cfg.warmup_steps,
                max_steps=cfg.max_steps,
                min_lr_ratio=cfg.min_lr_ratio,
            )
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = next(batches)
            torch.manual_seed(_seed_int(cfg.seed, step, ctx.rank))
            with torch.autocast(ctx.device.type, dtype=torch.bfloat16, enabled=bf16):
                loss, terms = task.loss(stepped, batch)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss is {loss.item()} at step {step} ({terms})")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = 0.0
            if cfg.grad_clip:
                grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
            optimizer.step()
            done = step + 1
            step_times.append(time.perf_counter() - t_step)
            if done % cfg.log_every == 0 or done == cfg.max_steps:
                names = sorted(terms)
                reduced = _all_reduce_mean([float(loss.detach()), *(terms[k] for k in names)], ctx)
                last_loss = reduced[0]
                if ctx.is_main:
                    record = {"step": done, "split": "train", "lr": lr, "loss": last_loss}
                    record.update(dict(zip(names, reduced[1:], strict=True)))
                    record.update(
                        grad_norm=grad_norm,
                        step_time_s=float(np.mean(step_times[-cfg.log_every :])),
                        time_s=time.perf_counter() - t0,
                    )
                    _append_metrics(run_dir, record)
                bar.set_postfix(loss=f"{last_loss:.4g}", lr=f"{lr:.2e}", refresh=False)
            bar.update(1)
            if done % cfg.val_every == 0 or done == cfg.max_steps:
                checkpoint(done, validate=True)
            elif cfg.checkpoint_every and done % cfg.checkpoint_every == 0:
                checkpoint(done, validate=False)
            if on_step is not None:
                on_step(done)
    finally:
        batches.close()  # waits for a batch still being built
    bar.close()
    if start >= cfg.max_steps:
        stored = read_run_config(run_dir).result or TrainOutcome()
        last_val, last_loss = dict(stored.val), stored.train_loss
    return TrainResult(
        run_dir=run_dir,
        step=max(start, cfg.max_steps),
        resumed_from=start,
        train_loss=last_loss,
        val=last_val,
        seconds=time.perf_counter() - t0,
        step_time_s=float(np.median(step_times)) if step_times else math.nan,
    )
