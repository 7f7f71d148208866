"""A tiny regression task for the loop's tests (module level so spawned processes import it)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.runs import RunConfig, TrainConfig
from egopose.training.loop import init_distributed, train


class TinyTask:
    """``y = A x + noise`` with a two-layer MLP (dropout included, to exercise step seeding)."""

    def __init__(self, n: int = 40, seed: int = 0, hidden: int = 8) -> None:
        rng = np.random.default_rng(123)
        self.x = torch.from_numpy(rng.normal(size=(n, 4)).astype(np.float32))
        A = rng.normal(size=(4, 3)).astype(np.float32)
        self.y = self.x @ torch.from_numpy(A) + 0.01 * torch.from_numpy(
            rng.normal(size=(n, 3)).astype(np.float32)
        )
        torch.manual_seed(seed)
        self.model = torch.nn.Sequential(
            torch.nn.Linear(4, hidden), torch.nn.Tanh(), torch.nn.Dropout(0.1),
            torch.nn.Linear(hidden, 3),
        )  # fmt: skip
        self.num_train = n - 8
        # A run config of a baseline's kind: its model config is a plain mapping.
        self.run_config = RunConfig(stage="head_only", model={"hidden": hidden})

    def train_batch(self, indices: np.ndarray, mirror: np.ndarray, device: torch.device) -> Any:
        # The task is linear, so its "mirror" x -> -x, y -> -y is an exact symmetry.
        sign = 1.0 - 2.0 * torch.from_numpy(mirror).float()[:, None]
        x = self.x[torch.from_numpy(indices)] * sign
        y = self.y[torch.from_numpy(indices)] * sign
        return x.to(device), y.to(device)

    def loss(self, model: torch.nn.Module, batch: Any) -> tuple[torch.Tensor, dict[str, float]]:
        x, y = batch
        err = (model(x) - y).abs().sum(-1).mean()
        return err, {"l1": float(err.detach())}

    def validate(self, model: torch.nn.Module, device: torch.device) -> dict[str, float]:
        x, y = self.x[self.num_train :].to(device), self.y[self.num_train :].to(device)
        with torch.no_grad():
            return {"loss": float((model(x) - y).abs().sum(-1).mean()), "rmse": 0.0}


def tiny_config(**kw: Any) -> TrainConfig:
    base = dict(stage="stage1", max_steps=12, batch_size=8, lr=5e-2, warmup_steps=2,
                val_every=6, checkpoint_every=4, log_every=2, seed=5, mirror=True)  # fmt: skip
    base.update(kw)
    return TrainConfig(**base)


def ddp_worker(rank: int, world: int, port: int, run_dir: str) -> None:
    os.environ.update(
        RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port),
    )  # fmt: skip
    import torch.distributed as dist

    ctx = init_distributed("cpu")
    try:
        task = TinyTask()
        task.model[2].p = 0.0  # dropout differs per rank; off for the single-process comparison
        train(task, tiny_config(mirror=False), Path(run_dir), ctx=ctx, progress=False)
    finally:
        dist.destroy_process_group()
