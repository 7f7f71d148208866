"""``egopose export-onnx`` and ``egopose bench latency`` on tiny trained runs, and
``StreamingEstimator.from_run`` through the run-folder loader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from egopose.cli import app
from egopose.runtime.latency import synthetic_stream
from egopose.runtime.streaming import StreamingEstimator
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.dataset import build_dataset

runner = CliRunner()
pytestmark = [
    pytest.mark.filterwarnings("ignore::UserWarning", "ignore::FutureWarning"),
    pytest.mark.usefixtures("one_torch_thread"),
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("runtime_cli")
    build_dataset(
        ["procedural:4"],
        root / "ds",
        SynthConfig(image_size=64, max_frames_per_sequence=16, seed=2),
        progress=False,
    )
    common = ["--data", str(root / "ds"), "--preset", "cpu", "--max-steps", "1"]
    common += ["--batch-size", "4", "--val-every", "1", "--val-max-frames", "4", "--no-progress"]
    for stage, out, extra in (
        ("shape", "shape", []),
        ("stage1", "s1", ["--shape-run", str(root / "shape")]),
        ("stage2", "s2", ["--stage1-run", str(root / "s1")]),
    ):
        r = runner.invoke(app, ["train", stage, "--out", str(root / out), *common, *extra])
        assert r.exit_code == 0, r.output
    return root


def test_export_onnx_writes_and_verifies(runs: Path) -> None:
    out = runs / "onnx"
    r = runner.invoke(app, ["export-onnx", "--run", str(runs / "s2"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert r.output.count("max |onnxruntime - torch|") == 3
    diffs = [float(line.rsplit("=", 1)[1]) for line in r.output.splitlines() if "=" in line]
    assert len(diffs) == 3 and max(diffs) < 1e-4
    manifest = json.loads((out / "export.json").read_text())
    assert set(manifest["graphs"]) == {"shape_net", "stage1", "stage2"}
    s2 = json.loads((runs / "s2" / "config.json").read_text())
    assert manifest["graphs"]["stage2"]["weights_sha256"] == s2["weights_sha256"]
    r = runner.invoke(app, ["export-onnx", "--run", str(runs / "s2"), "--out", str(out)])
    assert r.exit_code == 1 and "not empty" in r.output
    r = runner.invoke(app, ["export-onnx", "--run", str(runs / "shape"), "--out", str(runs / "x")])
    assert r.exit_code == 1 and "want a stage1 or stage2 run" in r.output


def test_from_run_torch_and_onnx_agree(runs: Path) -> None:
    torch_est = StreamingEstimator.from_run(runs / "s2", "torch")
    assert torch_est.nets.stage == "stage2" and torch_est.camera.width == 64
    onnx_est = StreamingEstimator.from_run(runs / "s2", "onnx")  # exported into the cache
    images, Ts, ts = synthetic_stream(torch_est.camera, 8)
    a = torch_est.run(images, Ts, ts)
    b = onnx_est.run(images, Ts, ts)
    np.testing.assert_allclose(
        np.stack([p.keypoints_world_m for p in b]),
        np.stack([p.keypoints_world_m for p in a]),
        atol=1e-4,
    )
    s1 = StreamingEstimator.from_run(runs / "s1", "torch")
    assert s1.nets.stage2 is None and s1.step(images[0], Ts[0], 0.0).keypoints_body_m.shape == (
        17,
        3,
    )
    with pytest.raises(ValueError, match="backend must be 'torch' or 'onnx'"):
        StreamingEstimator.from_run(runs / "s2", "tensorrt")


def test_bench_latency_table_and_json(runs: Path) -> None:
    js = runs / "bench.json"
    args = ["bench", "latency", "--run", str(runs / "s2"), "--backend", "torch"]
    args += ["--backend", "onnx"]  # exported into the session's cache (tests/conftest.py)
    r = runner.invoke(app, [*args, "--frames", "6", "--warmup", "2", "--out", str(js)])
    assert r.exit_code == 0, r.output
    # The whole per-frame path of infer by default: the lens remap and the smoother included.
    stages = ("remap", "shape_net", "mhi", "stage1", "pose_volume", "stage2", "smooth", "total")
    for stage in stages:
        assert any(line.startswith(stage) for line in r.output.splitlines()), stage
    reports = json.loads(js.read_text())
    assert [x["backend"] for x in reports] == ["torch", "onnx"]
    for rep in reports:
        st = rep["stages"]
        assert rep["frames"] == 6 and rep["preset"] == "cpu" and rep["peak_rss_mb"] > 10
        assert all(0 < s["median_ms"] <= s["p99_ms"] for s in st.values())
        parts = sum(s["mean_ms"] for k, s in st.items() if k != "total")
        assert parts <= st["total"]["mean_ms"] * 1.01
    raw = ["bench", "latency", "--run", str(runs / "s2"), "--frames", "2", "--warmup", "0"]
    r = runner.invoke(app, [*raw, "--no-remap", "--no-smooth"])
    assert r.exit_code == 0, r.output
    heads = {line.split()[0] for line in r.output.splitlines()[2:] if line.strip()}
    assert "remap" not in heads and "smooth" not in heads and "pose_volume" in heads
    r = runner.invoke(app, ["bench", "latency", "--run", str(runs / "s2"), "--backend", "tf"])
    assert r.exit_code == 2 and "'torch', 'onnx'" in r.output
