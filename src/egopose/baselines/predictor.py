"""Trained baselines as :class:`egopose.evaluation.prediction.Predictor`\\ s.

Design. :func:`load_baseline` reads a baseline run folder (``config.json`` + ``model.safetensors``
written by ``egopose train xr_egopose|pd_egopose|head_only``, checked by checksum) and returns a
:class:`BaselinePredictor`, whose ``predict(dataset, indices)`` builds each frame's input with the
functions training used (:data:`egopose.baselines.tasks.SPECS`): the ground-truth keypoint heat
maps of the frame (xr-egopose, as the paper), the clip of enlarged motion history windows ending
at the frame (pd-egopose), the window of camera poses ending at the frame (HeadOnly). Frames
before a sequence's start repeat its first frame, as in training. Output: body-local keypoints and
head ``f``/``u`` (docs/conventions.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.baselines.common import BaselineConfig
from egopose.baselines.tasks import (
    BASELINE_STAGES,
    SPECS,
    BaselineSpec,
    InputFrames,
    sequence_arrays,
)
from egopose.camera import FisheyeCamera
from egopose.data import SyntheticDataset
from egopose.evaluation.prediction import Prediction
from egopose.runs import MODEL_NAME, CheckpointError, load_run, load_state_dict_into
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["BaselinePredictor", "load_baseline"]


class BaselinePredictor:
    """A baseline network behind the evaluation's predictor interface.

    Args:
        spec: the baseline (:data:`~egopose.baselines.tasks.SPECS`).
        cfg: its network config.
        model: the trained network (set to eval mode here).
        name: the table column (default: ``spec.name``).
        batch_size: frames per forward pass.
        device: where the network runs.
    """

    def __init__(
        self,
        spec: BaselineSpec[Any],
        cfg: BaselineConfig,
        model: torch.nn.Module,
        *,
        name: str | None = None,
        batch_size: int = 256,
        device: str | torch.device = "cpu",
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.spec, self.cfg = spec, cfg
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.name = name or spec.name
        self.batch_size = batch_size
        self.clip = spec.clip(cfg)

    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """Estimates for the flat frame ``indices`` of ``dataset`` (in the order given)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        camera = FisheyeCamera.from_dict(dataset.manifest["camera"])
        kp = np.zeros((len(idx), NUM_KEYPOINTS, 3), np.float32)
        f = np.zeros((len(idx), 3), np.float32)
        u = np.zeros((len(idx), 3), np.float32)
        located = np.array([dataset.locate(int(i)) for i in idx], np.int64).reshape(-1, 2)
        for s in np.unique(located[:, 0]):
            rows = np.flatnonzero(located[:, 0] == s)
            arrays = sequence_arrays(dataset.sequence(int(s)), self.spec, self.cfg)
            for chunk in np.array_split(rows, max(1, -(-len(rows) // self.batch_size))):
                frames = located[chunk, 1]
                zeros = np.zeros(len(chunk), np.int64)
                frames_in = InputFrames(arrays, frames, zeros, np.zeros(len(chunk), bool), camera)
                inputs = self.spec.inputs(self.cfg, frames_in)
                with torch.no_grad():
                    out = self.model(inputs.to(self.device))
                k, fv, uv = out[:3]
                if self.clip > 1:  # the estimate is the clip's last frame
                    k, fv, uv = k[:, -1], fv[:, -1], uv[:, -1]
                kp[chunk], f[chunk], u[chunk] = k.cpu(), fv.cpu(), uv.cpu()
        return Prediction(keypoints=kp, f=f, u=u)


def load_baseline(
    run_dir: Path,
    *,
    name: str | None = None,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
) -> BaselinePredictor:
    """The predictor of a baseline run folder.

    Raises:
        CheckpointError: not a run folder, a run of another stage, or weights that do not match
            the config (checksum, keys, shapes).
    """
    config, weights = load_run(run_dir)
    stage = config.stage
    if stage not in SPECS:
        raise CheckpointError(
            f"{Path(run_dir) / 'config.json'}: a {stage!r} run, want one of "
            f"{', '.join(BASELINE_STAGES)}"
        )
    spec = SPECS[stage]
    cfg = spec.config.from_dict(config.baseline_model)
    model = spec.network(cfg)
    load_state_dict_into(model, weights, source=Path(run_dir) / MODEL_NAME)
    return BaselinePredictor(spec, cfg, model, name=name, batch_size=batch_size, device=device)
