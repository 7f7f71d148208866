"""The networks of a trained run, loaded with every upstream run they need, verified.

Design. A ``stage1`` run is stage 1 plus, when it records one, the shape net of its shape run; a
``stage2`` run adds stage 2 on top of its stage-1 run. :func:`load_networks` reads the run, checks
each upstream run with :func:`egopose.runs.folder.verify_upstream` (stage and weights' sha256),
loads every module with :func:`egopose.runs.tensors.load_state_dict_into` and returns them frozen
(eval mode, no gradients) in a :class:`RunNetworks`, with the camera and head-to-camera offset of
the stage-1 run's training data. Training (stage 2 on a stage-1 run), evaluation and streaming all
load runs here. :func:`load_run_shape_net` is the shape net alone, of a shape run or of the shape
run a stage-1 or stage-2 run records (``egopose show mask``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeVar

import torch

from egopose.camera import FisheyeCamera
from egopose.models import ModelConfig, ShapeNet, Stage1, Stage1RNN, Stage2, build_stage1
from egopose.runs.config import MODEL_NAME, RunConfig
from egopose.runs.folder import load_run, read_run_config, verify_upstream
from egopose.runs.tensors import load_state_dict_into

__all__ = [
    "RunNetworks",
    "RunShapeNet",
    "load_networks",
    "load_run_shape_net",
    "load_shape_net",
    "load_stage1",
]

_M = TypeVar("_M", bound=torch.nn.Module)


def _frozen(module: _M, weights: dict[str, torch.Tensor], source: Path) -> _M:
    load_state_dict_into(module, weights, source=source / MODEL_NAME)
    return module.eval().requires_grad_(False)


def load_shape_net(run_dir: Path) -> tuple[ShapeNet, RunConfig]:
    """The trained shape net of a ``shape`` run (eval mode, frozen) and its run config."""
    config, weights = load_run(run_dir, stage="shape")
    net = ShapeNet(config.model_config)
    _frozen(net, weights, Path(run_dir))
    return net, config


def load_stage1(run_dir: Path) -> tuple[Stage1 | Stage1RNN, RunConfig]:
    """The trained stage-1 network of a ``stage1`` run (eval mode, frozen) and its config."""
    config, weights = load_run(run_dir, stage="stage1")
    net = build_stage1(config.model_config)
    _frozen(net, weights, Path(run_dir))
    return net, config


@dataclass(eq=False)
class RunNetworks:
    """The torch networks of a run folder and what is needed around them.

    Attributes:
        run_dir: the run folder.
        stage: ``"stage1"`` or ``"stage2"``.
        cfg1: stage 1's model config (the shape net's is ``shape_net.cfg``).
        shape_net: the trained shape net, or ``None`` (no shape run, or not loaded).
        stage1: :class:`egopose.models.Stage1` or :class:`~egopose.models.Stage1RNN`.
        stage2: :class:`egopose.models.Stage2` for a stage-2 run, else ``None``.
        camera: the training camera (the stage-1 run's dataset camera).
        head_to_camera_m: the stage-1 run's head-to-camera offset.
        weights_sha256: ``{"shape_net" | "stage1" | "stage2": sha256}`` of the loaded weights.
        config: the run's config; stage1_config: its stage-1 run's (the same for a stage-1
            run); ``None`` for networks not loaded from a folder.
    """

    run_dir: Path
    stage: Literal["stage1", "stage2"]
    cfg1: ModelConfig
    shape_net: ShapeNet | None
    stage1: Stage1 | Stage1RNN
    stage2: Stage2 | None
    camera: FisheyeCamera
    head_to_camera_m: tuple[float, float, float]
    weights_sha256: dict[str, str] = field(default_factory=dict)
    config: RunConfig | None = None
    stage1_config: RunConfig | None = None

    @property
    def is_rnn(self) -> bool:
        return self.cfg1.variant == "stage1_rnn"

    @property
    def stage1_dir(self) -> Path:
        """The stage-1 run's folder: ``run_dir`` itself unless this is a stage-2 run."""
        if self.stage == "stage1" or self.config is None:
            return self.run_dir
        ref1 = self.config.upstream_run("stage1")
        assert ref1 is not None, "load_networks verified the stage-1 run of a stage-2 run"
        return ref1.path


def load_networks(run_dir: Path, *, shape_net: bool = True) -> RunNetworks:
    """Load a ``stage2`` run (full model) or a ``stage1`` run with its upstream runs.

    Args:
        run_dir: the run folder.
        shape_net: load the stage-1 run's shape net when it records one (``False``: leave it
            out, e.g. for stage 2 on rendered masks).

    Raises:
        CheckpointError: not a run folder, missing or changed upstream runs.
        ValueError: a run of another stage (a shape run alone has no pose networks).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    stage = config.stage
    if stage != "stage1" and stage != "stage2":
        raise ValueError(f"{run_dir}: a {stage!r} run; want a stage1 or stage2 run")
    if stage == "stage2":
        ref1 = config.upstream_run("stage1")
        verify_upstream(ref1, run_dir, "stage1")
        assert ref1 is not None
        stage1_dir = ref1.path
    else:
        stage1_dir = run_dir
    stage1, s1_config = load_stage1(stage1_dir)
    sha: dict[str, str] = {}
    shape = None
    shape_ref = s1_config.upstream_run("shape")
    if shape_net and shape_ref is not None:
        verify_upstream(shape_ref, stage1_dir, "shape")
        shape, shape_cfg = load_shape_net(shape_ref.path)
        sha["shape_net"] = str(shape_cfg.weights_sha256)
    sha["stage1"] = str(s1_config.weights_sha256)
    stage2 = None
    if stage == "stage2":
        config, weights = load_run(run_dir, stage="stage2")
        stage2 = Stage2(config.model_config)
        _frozen(stage2, weights, run_dir)
        sha["stage2"] = str(config.weights_sha256)
    data = s1_config.require_dataset()
    return RunNetworks(
        run_dir=run_dir,
        stage=stage,
        cfg1=s1_config.model_config,
        shape_net=shape,
        stage1=stage1,
        stage2=stage2,
        camera=data.fisheye,
        head_to_camera_m=data.head_to_camera_m,
        weights_sha256=sha,
        config=config,
        stage1_config=s1_config,
    )


@dataclass(frozen=True, eq=False)
class RunShapeNet:
    """The shape net of a run and the camera its frames must come in.

    Attributes:
        net: the trained shape net (eval mode, frozen); its masks are ``net.cfg.image_size``
            square, the camera scaled to that size.
        camera: the training camera of the run asked for (the stage-1 run's dataset camera for a
            stage-1 or stage-2 run, as :class:`RunNetworks`; the shape run's for a shape run).
        shape_run: the shape run's folder.
    """

    net: ShapeNet
    camera: FisheyeCamera
    shape_run: Path


def load_run_shape_net(run_dir: Path) -> RunShapeNet:
    """The shape net of a ``shape`` run, or of the shape run that a ``stage1`` run (or a
    ``stage2`` run's stage-1 run) was trained on, each upstream run verified by its sha256.

    Raises:
        CheckpointError: not a run folder, missing or changed upstream runs.
        ValueError: a run of another stage, or a stage-1 run trained on rendered masks
            (``--gt-mask``: no shape run recorded).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    if config.stage == "shape":
        net, shape_cfg = load_shape_net(run_dir)
        return RunShapeNet(net, shape_cfg.require_dataset().fisheye, run_dir)
    if config.stage == "stage2":
        ref1 = config.upstream_run("stage1")
        s1_config = verify_upstream(ref1, run_dir, "stage1")
        assert ref1 is not None
        stage1_dir = ref1.path
    elif config.stage == "stage1":
        s1_config, stage1_dir = config, run_dir
    else:
        raise ValueError(f"{run_dir}: a {config.stage!r} run; want a shape, stage1 or stage2 run")
    ref = s1_config.upstream_run("shape")
    if ref is None:
        raise ValueError(
            f"{stage1_dir}: trained on rendered masks (--gt-mask), so it records no shape run; "
            "give the shape run itself"
        )
    verify_upstream(ref, stage1_dir, "shape")
    net, _ = load_shape_net(ref.path)
    return RunShapeNet(net, s1_config.require_dataset().fisheye, ref.path)
