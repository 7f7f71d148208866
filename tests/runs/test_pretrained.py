"""The models shipped in the package: registry, hashes, loading by name, refusing damage."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from egopose.cli import app
from egopose.runs import CheckpointError, load_networks, read_run_config
from egopose.runs.bundle import write_bundle
from egopose.runs.pretrained import (
    PRETRAINED,
    PretrainedError,
    pretrained_ablations,
    pretrained_constants,
    pretrained_info,
    pretrained_names,
    pretrained_root,
    pretrained_run,
    resolve_run,
)
from egopose.runtime.streaming import StreamingEstimator


def test_the_package_ships_both_models_within_30_mb() -> None:
    assert pretrained_names() == ("pretrained", "pretrained-permissive")
    total = sum(p.stat().st_size for p in pretrained_root().rglob("*") if p.is_file())
    assert 1e6 < total <= 30e6
    for name in pretrained_names():
        info = pretrained_info(name)
        assert set(info["files"]) == {
            p.relative_to(pretrained_root()).as_posix()
            for p in (pretrained_root() / info["folder"]).rglob("*")
            if p.is_file()
        }
        nets = load_networks(pretrained_run(name))
        assert nets.stage == "stage2" and nets.shape_net is not None
        # Upstream runs are recorded relative to the config, so the copy loads anywhere.
        assert nets.stage1_dir.resolve() == (pretrained_root() / info["folder"] / "stage1")
        consts = pretrained_constants(name)
        assert set(consts) == {"AllStand", "AllSit"}
        assert len(consts["AllStand"]["keypoints_m"]) == 17
        # The registry carries the held-out numbers the model card quotes.
        kp = info["measured"]["methods"]
        assert kp["FullModel"]["keypoints_cm"]["mean"] < kp["AllStand"]["keypoints_cm"]["mean"]
    assert "CC BY-NC" in json.dumps(pretrained_info()["licences"])
    assert "CC BY" not in json.dumps(pretrained_info("pretrained-permissive")["licences"])


def test_the_default_model_ships_its_branch_ablations() -> None:
    """``pretrained:motion_only`` and ``pretrained:shape_only``: stage 1 without one branch,
    the second on the model's own shape net, with the held-out numbers the model card quotes."""
    assert pretrained_ablations() == ("motion_only", "shape_only")
    assert pretrained_ablations("pretrained-permissive") == ()
    shape_sha = read_run_config(pretrained_root() / "pretrained" / "shape").weights_sha256
    for variant in pretrained_ablations():
        folder = resolve_run(f"pretrained:{variant}")
        assert folder == pretrained_root() / "pretrained" / variant
        nets = load_networks(folder)
        assert nets.stage == "stage1" and nets.cfg1.variant == variant
        assert (nets.shape_net is not None) == (variant == "shape_only")
        ref = read_run_config(folder).upstream_run("shape")
        assert (ref is not None and ref.sha256 == shape_sha) == (variant == "shape_only")
    branches = pretrained_info()["measured_branches"]["methods"]
    kp = {m: branches[m]["keypoints_cm"]["mean"] for m in ("FullModel", "MotionOnly", "ShapeOnly")}
    assert kp["FullModel"] < kp["MotionOnly"] < kp["ShapeOnly"], kp
    with pytest.raises(PretrainedError, match="ships: pretrained:motion_only, pretrained:shape"):
        resolve_run("pretrained:hand_map")
    with pytest.raises(PretrainedError, match="'pretrained-permissive' has no ablation .* none"):
        resolve_run("pretrained-permissive:motion_only")


def test_a_shipped_ablation_wins_over_a_folder_of_its_name(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pretrained:motion_only").mkdir()
    assert resolve_run("pretrained:motion_only") == pretrained_root() / "pretrained/motion_only"
    assert resolve_run("./pretrained:motion_only") == Path("./pretrained:motion_only")
    assert resolve_run("my:run") == Path("my:run")  # not a shipped model's name


def test_write_bundle_copies_the_ablations_and_refuses_a_wrong_one(tmp_path: Path) -> None:
    src = pretrained_root() / "pretrained"
    runs = {s: src / s for s in ("shape", "stage1", "stage2")}
    ablations = {v: src / v for v in ("motion_only", "shape_only")}
    consts = pretrained_constants()
    entry = write_bundle(tmp_path, "copy", runs, constants=consts, info={}, ablations=ablations)
    assert entry["ablations"] == {"motion_only": "motion_only", "shape_only": "shape_only"}
    shipped = pretrained_info()["files"]
    weights = [rel for rel in entry["files"] if rel.endswith(".safetensors")]
    assert len(weights) == 5  # three stages and two ablations, byte for byte
    for rel in weights:
        assert shipped["pretrained/" + rel.removeprefix("copy/")] == entry["files"][rel], rel
    copied = pretrained_run("copy", root=tmp_path, ablation="shape_only")
    assert copied == tmp_path / "copy" / "shape_only"
    with pytest.raises(CheckpointError, match="a 'shape_only' run, not the 'motion_only' ablation"):
        write_bundle(tmp_path, "bad", runs, constants=consts, info={},
                     ablations={"motion_only": ablations["shape_only"]})  # fmt: skip
    with pytest.raises(ValueError, match="ablation 'full': want one of"):
        write_bundle(tmp_path, "bad", runs, constants=consts, info={},
                     ablations={"full": runs["stage1"]})  # fmt: skip
    # A ShapeOnly trained on another shape net (its recorded sha256 differs) is refused too.
    other = _copy(tmp_path / "other") / "pretrained"
    config = json.loads((other / "shape_only" / "config.json").read_text())
    for ref in config["upstream"].values():
        ref["weights_sha256"] = "0" * 64
    (other / "shape_only" / "config.json").write_text(json.dumps(config))
    mine = {s: other / s for s in ("shape", "stage1", "stage2")}
    with pytest.raises(CheckpointError, match="shape_only: trained on other shape weights"):
        write_bundle(tmp_path, "bad", mine, constants=consts, info={},
                     ablations={"shape_only": other / "shape_only"})  # fmt: skip
    assert pretrained_names(tmp_path) == ("copy",)  # the registry never named them


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "pretrained"
    shutil.copytree(pretrained_root(), root)
    return root


def test_a_damaged_weights_file_is_refused_naming_it(tmp_path: Path) -> None:
    root = _copy(tmp_path)
    assert pretrained_run(root=root) == root / "pretrained" / "stage2"
    weights = root / "pretrained" / "stage1" / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[-7] ^= 0xFF  # one flipped byte inside a tensor
    weights.write_bytes(bytes(data))
    with pytest.raises(PretrainedError, match=r"stage1/model\.safetensors: sha256 .* reinstall"):
        pretrained_run(root=root)
    (root / "pretrained-permissive" / "stage2" / "config.json").unlink()
    with pytest.raises(PretrainedError, match=r"stage2/config\.json: a file .* is missing"):
        pretrained_run("pretrained-permissive", root=root)
    with pytest.raises(PretrainedError, match="no shipped model 'nope'; the package ships"):
        pretrained_run("nope", root=root)
    (root / "models.json").write_text("{")
    with pytest.raises(PretrainedError, match=r"models\.json: not valid JSON"):
        pretrained_run(root=root)


def test_run_values_resolve_to_shipped_models_or_folders(tmp_path: Path, monkeypatch) -> None:
    assert resolve_run(PRETRAINED) == pretrained_run()
    assert resolve_run("pretrained-permissive") == pretrained_run("pretrained-permissive")
    assert resolve_run(tmp_path / "my_run") == tmp_path / "my_run"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pretrained").mkdir()
    assert resolve_run("./pretrained") == Path("./pretrained")
    est = StreamingEstimator.from_pretrained()
    assert est.camera.width == 256 and est.window == 30


def test_a_damaged_shipped_model_is_one_error_line_in_the_cli(tmp_path: Path, monkeypatch) -> None:
    root = _copy(tmp_path)
    (root / "pretrained" / "shape" / "model.safetensors").write_bytes(b"not weights")
    monkeypatch.setattr("egopose.runs.pretrained.pretrained_root", lambda: root)
    r = CliRunner().invoke(app, ["export-onnx", "--out", str(tmp_path / "onnx")])
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert r.exit_code == 1 and len(lines) == 1, r.output
    assert lines[0].startswith("error: ") and "shape/model.safetensors: sha256" in lines[0]
    r = CliRunner().invoke(app, ["bench", "latency", "--run", str(tmp_path / "none")])
    assert r.exit_code == 2 and "not a run folder nor a shipped model" in r.output


def test_eval_scores_the_shipped_model_by_name(tmp_path: Path) -> None:
    from egopose.synthesis.config import SynthConfig
    from egopose.synthesis.dataset import build_dataset

    ds = tmp_path / "ds"  # the training camera: 256 px, 180 degrees
    build_dataset(["procedural:2"], ds, SynthConfig(max_frames_per_sequence=40, seed=7),
                  progress=False)  # fmt: skip
    out = tmp_path / "eval"
    args = ["eval", "--data", str(ds), "--subset", "all", "--runs", "pretrained"]
    args += ["--baselines", "AllStand", "--out", str(out), "--no-progress", "--figure-frames", "0"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    assert list(results["methods"]) == ["FullModel", "AllStand"] and results["n_frames"] == 80
    assert results["methods"]["FullModel"]["keypoints_cm"]["mean"] > 0


def test_every_shipped_file_is_package_data() -> None:
    """pyproject.toml's package-data globs take every file of the registry into the wheel."""
    import fnmatch
    import tomllib

    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    globs = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["egopose"]
    files = ["pretrained/models.json"] + [
        f"pretrained/{rel}" for name in pretrained_names() for rel in pretrained_info(name)["files"]
    ]
    for rel in files:
        # setuptools globs match one path segment per '*', as fnmatch does segment by segment
        assert any(
            len(g.split("/")) == len(rel.split("/"))
            and all(
                fnmatch.fnmatchcase(a, b)
                for a, b in zip(rel.split("/"), g.split("/"), strict=False)
            )
            for g in globs
        ), rel
