"""The bounded loop: schedule, data order, interrupt + resume equals uninterrupted, safe
checkpoints with clear errors, the metrics log and plot, and DDP on 2 gloo processes."""

from __future__ import annotations

import json
import shutil
import socket
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # spawned processes import tiny_task

from tiny_task import TinyTask, ddp_worker, tiny_config  # noqa: E402

from egopose.runs import (  # noqa: E402
    CheckpointError,
    TrainConfig,
    checkpoint_dirs,
    load_checkpoint,
    load_run,
    load_state_dict_into,
)
from egopose.training.loop import read_metrics, step_indices, step_mirror_flags, train  # noqa: E402
from egopose.training.schedule import learning_rate  # noqa: E402


def test_schedule_warmup_cosine_values() -> None:
    kw = dict(lr=1.0, warmup_steps=10, max_steps=110, min_lr_ratio=0.1)
    assert learning_rate(0, **kw) == pytest.approx(0.1)
    assert learning_rate(9, **kw) == pytest.approx(1.0)
    # Half-way through the cosine: (lr + low) / 2.
    mid = 10 + (110 - 1 - 10) / 2
    assert learning_rate(int(mid), **kw) == pytest.approx(0.55, abs=0.02)
    assert learning_rate(109, **kw) == pytest.approx(0.1)
    assert learning_rate(500, **kw) == pytest.approx(0.1)
    lrs = [learning_rate(s, **kw) for s in range(10, 110)]
    assert all(a >= b for a, b in zip(lrs[:-1], lrs[1:], strict=True))


def test_data_order_covers_each_epoch_once_and_is_pure() -> None:
    n, b = 23, 5
    stream = np.concatenate([step_indices(3, s, b, n) for s in range(0, 46 // b * 2)])
    first, second = stream[:n], stream[n : 2 * n]
    assert sorted(first.tolist()) == list(range(n)) and sorted(second.tolist()) == list(range(n))
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(step_indices(3, 7, b, n), step_indices(3, 7, b, n))
    assert not np.array_equal(step_indices(3, 7, b, n), step_indices(4, 7, b, n))
    flags = np.concatenate([step_mirror_flags(0, s, 64, True) for s in range(20)])
    assert 0.45 < flags.mean() < 0.55
    assert not step_mirror_flags(0, 1, 8, False).any()


def test_preset_and_validation_messages() -> None:
    cfg = TrainConfig.preset("stage2", "cpu", max_steps=7, lr=None)
    assert cfg.max_steps == 7 and cfg.stage == "stage2" and cfg.lr == 5e-4
    with pytest.raises(ValueError, match="TrainConfig.batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ValueError, match="unknown TrainConfig fields"):
        TrainConfig.preset("shape", "cpu", bogus=1)
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_the_cpu_shape_preset_is_bf16_only_where_the_cpu_has_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from egopose.runs import train_config

    flags = "flags\t\t: fpu sse2 avx2 avx512f avx512bw {}\n"
    (tmp_path / "zen4").write_text("processor\t: 0\n" + flags.format("avx512_bf16 avx512vl"))
    (tmp_path / "skylake").write_text(flags.format("avx512vl"))
    (tmp_path / "sapphire").write_text(flags.format("amx_tile amx_bf16"))
    found = {n: train_config.native_bf16(tmp_path / n) for n in ("zen4", "skylake", "sapphire")}
    assert found == {"zen4": True, "skylake": False, "sapphire": True}
    assert train_config.native_bf16(tmp_path / "absent") is False
    for native, want, steps in ((True, "bf16", 10000), (False, "fp32", 5000)):
        monkeypatch.setattr(train_config, "native_bf16", lambda native=native: native)
        cfg = TrainConfig.preset("shape", "cpu")
        assert (cfg.precision, cfg.max_steps) == (want, steps)
        assert TrainConfig.preset("shape", "cpu", max_steps=7).max_steps == 7
        assert TrainConfig.preset("stage1", "cpu").precision == "fp32"
        assert TrainConfig.preset("shape", "cpu", precision="fp32").precision == "fp32"
        assert TrainConfig.preset("shape", "paper").precision == "fp32"
        # On a GPU: the preset's steps in fp32 whatever the host CPU has, unless asked.
        gpu = TrainConfig.preset("shape", "cpu", device="cuda")
        assert (gpu.precision, gpu.max_steps) == ("fp32", 10000)
        asked = TrainConfig.preset("shape", "cpu", device="cuda", precision="bf16")
        assert (asked.precision, asked.max_steps) == ("bf16", 10000)
        # Asked for on a CPU: the format is the one asked for, the steps the CPU's.
        asked = TrainConfig.preset("shape", "cpu", precision="bf16")
        assert (asked.precision, asked.max_steps) == ("bf16", steps)
    with pytest.raises(ValueError, match="device 'mps'"):
        TrainConfig.preset("shape", "cpu", device="mps")


def test_device_type_names_the_device_that_trains(monkeypatch: pytest.MonkeyPatch) -> None:
    from egopose.training.loop import device_type

    assert [device_type(d) for d in ("cpu", "cuda", "cuda:1")] == ["cpu", "cuda", "cuda"]
    for available, want in ((True, "cuda"), (False, "cpu")):
        monkeypatch.setattr(torch.cuda, "is_available", lambda available=available: available)
        assert device_type(None) == want
    for bad in ("mps", "cuda:x", "gpu"):
        with pytest.raises(ValueError, match="want cpu, cuda or cuda:N"):
            device_type(bad)


class Crash(Exception):
    pass


def weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_run(run_dir)[1]


def test_interrupted_and_resumed_run_ends_with_identical_weights(tmp_path: Path) -> None:
    ref = train(TinyTask(), tiny_config(), tmp_path / "ref", progress=False)
    assert ref.step == 12 and ref.resumed_from == 0
    untrained = TinyTask()
    assert ref.val["loss"] < 0.8 * untrained.validate(untrained.model, torch.device("cpu"))["loss"]

    def crash_at_10(done: int) -> None:
        if done == 10:
            raise Crash

    with pytest.raises(Crash):
        train(TinyTask(), tiny_config(), tmp_path / "run", progress=False, on_step=crash_at_10)
    assert [s for s, _ in checkpoint_dirs(tmp_path / "run")] == [6, 8]
    resumed = train(TinyTask(), tiny_config(), tmp_path / "run", progress=False)
    assert resumed.resumed_from == 8 and resumed.step == 12
    a, b = weights(tmp_path / "ref"), weights(tmp_path / "run")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # The log was rewound to the checkpoint, so both runs log the same steps and losses.
    strip = lambda ms: [(m["step"], m["split"], m["loss"]) for m in ms]  # noqa: E731
    assert strip(read_metrics(tmp_path / "ref")) == strip(read_metrics(tmp_path / "run"))
    assert (tmp_path / "run" / "metrics.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Rerunning a finished run does nothing and reports the stored result.
    again = train(TinyTask(), tiny_config(), tmp_path / "run", progress=False)
    assert again.resumed_from == 12 and again.val == resumed.val
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["step"] == 12 and cfg["train"]["seed"] == 5 and cfg["model"] == {"hidden": 8}


def test_a_kill_between_a_checkpoint_and_the_root_refresh_is_mended_by_the_rerun(
    tmp_path: Path,
) -> None:
    """Killed after the last checkpoint's rename, before the root's weights and config were
    replaced (root still at step 8), or during the first checkpoint (no root files at all): the
    rerun republishes the latest checkpoint, so the root is the uninterrupted run's."""
    ref = tmp_path / "ref"
    train(TinyTask(), tiny_config(), ref, progress=False)
    steps = [s for s, _ in checkpoint_dirs(ref)]
    assert steps == [8, 12]
    run = tmp_path / "run"
    shutil.copytree(ref, run)
    for name in ("model.safetensors", "config.json"):
        shutil.copyfile(run / "checkpoints" / "step-00000008" / name, run / name)
    assert json.loads((run / "config.json").read_text())["step"] == 8
    again = train(TinyTask(), tiny_config(), run, progress=False)
    assert again.resumed_from == 12
    for name in ("model.safetensors", "config.json"):
        assert (run / name).read_bytes() == (ref / name).read_bytes(), name
    a, b = weights(ref), weights(run)
    assert all(torch.equal(a[k], b[k]) for k in a)

    # A log line torn by a kill is not read (the rerun's rewind rewrites the log from what is).
    with open(run / "metrics.jsonl", "a", encoding="utf-8") as fh:
        fh.write('{"step": 13, "spl')
    assert read_metrics(run) == read_metrics(ref)

    first = tmp_path / "first"
    train(TinyTask(), tiny_config(max_steps=2), first, progress=False)
    for name in ("model.safetensors", "config.json"):
        (first / name).unlink()
    resumed = train(TinyTask(), tiny_config(max_steps=2), first, progress=False)
    assert resumed.resumed_from == 2
    assert json.loads((first / "config.json").read_text())["step"] == 2


def test_resume_refuses_a_different_run(tmp_path: Path) -> None:
    train(TinyTask(), tiny_config(max_steps=4), tmp_path / "run", progress=False)
    with pytest.raises(CheckpointError, match=r"train\.\{lr\}"):
        train(TinyTask(), tiny_config(max_steps=4, lr=0.5), tmp_path / "run", progress=False)
    with pytest.raises(CheckpointError, match="model"):
        train(TinyTask(hidden=5), tiny_config(max_steps=4), tmp_path / "run", progress=False)


def test_bf16_runs_the_passes_in_bf16_keeps_fp32_weights_and_resumes_bitwise(
    tmp_path: Path,
) -> None:
    fp32 = train(TinyTask(), tiny_config(), tmp_path / "fp32", progress=False)
    ref = train(TinyTask(), tiny_config(precision="bf16"), tmp_path / "ref", progress=False)
    untrained = TinyTask()
    assert ref.val["loss"] < 0.8 * untrained.validate(untrained.model, torch.device("cpu"))["loss"]
    assert abs(ref.val["loss"] - fp32.val["loss"]) < 0.2 * fp32.val["loss"]
    a, b = weights(tmp_path / "ref"), weights(tmp_path / "fp32")
    assert all(v.dtype == torch.float32 for v in a.values())
    # The forward passes ran in bf16 (8 mantissa bits), so the weights are not fp32's.
    assert float((a["0.weight"] - b["0.weight"]).abs().max()) > 1e-5

    def crash_at_10(done: int) -> None:
        if done == 10:
            raise Crash

    with pytest.raises(Crash):
        train(TinyTask(), tiny_config(precision="bf16"), tmp_path / "run", progress=False,
              on_step=crash_at_10)  # fmt: skip
    with pytest.raises(CheckpointError, match=r"train\.\{precision\}"):
        train(TinyTask(), tiny_config(), tmp_path / "run", progress=False)
    train(TinyTask(), tiny_config(precision="bf16"), tmp_path / "run", progress=False)
    c = weights(tmp_path / "run")
    assert all(torch.equal(a[k], c[k]) for k in a)


def test_a_run_written_before_a_field_existed_resumes_with_its_default(tmp_path: Path) -> None:
    """A config.json without ``train.precision`` or ``train.shape_negative_prob`` (written before
    the fields existed) is an fp32 run with 8 % empty views: its resumption is not refused."""

    def crash_at_6(done: int) -> None:
        if done == 6:
            raise Crash

    with pytest.raises(Crash):
        train(TinyTask(), tiny_config(), tmp_path / "run", progress=False, on_step=crash_at_6)
    for path in (tmp_path / "run").rglob("config.json"):
        cfg = json.loads(path.read_text())
        del cfg["train"]["precision"], cfg["train"]["shape_negative_prob"]
        path.write_text(json.dumps(cfg))
    resumed = train(TinyTask(), tiny_config(), tmp_path / "run", progress=False)
    assert resumed.resumed_from == 6 and resumed.step == 12


def test_corrupt_truncated_and_mismatched_checkpoints_name_the_file(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(TinyTask(), tiny_config(max_steps=4, checkpoint_every=0), run, progress=False)
    (ckpt,) = [p for _, p in checkpoint_dirs(run)]
    task = TinyTask()
    assert load_checkpoint(ckpt, task.model) == 4
    # A model of another shape.
    with pytest.raises(CheckpointError, match=r"model\.safetensors.*shape mismatch.*0\.weight"):
        load_checkpoint(ckpt, TinyTask(hidden=5).model)
    # A flipped byte: the checksum catches it.
    path = ckpt / "model.safetensors"
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"step-00000004/model\.safetensors: sha256"):
        load_checkpoint(ckpt, task.model)
    # A truncated root weights file, read without a checksum.
    root = run / "model.safetensors"
    root.write_bytes(root.read_bytes()[:50])
    with pytest.raises(CheckpointError, match=r"run/model\.safetensors"):
        load_run(run)
    from egopose.runs import read_tensors

    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        read_tensors(root)
    with pytest.raises(CheckpointError, match="missing keys"):
        load_state_dict_into(task.model, {}, source=root)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_gloo_processes_match_one_process(tmp_path: Path) -> None:
    import torch.multiprocessing as mp

    mp.spawn(ddp_worker, args=(2, _free_port(), str(tmp_path / "ddp")), nprocs=2, join=True)
    single = TinyTask()
    single.model[2].p = 0.0
    train(single, tiny_config(mirror=False), tmp_path / "one", progress=False)
    a, b = weights(tmp_path / "ddp"), weights(tmp_path / "one")
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-5, rtol=1e-5)
    assert not torch.equal(a["0.weight"], TinyTask().model[0].weight.detach())
    steps = [m["step"] for m in read_metrics(tmp_path / "ddp") if m["split"] == "val"]
    assert steps == [6, 12]
