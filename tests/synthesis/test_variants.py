"""Phase and playback-speed variants of ``egopose synth``: ids, groups, content, splits, resume.

Uses the analytic fake backend (tests/synthesis/synth_fake_backend.py) at 64x64 and 12 frames per
sequence, and a tiny 120 fps Mixamo-named BVH, so the file runs in seconds. The references are
independent reads: phase ``k`` against the loader with ``k`` more leading frames dropped, speed
1.5 of a 120 fps file against a plain 20 fps read (every 6th file frame), a procedural speed
variant against the base sequence at the scaled times.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jaxtyping import TypeCheckError

sys.path.insert(0, str(Path(__file__).parent))  # spawn workers inherit sys.path

from synth_fake_backend import fake_backend, tiny_bvh_text  # noqa: E402

from egopose.motion.bvh_loading import load_body_poses  # noqa: E402
from egopose.synthesis.config import SynthConfig, parse_speeds  # noqa: E402
from egopose.synthesis.dataset import SynthError, build_dataset  # noqa: E402
from egopose.synthesis.sources import (  # noqa: E402
    SequenceSource,
    expand_variants,
    phase_offsets,
    variant_id,
)
from egopose.synthesis.splits import make_split  # noqa: E402

CONFIG = SynthConfig(image_size=64, max_frames_per_sequence=12, batch_frames=6, seed=7)

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a wrong type or shape is caught at
# the call (TypeCheckError, naming the parameter) before the function's own ValueError.
REJECTED = (ValueError, TypeCheckError)


def with_variants(phases: int = 1, speeds: tuple[float, ...] = (1.0,)) -> SynthConfig:
    return dataclasses.replace(CONFIG, phases=phases, speeds=speeds)


def build(out: Path, sources: list[str], config: SynthConfig, **kw) -> object:
    kw.setdefault("backend", fake_backend())
    return build_dataset(sources, out, config, progress=False, **kw)


def seq(root: Path, seq_id: str) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(root / "sequences" / f"{seq_id}.npz", allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return arrays, json.loads(arrays["meta_json"].tobytes())


@pytest.fixture()
def bvh_dir(tmp_path: Path) -> Path:
    src = tmp_path / "bvh"
    (src / "07").mkdir(parents=True)
    (src / "07" / "07_01.bvh").write_text(tiny_bvh_text(frames=80, fps=120.0))
    return src


def test_phase_offsets_and_ids() -> None:
    assert phase_offsets(120.0, 30.0, 1) == (0,)
    assert phase_offsets(120.0, 30.0, 2) == (0, 2)
    assert phase_offsets(120.0, 30.0, 3) == (0, 1, 2)
    assert phase_offsets(120.0, 30.0, 4) == phase_offsets(120.0, 30.0, 7) == (0, 1, 2, 3)
    assert phase_offsets(30.0, 30.0, 4) == (0,)  # Bandai Namco: one phase only
    assert phase_offsets(100.0, 30.0, 4) == (0,)  # not an integer multiple
    assert phase_offsets(120.0, 60.0, 4) == (0, 1)
    assert variant_id("cmu_mocap-01-01_01", 3, 0.85) == "cmu_mocap-01-01_01@p3@s0.85"
    assert variant_id("procedural-00002", 0, 2.0) == "procedural-00002@s2.0"
    assert variant_id("procedural-00002", 0, 1.0) == "procedural-00002"


def test_expand_variants_order_frames_and_limits() -> None:
    cmu = SequenceSource("c", "cmu:01", "bvh", "c.bvh", source_fps=120.0, source_frames=401)
    bandai = SequenceSource("b", "bandai:x", "bvh", "b.bvh", source_fps=30.0, source_frames=100)
    proc = SequenceSource("p", "procedural:0", "procedural", "procedural:0", duration_s=10.0)
    out, limited = expand_variants([cmu, bandai, proc], phases=2, speeds=(0.8, 1.25), fps=30.0)
    assert [s.id for s in out] == [
        "c@s0.8", "c@s1.25", "c@p2@s0.8", "c@p2@s1.25",
        "b@s0.8", "b@s1.25", "p@s0.8", "p@s1.25",
    ]  # fmt: skip
    assert {s.group for s in out} == {"c", "b", "p"}
    assert all(
        s.subject == {"c": "cmu:01", "b": "bandai:x", "p": "procedural:0"}[s.group] for s in out
    )
    # 401 file frames at 120 fps = 100.25 frames at 30 fps; at 0.8 x: 125.3; phase 2: 399 left.
    assert [s.estimated_frames for s in out] == [125, 80, 124, 79, 125, 80, 375, 240]
    assert sorted(limited) == ["b", "p"]
    assert "1 of 2 phases" in limited["b"] and "procedural" in limited["p"]
    plain, none = expand_variants([cmu, bandai, proc], fps=30.0)
    assert [s.id for s in plain] == ["c", "b", "p"] and none == {}
    assert [s.estimated_frames for s in plain] == [100, 100, 300]
    assert not any(s.is_variant for s in plain)
    bad_options = [
        ({"speeds": ()}, "empty"),
        ({"speeds": (0.4,)}, "outside"),
        ({"speeds": (1.0, 1.0)}, "repeat"),
        ({"phases": 0}, "phases"),
    ]
    for bad, message in bad_options:
        with pytest.raises(ValueError, match=message):
            expand_variants([cmu], fps=30.0, **bad)


def test_bad_variant_options_name_the_value(tmp_path: Path) -> None:
    assert parse_speeds("1.15, 0.85,1") == (0.85, 1.0, 1.15)
    for text, message in (("fast", "not a number"), ("0.3", "outside"), ("1,2.5", "outside"),
                          ("1,1.0", "twice"), ("", "not a number")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            parse_speeds(text)
    for kw in ({"phases": 0}, {"phases": 1.5}, {"speeds": ()}, {"speeds": (2.1,)}):
        key = next(iter(kw))
        with pytest.raises(REJECTED, match=f"SynthConfig.{key}|parameter '{key}'"):
            dataclasses.replace(CONFIG, **kw)
    assert with_variants(speeds=(1.2, 0.9)).speeds == (0.9, 1.2)  # canonical order


def test_phase_variant_of_a_120fps_file_equals_dropping_frames(bvh_dir: Path) -> None:
    path = bvh_dir / "07" / "07_01.bvh"
    for k in (1, 2, 3):
        phased = load_body_poses(path, time_offset_s=k / 120.0)
        dropped = load_body_poses(path, drop_leading_frames=k)  # Mixamo drops none by default
        assert phased.num_frames == dropped.num_frames == len(range(k, 80, 4))
        for name in ("keypoints_world_m", "keypoints_body_m", "Ts_world_body", "Rs_world_head"):
            np.testing.assert_array_equal(getattr(phased, name), getattr(dropped, name))


def test_build_variants_groups_content_and_resume(bvh_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    sources = [f"bvh:{bvh_dir}", "procedural:1"]
    first = build(out, sources, with_variants(2, (1.0, 1.5)))
    manifest = json.loads((out / "manifest.json").read_text())
    ids = [r["id"] for r in manifest["sequences"]]
    assert ids == [
        "bvh-07-07_01", "bvh-07-07_01@s1.5", "bvh-07-07_01@p2", "bvh-07-07_01@p2@s1.5",
        "procedural-00000", "procedural-00000@s1.5",
    ]  # fmt: skip
    # 12 frames each but the fast procedural one: its 13 generated frames played 1.5 x: 9.
    assert (first.built, first.reused, first.frames) == (6, 0, 5 * 12 + 9)
    groups = {r["id"]: r["group"] for r in manifest["sequences"]}
    assert set(groups.values()) == {"bvh-07-07_01", "procedural-00000"}
    assert {r["subject"] for r in manifest["sequences"] if r["kind"] == "bvh"} == {"mixamo:07"}
    assert manifest["variants"]["phases_limited"].keys() == {"procedural-00000"}
    assert first.phases_limited.keys() == {"procedural-00000"}
    assert manifest["config"]["phases"] == 2 and manifest["config"]["speeds"] == [1.0, 1.5]

    # Phase 2 is the file read from its 3rd frame; speed 1.5 is every 6th frame (a 20 fps read).
    path = bvh_dir / "07" / "07_01.bvh"
    p2, meta_p2 = seq(out, "bvh-07-07_01@p2")
    ref = load_body_poses(path, drop_leading_frames=2).keypoints_body_m[:12]
    np.testing.assert_array_equal(p2["keypoints_body_m"], ref.astype(np.float32))
    s15, meta_s15 = seq(out, "bvh-07-07_01@s1.5")
    ref = load_body_poses(path, target_fps=20.0).keypoints_body_m[:12]
    np.testing.assert_array_equal(s15["keypoints_body_m"], ref.astype(np.float32))
    assert meta_s15["fps"] == 30.0 and meta_s15["speed"] == 1.5 and meta_p2["phase_frames"] == 2
    # Procedural speed 1.5 (the fake generator asked at 20 fps): frame 2j is base frame 3j.
    base, meta_base = seq(out, "procedural-00000")
    fast, meta_fast = seq(out, "procedural-00000@s1.5")
    np.testing.assert_array_equal(fast["Ts_world_body"][0:8:2], base["Ts_world_body"][0:12:3])
    assert not np.array_equal(fast["Ts_world_body"][1], base["Ts_world_body"][1])
    # Same subject: same mount; own id: a resampled body shape, new appearance and pictures.
    b0, meta_b0 = seq(out, "bvh-07-07_01")
    shapes = {m["body_shape_index"] for m in (meta_b0, meta_p2, meta_s15)}
    assert len(shapes) == 3
    assert meta_b0["head_rig"] == meta_p2["head_rig"] == meta_s15["head_rig"]
    assert meta_b0["appearance"] != meta_p2["appearance"]
    assert meta_base["appearance"] != meta_fast["appearance"]

    # The same options again: a no-op. More phases: only the new sequences are built.
    files = sorted((out / "sequences").glob("*.npz"))
    mtimes = [p.stat().st_mtime_ns for p in files]
    again = build(out, sources, with_variants(2, (1.0, 1.5)))
    assert (again.built, again.reused) == (0, 6)
    assert [p.stat().st_mtime_ns for p in files] == mtimes
    more = build(out, sources, with_variants(4, (1.0, 1.5)))
    assert (more.built, more.reused) == (4, 6)
    assert [p.stat().st_mtime_ns for p in files] == mtimes
    # The real-time phase-0 sequences are those of a build without variants, hash included.
    plain = tmp_path / "plain"
    assert build(plain, sources, CONFIG).built == 2
    for sid in ("bvh-07-07_01", "procedural-00000"):
        a, meta_a = seq(plain, sid)
        b, meta_b = seq(out, sid)
        assert meta_a["config_hash"] == meta_b["config_hash"]
        np.testing.assert_array_equal(a["rgb_jpeg"], b["rgb_jpeg"])
    # Split by group: both groups land whole on one side each time.
    manifest = json.loads((out / "manifest.json").read_text())
    side = {i: "train" for i in manifest["split"]["train"]} | {
        i: "test" for i in manifest["split"]["test"]
    }
    for r in manifest["sequences"]:
        assert side[r["id"]] == side[r["group"]]


def test_procedural_speed_resamples_a_generated_motion(tmp_path: Path) -> None:
    from egopose.synthesis.backend import _default_generate_motion

    backend = dataclasses.replace(fake_backend(), generate_motion=_default_generate_motion)
    build(tmp_path / "ds", ["procedural:1"], with_variants(speeds=(1.0, 2.0)), backend=backend)
    base, _ = seq(tmp_path / "ds", "procedural-00000")
    fast, meta = seq(tmp_path / "ds", "procedural-00000@s2.0")
    # The base's 13 generated frames (M + 1) played twice as fast: frames 0, 2, ..., 12.
    assert len(base["frame_index"]) == 12 and len(fast["frame_index"]) == 7
    assert meta["fps"] == 30.0 and meta["speed"] == 2.0
    # Variant frame j is base frame 2j: body-local keypoints (free of the per-sequence floor
    # estimate) to float32 precision, and the hip's horizontal path.
    np.testing.assert_allclose(
        fast["keypoints_body_m"][:6], base["keypoints_body_m"][0:12:2], atol=1e-6
    )
    np.testing.assert_allclose(
        fast["Ts_world_body"][:6, [0, 2], 3], base["Ts_world_body"][0:12:2, [0, 2], 3], atol=1e-6
    )
    assert np.abs(np.diff(fast["keypoints_body_m"][:6], axis=0)).max() > 1e-3  # it moves


def test_bad_variant_options_fail_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="SynthConfig.speeds"):
        build(tmp_path / "ds", ["procedural:1"], with_variants(speeds=(3.0,)))
    assert not (tmp_path / "ds").exists()
    with pytest.raises(SynthError, match="repeat"):  # a config bypassing SynthConfig's checks
        cfg = with_variants()
        object.__setattr__(cfg, "speeds", (1.0, 1.0))
        build(tmp_path / "ds", ["procedural:1"], cfg)
    assert not (tmp_path / "ds").exists()


@st.composite
def grouped_ids(draw: st.DrawFn) -> tuple[list[str], dict[str, str], dict[str, str]]:
    sizes = draw(st.lists(st.integers(1, 5), min_size=2, max_size=30))
    n_subjects = draw(st.integers(2, 6))
    ids, groups, subjects = [], {}, {}
    for g, size in enumerate(sizes):
        subject = f"s{draw(st.integers(0, n_subjects - 1))}" if g > 1 else f"s{g}"
        for v in range(size):
            sid = variant_id(f"g{g:02d}", v, 1.0)
            ids.append(sid)
            groups[sid], subjects[sid] = f"g{g:02d}", subject
    return ids, groups, subjects


@settings(max_examples=60, deadline=None)
@given(data=grouped_ids(), seed=st.integers(0, 2**16))
def test_splits_never_separate_a_group(data: tuple, seed: int) -> None:
    ids, groups, subjects = data
    frames = {i: 10 + len(i) for i in ids}
    n_groups = len(set(groups.values()))
    for method in ("paper", "by-subject"):
        s = make_split(method, ids, subjects=subjects, frames=frames, seed=seed, groups=groups)
        assert sorted(s.train + s.test) == sorted(ids)
        test_groups = {groups[i] for i in s.test}
        assert not test_groups & {groups[i] for i in s.train}
        if method == "paper":
            assert len(test_groups) == int(round(n_groups * 0.25))
    # Without groups every id is its own group: the paper split of before.
    alone = make_split("paper", ids, subjects=subjects, frames=frames, seed=seed)
    own = make_split("paper", ids, subjects=subjects, frames=frames, seed=seed, groups={})
    assert alone == own and len(alone.test) == int(round(len(ids) * 0.25))


def test_a_group_across_subjects_is_an_error() -> None:
    with pytest.raises(ValueError, match="group 'g'"):
        make_split(
            "by-subject", ["a", "b", "c"], subjects={"a": "x", "b": "y", "c": "y"},
            frames={"a": 1, "b": 1, "c": 1}, seed=0, groups={"a": "g", "b": "g"},
        )  # fmt: skip
