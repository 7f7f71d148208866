"""ONNX export: every network of a run exported, onnxruntime within 1e-4 of torch on random
inputs and along the streaming path, and a folder from other weights refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from egopose.runtime.backends import TorchNetworks
from egopose.runtime.onnx_export import (
    EXPORT_MANIFEST,
    OPSET,
    OnnxNetworks,
    _export,
    compare_with_torch,
    example_inputs,
    export_networks,
    graph_specs,
    open_session,
)
from egopose.runtime.stream_config import StreamConfig
from egopose.runtime.streaming import StreamingEstimator

from .test_streaming import make_nets, stream

pytestmark = [
    pytest.mark.filterwarnings("ignore::UserWarning", "ignore::FutureWarning"),
    pytest.mark.usefixtures("one_torch_thread"),
]


# The recurrent variant without stage 2 (its hidden state is a graph input and output), with the
# attitude rows (16-row motion windows) and the head snapped to them (attitude_snap). A full
# run's three graphs (13 rows) are exported and compared by tests/commands/test_runtime_cli.py
# (export, then the streaming path in onnxruntime against torch); each export takes 10-20 s.
@pytest.fixture(scope="module", params=[("stage1_rnn", False)], ids=str)
def exported(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    variant, stage2 = request.param
    nets = make_nets(variant, stage2, seed=3, attitude="head", attitude_snap=True)
    assert nets.cfg1.mhi_rows == 16 and nets.cfg1.attitude_snap
    nets.weights_sha256 = {"shape_net": "a" * 64, "stage1": "b" * 64}
    if stage2:
        nets.weights_sha256["stage2"] = "c" * 64
    out = tmp_path_factory.mktemp(f"onnx_{variant}") / "onnx"
    manifest = export_networks(nets, out)
    return nets, out, manifest


def test_export_writes_every_network(exported: tuple) -> None:
    nets, out, manifest = exported
    want = {"shape_net", "stage1"} | ({"stage2"} if nets.stage2 is not None else set())
    assert set(manifest["graphs"]) == want
    for g in manifest["graphs"].values():
        assert (out / g["file"]).stat().st_size > 1000
    assert json.loads((out / EXPORT_MANIFEST).read_text()) == manifest
    if nets.is_rnn:
        assert manifest["graphs"]["stage1"]["outputs"][-1] == "hidden_out"
    with pytest.raises(FileExistsError, match="not empty"):
        export_networks(nets, out)


def test_onnxruntime_matches_torch_on_random_inputs(exported: tuple) -> None:
    nets, out, _ = exported
    onnx = OnnxNetworks(out, expected_sha256=nets.weights_sha256)
    for seed in (0, 1):
        diffs = compare_with_torch(nets, onnx, batch=3, seed=seed)
        assert set(diffs) == set(onnx.sessions)
        assert max(diffs.values()) < 1e-4, diffs


def test_streaming_onnx_backend_matches_torch(exported: tuple) -> None:
    nets, out, _ = exported
    images, Ts, ts = stream(14, seed=2)
    cfg = StreamConfig()
    a = StreamingEstimator(nets, TorchNetworks(nets), cfg).run(images, Ts, ts)
    b = StreamingEstimator(nets, OnnxNetworks(out), cfg).run(images, Ts, ts)
    for name in ("keypoints_body_m", "f_body", "u_body", "keypoints_world_m"):
        x = np.stack([getattr(p, name) for p in a])
        y = np.stack([getattr(p, name) for p in b])
        np.testing.assert_allclose(y, x, atol=1e-4)
    assert [p.status for p in a] == [p.status for p in b]


def test_the_crops_stage2_exports_and_matches_torch(tmp_path: Path) -> None:
    """Stage 2's crops design (a gather at each keypoint's voxel) in onnxruntime, batch 3, with
    keypoints inside the cube, on its faces and beyond it."""
    import torch

    nets = make_nets(seed=5, stage2_design="crops")
    assert nets.stage2 is not None and nets.stage2.crops is not None
    spec = next(s for s in graph_specs(nets) if s.name == "stage2")
    _export(spec, tmp_path / spec.file, OPSET)
    session = open_session(tmp_path / spec.file)
    for seed in (1, 2):
        inputs = example_inputs(nets, batch=3, seed=seed)["stage2"]
        inputs["kp_stage1"] = inputs["kp_stage1"] * 3.0  # sd 1.2 m: many outside the 2 m cube
        (got,) = session.run(None, {k: v.numpy() for k, v in inputs.items()})
        with torch.no_grad():
            want = nets.stage2(inputs["volume"], inputs["motion_feature"], inputs["kp_stage1"])
        assert float((want - inputs["kp_stage1"]).abs().max()) > 1e-3  # it corrects
        np.testing.assert_allclose(got, want.numpy(), atol=1e-4)


def test_folder_from_other_weights_is_refused(exported: tuple) -> None:
    nets, out, _ = exported
    with pytest.raises(ValueError, match="stage1 graph was exported from other weights"):
        OnnxNetworks(out, expected_sha256={"stage1": "d" * 64})
    with pytest.raises(ValueError, match="no export manifest"):
        OnnxNetworks(Path(out).parent / "missing")


def test_the_onnx_backend_caches_its_export(tmp_path: Path, monkeypatch) -> None:
    """The first onnx estimator of a run exports into the cache; the next one loads it (the
    manifest's weight hashes checked); EGOPOSE_CACHE_DIR=off exports to a temporary folder."""
    import time

    from egopose.runs.pretrained import pretrained_run
    from egopose.runtime.backends import load_run_networks
    from egopose.runtime.onnx_export import onnx_cache_dir
    from egopose.runtime.streaming import StreamingEstimator

    monkeypatch.setenv("EGOPOSE_CACHE_DIR", str(tmp_path / "cache"))
    run = pretrained_run()
    cached = onnx_cache_dir(load_run_networks(run))
    assert cached is not None and cached.parent == tmp_path / "cache" / "onnx"
    t0 = time.perf_counter()
    StreamingEstimator.from_run(run, "onnx")
    first = time.perf_counter() - t0
    assert (cached / "export.json").is_file()
    t0 = time.perf_counter()
    est = StreamingEstimator.from_run(run, "onnx")
    assert time.perf_counter() - t0 < first / 2
    assert est.camera.width == 256
    monkeypatch.setenv("EGOPOSE_CACHE_DIR", "off")
    assert onnx_cache_dir(load_run_networks(run)) is None
