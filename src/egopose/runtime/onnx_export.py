"""ONNX export of a run's networks and the onnxruntime backend of the streaming estimator.

Design. Every network of a run is exported on its own with ``torch.onnx.export`` (the
``torch.export``-based exporter), so the pure functions between them — mask thresholding and
downsampling, the motion history image, the camera from the head pose and the pose volume — stay
the same numpy/torch code for both backends (:mod:`egopose.runtime.streaming`):

========== ======================================== =========================================
file        inputs                                    outputs
========== ======================================== =========================================
shape_net   ``rgb (B, 3, n, n)`` in [0, 1]           ``logits (B, 1, n, n)``
stage1      ``mhi (B, 13, W)``, ``shape_input         ``keypoints (B, 17, 3)``, ``f``, ``u``
            (B, C, S, S)`` (those the variant uses)   ``(B, 3)``, ``motion_feature (B, D)``
stage2      ``volume (B, 1, V, V, V)``,               ``keypoints (B, 17, 3)``
            ``motion_feature``, ``kp_stage1``
========== ======================================== =========================================

The batch axis is dynamic. The ``stage1_rnn`` variant's graph takes one frame of one stream,
``(1, 1, ...)``, plus ``hidden (1, 1, H)`` and also returns ``hidden_out``. ``export.json`` in
the output folder records the files, their input and output names, the run and the sha256 of the
weights each graph was made from; :class:`OnnxNetworks` refuses a folder made from other weights.
Geometry conventions: docs/conventions.md.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import shutil
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from egopose.atomic import staged_dir, write_json_atomic
from egopose.models import Stage1, Stage1RNN
from egopose.runs.networks import RunNetworks
from egopose.runtime.backends import load_run_networks
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "EXPORT_MANIFEST",
    "GraphSpec",
    "OnnxNetworks",
    "compare_with_torch",
    "example_inputs",
    "export_networks",
    "export_run",
    "graph_specs",
    "open_session",
]

EXPORT_MANIFEST = "export.json"
EXPORT_FORMAT = "egopose-onnx"
OPSET = 18


class _Stage1Graph(nn.Module):
    """Stage 1 with only the inputs its variant uses, and plain tuple outputs."""

    def __init__(self, net: Stage1 | Stage1RNN, inputs: tuple[str, ...]) -> None:
        super().__init__()
        self.net = net
        self.inputs = inputs

    def forward(self, *args: Tensor) -> tuple[Tensor, ...]:
        named = dict(zip(self.inputs, args, strict=True))
        if isinstance(self.net, Stage1RNN):
            out, hidden = self.net.forward_with_state(
                named["mhi"], named["shape_input"], named["hidden"]
            )
            assert out.motion_feature is not None  # stage1_rnn has both branches
            return out.keypoints, out.f, out.u, out.motion_feature, hidden
        out = self.net(named.get("mhi"), named.get("shape_input"))
        outs = (out.keypoints, out.f, out.u)
        return outs if out.motion_feature is None else (*outs, out.motion_feature)


class _Stage2Graph(nn.Module):
    def __init__(self, net: nn.Module, uses_motion: bool) -> None:
        super().__init__()
        self.net = net
        self.uses_motion = uses_motion

    def forward(self, *args: Tensor) -> Tensor:
        if self.uses_motion:
            volume, mf, kp = args
        else:
            (volume, kp), mf = args, None
        return self.net(volume, mf, kp)


class GraphSpec:
    """One network to export: the module, its input and output names, an example input."""

    def __init__(
        self,
        name: str,
        module: nn.Module,
        inputs: dict[str, Tensor],
        outputs: tuple[str, ...],
        dynamic_batch: bool,
    ) -> None:
        self.name = name
        self.module = module
        self.inputs = inputs
        self.outputs = outputs
        self.dynamic_batch = dynamic_batch

    @property
    def file(self) -> str:
        return f"{self.name}.onnx"


def example_inputs(
    nets: RunNetworks, batch: int = 1, seed: int = 0
) -> dict[str, dict[str, Tensor]]:
    """Random inputs of every network of ``nets`` (float32; ``stage1_rnn`` always batch 1).

    RGB uniform in [0, 1], binary volumes, shape inputs uniform in [0, 1], the rest normal.
    """
    cfg = nets.cfg1
    g = torch.Generator().manual_seed(seed)
    out: dict[str, dict[str, Tensor]] = {}
    if nets.shape_net is not None:
        n = nets.shape_net.cfg.image_size
        out["shape_net"] = {"rgb": torch.rand(batch, 3, n, n, generator=g)}
    rnn = nets.is_rnn
    lead = (1, 1) if rnn else (batch,)
    s1: dict[str, Tensor] = {}
    if cfg.uses_motion:
        s1["mhi"] = 0.2 * torch.randn(*lead, cfg.mhi_rows, cfg.mhi_window, generator=g)
    if cfg.uses_shape:
        s = cfg.mask_size
        s1["shape_input"] = torch.rand(*lead, cfg.shape_input_channels, s, s, generator=g)
    if rnn:
        s1["hidden"] = 0.1 * torch.randn(1, 1, cfg.rnn_hidden, generator=g)
    out["stage1"] = s1
    if nets.stage2 is not None:
        c2 = nets.stage2.cfg
        v = c2.volume_size
        s2 = {"volume": (torch.rand(batch, 1, v, v, v, generator=g) > 0.7).float()}
        if nets.stage2.uses_motion:
            s2["motion_feature"] = torch.relu(
                torch.randn(batch, c2.motion_feature_dim, generator=g)
            )
        s2["kp_stage1"] = 0.4 * torch.randn(batch, NUM_KEYPOINTS, 3, generator=g)
        out["stage2"] = s2
    return out


def graph_specs(nets: RunNetworks) -> list[GraphSpec]:
    """The networks of ``nets`` as :class:`GraphSpec` (module docstring's table)."""
    cfg = nets.cfg1
    ex = example_inputs(nets)
    specs = []
    if nets.shape_net is not None:
        specs.append(GraphSpec("shape_net", nets.shape_net, ex["shape_net"], ("logits",), True))
    outs: tuple[str, ...] = ("keypoints", "f", "u")
    if cfg.uses_motion:
        outs += ("motion_feature",)
    if nets.is_rnn:
        outs += ("hidden_out",)
    s1 = _Stage1Graph(nets.stage1, tuple(ex["stage1"]))
    specs.append(GraphSpec("stage1", s1, ex["stage1"], outs, not nets.is_rnn))
    if nets.stage2 is not None:
        s2 = _Stage2Graph(nets.stage2, nets.stage2.uses_motion)
        specs.append(GraphSpec("stage2", s2, ex["stage2"], ("keypoints",), True))
    return specs


def _export(spec: GraphSpec, path: Path, opset: int) -> None:
    module = spec.module.eval()
    args = tuple(spec.inputs.values())
    dynamic = None
    if spec.dynamic_batch:
        batch = torch.export.Dim("batch")
        dims = tuple({0: batch} for _ in args)
        # The wrappers take ``*args``: their dynamic shapes nest inside one entry.
        varargs = isinstance(module, _Stage1Graph | _Stage2Graph)
        dynamic = (dims,) if varargs else dims
    # The exporter logs its progress and warns about optional torchvision ops; neither is ours.
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with (
            warnings.catch_warnings(),
            contextlib.redirect_stdout(io.StringIO()),
            torch.no_grad(),
        ):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module,
                args,
                str(path),
                input_names=list(spec.inputs),
                output_names=list(spec.outputs),
                dynamic_shapes=dynamic,
                opset_version=opset,
                dynamo=True,
                external_data=False,
                verbose=False,
            )
    finally:
        quiet.setLevel(level)


def export_networks(nets: RunNetworks, out_dir: Path, *, opset: int = OPSET) -> dict[str, Any]:
    """Write every network of ``nets`` and ``export.json`` into ``out_dir``; return the manifest.

    Raises:
        FileExistsError: ``out_dir`` exists and is not empty.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FileExistsError(f"{out_dir} exists and is not empty; choose a new --out folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    graphs: dict[str, Any] = {}
    for spec in graph_specs(nets):
        _export(spec, out_dir / spec.file, opset)
        graphs[spec.name] = {
            "file": spec.file,
            "inputs": {k: list(v.shape) for k, v in spec.inputs.items()},
            "outputs": list(spec.outputs),
            "dynamic_batch": spec.dynamic_batch,
            "weights_sha256": nets.weights_sha256.get(spec.name),
        }
    manifest = {
        "format": EXPORT_FORMAT,
        "format_version": 1,
        "run": str(Path(nets.run_dir).resolve()),
        "stage": nets.stage,
        "variant": nets.cfg1.variant,
        "opset": opset,
        "torch_version": torch.__version__,
        "graphs": graphs,
    }
    write_json_atomic(out_dir / EXPORT_MANIFEST, manifest)
    return manifest


def export_run(run_dir: Path, out_dir: Path, *, opset: int = OPSET) -> dict[str, Any]:
    """:func:`export_networks` of a run folder (loaded by
    :func:`~egopose.runtime.backends.load_run_networks`)."""
    return export_networks(load_run_networks(Path(run_dir)), Path(out_dir), opset=opset)


def _providers(device: str) -> list[str]:
    import onnxruntime as ort

    if device == "cpu":
        return ["CPUExecutionProvider"]
    if device == "cuda":
        if "CUDAExecutionProvider" not in ort.get_available_providers():
            raise ValueError(
                "device 'cuda' with the onnx backend needs onnxruntime-gpu "
                f"(available providers: {ort.get_available_providers()})"
            )
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    raise ValueError(f"device must be 'cpu' or 'cuda', got {device!r}")


def open_session(path: Path, device: str = "cpu") -> Any:
    """An onnxruntime ``InferenceSession`` of one graph (all graph optimisations on)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    # onnxruntime's pool threads spin between calls by default; on a 2-core CPU they then
    # compete with torch's threads for the pure functions between the graphs.
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.intra_op_num_threads = max(1, torch.get_num_threads())
    return ort.InferenceSession(str(path), options, providers=_providers(device))


def read_manifest(onnx_dir: Path) -> dict[str, Any]:
    """The ``export.json`` of an export folder, checked for format.

    Raises:
        ValueError: missing, unreadable or of another format.
    """
    path = Path(onnx_dir) / EXPORT_MANIFEST
    if not path.is_file():
        raise ValueError(f"{path}: no export manifest (write it with egopose export-onnx)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if manifest.get("format") != EXPORT_FORMAT:
        raise ValueError(f"{path}: format {manifest.get('format')!r}, want {EXPORT_FORMAT!r}")
    return manifest


def onnx_cache_dir(nets: RunNetworks) -> Path | None:
    """Where the ONNX export of ``nets`` is cached: ``$EGOPOSE_CACHE_DIR`` (or
    ``$XDG_CACHE_HOME/egopose``, or ``~/.cache/egopose``) ``/onnx/<key>``, the key a hash of the
    weights' sha256, egopose's, torch's and onnxruntime's versions (a new release exports again);
    ``None`` when ``EGOPOSE_CACHE_DIR`` is ``off``. The export manifest records the weights'
    sha256 and :class:`OnnxNetworks` checks it on load, so an entry is never used for other
    weights."""
    import hashlib

    import onnxruntime as ort

    from egopose import __version__

    root = os.environ.get("EGOPOSE_CACHE_DIR")
    if root == "off":
        return None
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(xdg) / "egopose")
    text = json.dumps(
        [sorted(nets.weights_sha256.items()), __version__, torch.__version__, ort.__version__]
    )
    return Path(root) / "onnx" / hashlib.sha256(text.encode()).hexdigest()[:24]


class OnnxNetworks:
    """The exported graphs in onnxruntime as the estimator's ``Networks`` (tensors in and out,
    on the CPU).

    Args:
        onnx_dir: a folder written by :func:`export_networks`.
        device: ``"cpu"``, or ``"cuda"`` with onnxruntime-gpu.
        expected_sha256: the weights the graphs must come from (``{name: sha256}``).

    Raises:
        ValueError: a graph is missing or was exported from other weights (named).
    """

    def __init__(
        self,
        onnx_dir: Path,
        *,
        device: str = "cpu",
        expected_sha256: dict[str, str] | None = None,
    ) -> None:
        self.onnx_dir = Path(onnx_dir)
        self.manifest = read_manifest(self.onnx_dir)
        self.device = torch.device("cpu")
        graphs = self.manifest["graphs"]
        for name, sha in (expected_sha256 or {}).items():
            if name not in graphs:
                raise ValueError(f"{self.onnx_dir}: no {name} graph in {EXPORT_MANIFEST}")
            if graphs[name]["weights_sha256"] != sha:
                raise ValueError(
                    f"{self.onnx_dir}: its {name} graph was exported from other weights "
                    "(sha256 differs); export the run again"
                )
        self.sessions = {
            name: open_session(self.onnx_dir / g["file"], device) for name, g in graphs.items()
        }
        self.inputs = {name: list(g["inputs"]) for name, g in graphs.items()}
        self.rnn = "hidden" in self.inputs.get("stage1", [])

    @classmethod
    def for_run(
        cls, nets: RunNetworks, onnx_dir: Path | str | None, *, device: str = "cpu"
    ) -> OnnxNetworks:
        """The graphs of ``nets``: from ``onnx_dir``, else from the export cache
        (:func:`onnx_cache_dir`), exporting them into it the first time (about 10 s on 2 cores);
        a cache that cannot be written falls back to a temporary folder."""
        if onnx_dir is not None:
            return cls(Path(onnx_dir), device=device, expected_sha256=nets.weights_sha256)
        cached = onnx_cache_dir(nets)
        if cached is not None and (cached / EXPORT_MANIFEST).is_file():
            try:
                return cls(cached, device=device, expected_sha256=nets.weights_sha256)
            except (OSError, ValueError):
                pass  # a damaged entry: export again below
        with tempfile.TemporaryDirectory(prefix="egopose-onnx-") as tmp:
            export_networks(nets, Path(tmp) / "onnx")
            if cached is not None:
                with contextlib.suppress(OSError), staged_dir(cached) as staged:
                    # OSError: a read-only home, or another process published it first.
                    shutil.copytree(Path(tmp) / "onnx", staged, dirs_exist_ok=True)
            # Sessions hold the graphs in memory, so the folder can go.
            return cls(Path(tmp) / "onnx", device=device, expected_sha256=nets.weights_sha256)

    def run(self, name: str, feeds: Mapping[str, Tensor | None]) -> list[np.ndarray]:
        """Run graph ``name`` on the named inputs it has (others are ignored)."""
        arrays = {}
        for k in self.inputs[name]:
            x = feeds[k]
            if x is None:
                raise ValueError(f"ONNX graph {name!r} needs input {k!r}, got None")
            arrays[k] = np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32)
        return self.sessions[name].run(None, arrays)

    def shape_logits(self, rgb: Tensor) -> Tensor:
        return torch.from_numpy(self.run("shape_net", {"rgb": rgb})[0])

    def stage1(
        self, mhi: Tensor | None, shape_input: Tensor | None, hidden: Any
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Any]:
        feeds: dict[str, Tensor | None] = {"mhi": mhi, "shape_input": shape_input}
        if self.rnn:
            assert mhi is not None and shape_input is not None
            h = self.sessions["stage1"].get_inputs()[-1].shape[-1]
            feeds = {
                "mhi": mhi[:, None],
                "shape_input": shape_input[:, None],
                "hidden": torch.zeros(1, 1, h) if hidden is None else hidden,
            }
        outs = [torch.from_numpy(o) for o in self.run("stage1", feeds)]
        if self.rnn:
            kp, f, u, mf, hidden = outs
            return kp[:, 0], f[:, 0], u[:, 0], mf[:, 0], hidden
        kp, f, u = outs[:3]
        return kp, f, u, outs[3] if len(outs) > 3 else None, None

    def stage2(self, volume: Tensor, motion_feature: Tensor | None, kp1: Tensor) -> Tensor:
        feeds = {"volume": volume, "motion_feature": motion_feature, "kp_stage1": kp1}
        return torch.from_numpy(self.run("stage2", feeds)[0])


def compare_with_torch(
    nets: RunNetworks, onnx: OnnxNetworks, *, batch: int = 2, seed: int = 0
) -> dict[str, float]:
    """Largest absolute difference between torch and onnxruntime outputs, per graph, on random
    inputs (:func:`example_inputs`; ``batch`` frames where the batch axis is dynamic)."""
    inputs = example_inputs(nets, batch=batch, seed=seed)
    diffs: dict[str, float] = {}
    with torch.no_grad():
        for spec in graph_specs(nets):
            feeds = inputs[spec.name]
            want = spec.module.eval()(*feeds.values())
            want = want if isinstance(want, tuple) else (want,)
            got = onnx.run(spec.name, feeds)
            diffs[spec.name] = max(
                float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want, strict=True)
            )
    return diffs
