"""Weights are checked for what they hold, not only for their checksum: non-finite tensors, a
config without a model or with one that does not fit the weights, a run of another stage each
fail at load time with a :class:`CheckpointError` naming the run folder (and the CLI's one line)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file
from typer.testing import CliRunner

from egopose.cli import app
from egopose.runs import CheckpointError, load_networks, read_run_config, sha256_file
from egopose.runs.networks import load_shape_net, load_stage1

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _copy_chain(runs: dict, tmp_path: Path) -> dict:
    """Copies of the shape → stage 1 → stage 2 runs whose upstream links point at the copies."""
    out = {name: tmp_path / name for name in runs}
    for name, src in runs.items():
        shutil.copytree(src, out[name])
    for name in [n for n in ("stage1", "stage2") if n in out]:
        config = json.loads((out[name] / "config.json").read_text())
        for key, ref in (config.get("upstream") or {}).items():
            stage = "shape" if "shape" in key else "stage1"
            ref["path"] = str(out[stage].resolve())
        (out[name] / "config.json").write_text(json.dumps(config))
    return out


def _rewrite_weights(run: Path, change) -> None:
    """Change a run's weights and re-record their sha256 (the checksum matches again)."""
    weights = load_file(run / "model.safetensors")
    change(weights)
    save_file(weights, run / "model.safetensors", metadata={"format": "egopose-run"})
    config = json.loads((run / "config.json").read_text())
    config["weights_sha256"] = sha256_file(run / "model.safetensors")
    (run / "config.json").write_text(json.dumps(config))


def _edit_config(run: Path, change) -> None:
    config = json.loads((run / "config.json").read_text())
    change(config)
    (run / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused(runs: dict, tmp_path: Path, value: float) -> None:
    run = _copy_chain({"shape": runs["shape"]}, tmp_path)["shape"]
    name = sorted(k for k, v in load_file(run / "model.safetensors").items()
                  if v.is_floating_point())[0]  # fmt: skip

    def poison(w: dict) -> None:
        w[name] = w[name].clone()
        w[name].view(-1)[0] = value

    _rewrite_weights(run, poison)
    with pytest.raises(CheckpointError, match="non-finite") as err:
        load_shape_net(run)
    assert str(run) in str(err.value) and name in str(err.value)


def test_non_finite_stage1_weights_refused_through_the_cli(runs: dict, tmp_path: Path) -> None:
    chain = _copy_chain(runs, tmp_path)

    def poison(w: dict) -> None:
        key = next(k for k, v in w.items() if v.is_floating_point())
        w[key] = torch.full_like(w[key], float("nan"))

    _rewrite_weights(chain["stage1"], poison)
    r = CliRunner().invoke(app, ["export-onnx", "--run", str(chain["stage1"]), "--out",
                                 str(tmp_path / "onnx")])  # fmt: skip
    assert r.exit_code == 1, r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "non-finite" in lines[0] and str(chain["stage1"]) in lines[0]


def test_config_without_model_is_refused(runs: dict, tmp_path: Path) -> None:
    chain = _copy_chain(runs, tmp_path)
    _edit_config(chain["stage1"], lambda c: c.pop("model"))
    with pytest.raises(CheckpointError, match="no 'model'") as err:
        read_run_config(chain["stage1"])
    assert str(chain["stage1"]) in str(err.value)
    for args in (
        ["bench", "latency", "--run", str(chain["stage2"]), "--frames", "1", "--warmup", "0"],
        ["export-onnx", "--run", str(chain["stage2"]), "--out", str(tmp_path / "onnx")],
    ):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 1, r.output
        assert "no 'model'" in r.output and "Traceback" not in r.output, r.output


def test_model_config_that_does_not_fit_the_weights(runs: dict, tmp_path: Path) -> None:
    chain = _copy_chain(runs, tmp_path)
    model = json.loads((chain["stage1"] / "config.json").read_text())["model"]
    width = "keypoint_head_hidden"  # stage 1's keypoint head
    assert model[width] > 1

    def widen(c: dict) -> None:
        c["model"][width] = c["model"][width] * 2

    _edit_config(chain["stage1"], widen)
    with pytest.raises(CheckpointError, match="does not match") as err:
        load_stage1(chain["stage1"])
    assert str(chain["stage1"]) in str(err.value)
    with pytest.raises(CheckpointError, match="does not match"):
        load_networks(chain["stage2"])


def test_missing_tensor_is_refused(runs: dict, tmp_path: Path) -> None:
    chain = _copy_chain(runs, tmp_path)
    _rewrite_weights(chain["stage1"], lambda w: w.pop(sorted(w)[0]))
    with pytest.raises(CheckpointError, match="missing keys") as err:
        load_stage1(chain["stage1"])
    assert str(chain["stage1"]) in str(err.value)


def test_run_of_another_stage_is_refused(runs: dict) -> None:
    with pytest.raises(CheckpointError, match="a 'shape' run, want a 'stage1' run"):
        load_stage1(runs["shape"])
    with pytest.raises((CheckpointError, ValueError), match="want a stage1 or stage2 run"):
        load_networks(runs["shape"])
    r = CliRunner().invoke(app, ["bench", "latency", "--run", str(runs["shape"])])
    assert r.exit_code == 1 and "want a stage1 or stage2 run" in r.output, r.output
