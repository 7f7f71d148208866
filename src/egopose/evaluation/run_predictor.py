"""The paper's methods from ``egopose train`` run folders, as :class:`Predictor`\\ s.

A ``stage2`` run is the full model (stage 1 and the shape net come from the run's recorded
upstream runs); a ``stage1`` run is Stage1 / Stage1RNN / ShapeOnly / MotionOnly / NoHeight /
HandMap by its variant (:func:`method_name`). The run and its upstream runs are loaded and
verified (weights' sha256) by :func:`egopose.runs.networks.load_networks`. Inputs are built as in
training, by the same code: the dataset's frames are read by a
:class:`~egopose.training.data.FramePool` and turned into stage-1 inputs by
:class:`~egopose.training.frame_inputs.PoseInputs`, stage 2's pose volume by
:mod:`egopose.runs.inputs` (the motion history windows of the dataset; the mask from the run's
shape net on the RGB composite, or the rendered mask for a ``--gt-mask`` run; the hand heat maps
from the dataset's ``hand_uv``/``hand_visible``). ``stage1_rnn`` runs over each sequence from its
first frame, in order, carrying the GRU state (causal, like streaming). Fields read: ``rgb``
(shape-net runs), ``mask`` (gt-mask runs), the ``mhi`` columns, hand pixels.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egopose.data import SyntheticDataset
from egopose.evaluation.prediction import Prediction, by_sequence, check_indices
from egopose.models import Stage1RNN
from egopose.runs.config import RunConfig
from egopose.runs.inputs import stage1_camera, volume_input
from egopose.runs.networks import load_networks
from egopose.skeleton.keypoints import NUM_KEYPOINTS
from egopose.training.data import FramePool
from egopose.training.frame_inputs import PoseInputs

__all__ = ["RunPredictor", "method_name"]

_VARIANT_NAMES = {
    "full": "Stage1",
    "stage1_rnn": "Stage1RNN",
    "shape_only": "ShapeOnly",
    "motion_only": "MotionOnly",
    "no_height": "NoHeight",
    "hand_map": "HandMap",
}


def method_name(config: RunConfig) -> str:
    """The paper's name of the method a run config describes.

    ``stage2`` on a ``full`` stage 1 is ``FullModel``; a ``stage1`` run is named by its variant
    (``Stage1``, ``Stage1RNN``, ``ShapeOnly``, ``MotionOnly``, ``NoHeight``, ``HandMap``); stage 2
    on another variant is ``<variant name>+Stage2``. A run trained on the rendered masks
    (``--gt-mask``) gets ``-gtmask`` appended.
    """
    stage, variant = config.stage, config.variant
    if stage not in ("stage1", "stage2") or variant not in _VARIANT_NAMES:
        raise ValueError(
            f"run config: stage {stage!r}, variant {variant!r}; want a stage1 or stage2 run of "
            f"a variant in {', '.join(_VARIANT_NAMES)}"
        )
    if stage == "stage2":
        name = "FullModel" if variant == "full" else f"{_VARIANT_NAMES[variant]}+Stage2"
    else:
        name = _VARIANT_NAMES[variant]
    return name + ("-gtmask" if config.mask_source == "gt" else "")


class RunPredictor:
    """A trained ``stage1`` or ``stage2`` run folder as a :class:`Predictor` (module docstring).

    Args:
        run_dir: the run folder (``config.json`` + ``model.safetensors``).
        name: the column name; default :func:`method_name` of the run config.
        batch_size: frames per forward pass (``stage1_rnn``: frames per GRU chunk).
        progress: show a progress bar over the batches.
        mask_cache: a dict shared by the predictors of one evaluation: runs on the same shape
            run then compute each frame's predicted mask once (keyed by the shape weights).

    Raises:
        CheckpointError: the folder is not a run, its upstream runs are missing, or their
            weights are not the ones the run was trained on.
        ValueError: a run of another stage (a shape run alone is no method).
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        name: str | None = None,
        batch_size: int = 64,
        progress: bool = False,
        mask_cache: dict[str, Any] | None = None,
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.run_dir = Path(run_dir)
        self.nets = load_networks(self.run_dir)
        assert self.nets.config is not None and self.nets.stage1_config is not None
        self.config: RunConfig = self.nets.config
        self.stage1_config: RunConfig = self.nets.stage1_config
        self.name = name or method_name(self.config)
        self.batch_size = batch_size
        self.progress = progress
        self.stage = self.config.stage
        self.cfg1 = self.nets.cfg1
        self.stage1_dir = self.nets.stage1_dir
        shape_ref = self.stage1_config.upstream_run("shape")
        self.shape_dir = None if shape_ref is None else shape_ref.path
        self.shape_sha256 = None if shape_ref is None else shape_ref.sha256
        self.mask_source = self.config.mask_source
        self.mask_cache = mask_cache
        self._inputs: PoseInputs | None = None

    # -- what the run reads ------------------------------------------------------------
    @property
    def _needs_mask(self) -> bool:
        return self.stage == "stage2" or (self.cfg1.uses_shape and self.cfg1.variant != "hand_map")

    @property
    def fields(self) -> tuple[str, ...]:
        """The per-pixel dataset fields the run's inputs need."""
        if self._needs_mask:
            return {"gt": ("mask",), "shape_net": ("rgb",)}.get(self.mask_source or "", ())
        return ()

    def source(self) -> dict[str, Any]:
        """Provenance recorded with the results: the run folders and their weights."""
        out: dict[str, Any] = {
            "kind": "run",
            "run": str(self.run_dir.resolve()),
            "stage": self.stage,
            "variant": self.cfg1.variant,
            "mask_source": self.mask_source,
            "weights_sha256": self.config.weights_sha256,
        }
        if self.stage == "stage2":
            out["stage1_run"] = str(Path(self.stage1_dir).resolve())
        if self.shape_dir is not None:
            out["shape_run"] = str(Path(self.shape_dir).resolve())
        return out

    def _check_camera(self, dataset: SyntheticDataset) -> None:
        want = dict(self.config.require_dataset().camera)
        have = dataset.manifest["camera"]
        if want != have:
            raise ValueError(
                f"{self.run_dir}: trained for camera {want}, the dataset's is {have}; the "
                "shape net and the pose volume only hold for the camera they were trained on"
            )

    def _pool(self, dataset: SyntheticDataset, seqs: Sequence[int]) -> FramePool:
        ids = [dataset.records[s]["id"] for s in seqs]
        key = hashlib.sha1(
            "|".join([*map(str, dataset.roots), dataset.side, *ids]).encode()
        ).hexdigest()[:16]
        window = self.cfg1.mhi_window if self.cfg1.uses_motion else None
        return FramePool(
            dataset,
            ids,
            fields=self.fields,
            window=window,
            name=f"eval:{key}",
            attitude=self.cfg1.has_attitude,
        )

    def _pose_inputs(self, camera: Any) -> PoseInputs:
        if self._inputs is None:
            source = self.mask_source if self._needs_mask else None
            shape_net = self.nets.shape_net if source == "shape_net" else None
            if source == "shape_net" and shape_net is None:
                raise ValueError(f"{self.stage1_dir}: mask source 'shape_net' but no shape run")
            inputs = PoseInputs(
                self.cfg1,
                camera,
                self.stage1_config.require_dataset().head_to_camera_m,
                mask_source=source,
                shape_net=shape_net,
            )
            # The evaluation's shared memo of shape-net masks (a pure function of the frame and
            # the shape weights).
            if self.mask_cache is not None and source == "shape_net" and self.shape_sha256:
                inputs._masks = self.mask_cache.setdefault(self.shape_sha256, inputs._masks)
            self._inputs = inputs
        return self._inputs

    # -- prediction ----------------------------------------------------------------------
    def predict(self, dataset: SyntheticDataset, indices: np.ndarray) -> Prediction:
        """Estimates for the flat frame ``indices`` of ``dataset`` (module docstring)."""
        from tqdm.auto import tqdm

        self._check_camera(dataset)
        idx = check_indices(dataset, indices)
        n = len(idx)
        kp, f, u = np.zeros((n, NUM_KEYPOINTS, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        if n == 0:
            return Prediction(kp, f, u)
        groups = by_sequence(dataset, idx)
        seqs = list(groups)
        pool = self._pool(dataset, seqs)
        starts = np.asarray(dataset._starts)
        counts = [int(dataset.records[s]["frames"]) for s in seqs]
        pool_start = dict(zip(seqs, np.concatenate([[0], np.cumsum(counts)])[:-1], strict=True))
        rnn = self.stage == "stage1" and self.cfg1.variant == "stage1_rnn"
        if rnn:
            total = sum(int((idx[p] - starts[s]).max()) + 1 for s, p in groups.items())
        else:
            total = n
        bar = tqdm(total=total, desc=self.name, unit="frame", disable=not self.progress)
        with torch.no_grad(), bar:
            if rnn:
                for s, pos in groups.items():
                    local = idx[pos] - starts[s]
                    seq = self._rnn_sequence(pool, int(pool_start[s]), int(local.max()) + 1, bar)
                    kp[pos], f[pos], u[pos] = (o[local] for o in seq)
            else:
                pool_idx = np.concatenate(
                    [idx[p] - starts[s] + pool_start[s] for s, p in groups.items()]
                )
                order = np.concatenate(list(groups.values()))
                for a in range(0, n, self.batch_size):
                    rows = pool_idx[a : a + self.batch_size]
                    out = self._batch(pool, rows)
                    pos = order[a : a + self.batch_size]
                    kp[pos], f[pos], u[pos] = out
                    bar.update(len(rows))
        return Prediction(kp, f, u)

    def _batch(self, pool: FramePool, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        inputs = self._pose_inputs(pool.camera)
        frames = pool.batch(rows, np.zeros(len(rows), bool), rgb=inputs.needs_rgb)
        pb = inputs.build(frames, 1, pool.width)
        out = self.nets.stage1(pb.mhi, pb.shape_input)
        kp, f, u = out.keypoints, out.f, out.u
        if self.nets.stage2 is not None:
            assert pb.mask is not None
            R, p = stage1_camera(kp, f, u, inputs.head_to_camera_m)
            volume = volume_input(pb.mask, R, p, inputs.mask_camera, self.nets.stage2.cfg)
            kp = self.nets.stage2(volume, out.motion_feature, kp)
        return kp.double().numpy(), f.double().numpy(), u.double().numpy()

    def _rnn_sequence(self, pool: FramePool, first: int, length: int, bar: Any) -> list[np.ndarray]:
        """Stage1RNN over pool frames ``first … first + length - 1`` in order, carrying the
        GRU state across chunks of ``batch_size`` frames."""
        inputs = self._pose_inputs(pool.camera)
        stage1 = self.nets.stage1
        assert isinstance(stage1, Stage1RNN)
        hidden = None
        parts: list[tuple[np.ndarray, ...]] = []
        for a in range(0, length, self.batch_size):
            rows = np.arange(first + a, first + min(a + self.batch_size, length))
            pb = inputs.build(pool.batch(rows), 1, pool.width)
            assert pb.mhi is not None and pb.shape_input is not None  # both branches
            out, hidden = stage1.forward_with_state(pb.mhi[None], pb.shape_input[None], hidden)
            parts.append(tuple(t[0].double().numpy() for t in (out.keypoints, out.f, out.u)))
            bar.update(len(rows))
        return [np.concatenate([p[k] for p in parts]) for k in range(3)]
