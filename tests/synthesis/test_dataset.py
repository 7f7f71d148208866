"""The dataset builder: determinism, resume, shards, workers, splits, visibility, bad input.

Uses the analytic fake backend (spheres at the keypoints, tests/synthesis/synth_fake_backend.py)
at 64x64 and a few frames per sequence, so the whole file runs in seconds; the real renderer is
exercised end to end in tests/commands/test_synth_cli.py.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # spawn workers inherit sys.path

from synth_fake_backend import SPHERE_RADIUS_M, fake_backend, tiny_bvh_text  # noqa: E402

from egopose.data import SyntheticDataset  # noqa: E402
from egopose.skeleton.keypoints import KEYPOINTS  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import SynthError, build_dataset, parse_shard  # noqa: E402
from egopose.synthesis.sources import discover_sources, parse_source_spec, seed_sequence  # noqa: E402
from egopose.synthesis.splits import make_split  # noqa: E402
from egopose.synthesis.visibility import KEYPOINT_PARTS, keypoint_visibility  # noqa: E402

CONFIG = SynthConfig(image_size=64, max_frames_per_sequence=12, batch_frames=5, seed=7)


def build(out: Path, sources: list[str], **kw) -> object:
    kw.setdefault("backend", fake_backend())
    kw.setdefault("progress", False)
    return build_dataset(sources, out, kw.pop("config", CONFIG), **kw)


def arrays_of(root: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for path in sorted((root / "sequences").glob("*.npz")):
        with np.load(path, allow_pickle=False) as npz:
            out[path.stem] = {k: npz[k] for k in npz.files}
    return out


def assert_same_arrays(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for seq in a:
        assert sorted(a[seq]) == sorted(b[seq])
        for name in a[seq]:
            np.testing.assert_array_equal(a[seq][name], b[seq][name], err_msg=f"{seq}/{name}")


def test_two_builds_are_identical(tmp_path: Path) -> None:
    r1 = build(tmp_path / "a", ["procedural:3"])
    r2 = build(tmp_path / "b", ["procedural:3"])
    assert r1.frames == r2.frames == 36
    assert_same_arrays(arrays_of(tmp_path / "a"), arrays_of(tmp_path / "b"))
    m1 = json.loads((tmp_path / "a" / "manifest.json").read_text())
    m2 = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert m1 == m2
    # A different seed changes the pictures.
    build(tmp_path / "c", ["procedural:3"], config=SynthConfig(**{**CONFIG.to_dict(), "seed": 8}))
    c = arrays_of(tmp_path / "c")
    assert not np.array_equal(
        c["procedural-00000"]["rgb_jpeg"], arrays_of(tmp_path / "a")["procedural-00000"]["rgb_jpeg"]
    )


def test_resume_is_a_no_op_and_a_config_change_rebuilds(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    first = build(out, ["procedural:3"])
    assert (first.built, first.reused) == (3, 0)
    files = sorted((out / "sequences").glob("*.npz"))
    mtimes = [p.stat().st_mtime_ns for p in files]
    manifest = json.loads((out / "manifest.json").read_text())
    again = build(out, ["procedural:3"])
    assert (again.built, again.reused) == (0, 3)
    assert [p.stat().st_mtime_ns for p in files] == mtimes
    assert json.loads((out / "manifest.json").read_text())["sequences"] == manifest["sequences"]
    # A half-written temporary file from an interrupted run is ignored by readers and resume.
    stale = out / "sequences" / ".procedural-00001.abc.npz.tmp"
    stale.write_bytes(b"partial")
    atomic_tmp = out / "sequences" / ".procedural-00001.npz.lk3hn6w0.tmp"  # egopose.atomic's
    atomic_tmp.write_bytes(b"partial")
    assert len(SyntheticDataset(out, "all")) == 36
    assert build(out, ["procedural:3"]).reused == 3
    assert not stale.exists() and not atomic_tmp.exists()  # an unsharded run cleans up
    # A changed content config rebuilds every sequence; the split alone does not.
    assert build(out, ["procedural:3"], split="by-subject").reused == 3
    changed = build(
        out, ["procedural:3"], config=SynthConfig(**{**CONFIG.to_dict(), "jpeg_quality": 50})
    )
    assert (changed.built, changed.reused) == (3, 0)


def test_shards_union_equals_full_build(tmp_path: Path) -> None:
    full = tmp_path / "full"
    build(full, ["procedural:5"])
    for i in range(3):
        build(tmp_path / f"s{i}", ["procedural:5"], shard=(i, 3))
        build(tmp_path / "shared", ["procedural:5"], shard=(i, 3))  # one folder for all shards
    shard_dirs = [tmp_path / f"s{i}" for i in range(3)]
    union = {}
    for d in shard_dirs:
        union.update(arrays_of(d))
    assert_same_arrays(arrays_of(full), union)
    # Shard i holds exactly the sequences whose discovery index % 3 == i.
    assert sorted(arrays_of(tmp_path / "s1")) == ["procedural-00001", "procedural-00004"]
    for roots in (shard_dirs, tmp_path / "shared"):
        merged = SyntheticDataset(roots, "all", fields=("mask",))
        whole = SyntheticDataset(full, "all", fields=("mask",))
        assert len(merged) == len(whole) == 60
        assert merged.sequence_ids == whole.sequence_ids
        np.testing.assert_array_equal(
            merged.array("keypoints_body_m"), whole.array("keypoints_body_m")
        )
        np.testing.assert_array_equal(merged[17].mask, whole[17].mask)
    partial = tmp_path / "partial"
    for i in range(2):
        build(partial, ["procedural:5"], shard=(i, 3))
    with pytest.raises(ValueError, match=r"shards \[2\] of 3"):
        SyntheticDataset(partial, "all")
    assert len(SyntheticDataset(partial, "all", allow_partial=True)) == 48


def test_workers_give_the_same_arrays_and_manifest(tmp_path: Path) -> None:
    # Clips of 4, 9 and 12 frames: a pool starts the longest first (egopose.synthesis.workers),
    # and the manifest still lists the sequences in task order.
    src = tmp_path / "bvh"
    for name, frames in (("a.bvh", 4), ("b.bvh", 9), ("c.bvh", 30)):
        (src / "01").mkdir(parents=True, exist_ok=True)
        (src / "01" / name).write_text(tiny_bvh_text(frames=frames))
    one = build(tmp_path / "one", [f"bvh:{src}", "procedural:2"], workers=1)
    two = build(tmp_path / "two", [f"bvh:{src}", "procedural:2"], workers=2)
    assert one.frames == two.frames == 4 + 9 + 12 + 12 + 12
    assert_same_arrays(arrays_of(tmp_path / "one"), arrays_of(tmp_path / "two"))
    m1 = json.loads((tmp_path / "one" / "manifest.json").read_text())
    m2 = json.loads((tmp_path / "two" / "manifest.json").read_text())
    assert [r["id"] for r in m1["sequences"]] == [r["id"] for r in m2["sequences"]]
    assert m1["sequences"] == m2["sequences"]


def test_a_short_clip_draws_fewer_backgrounds(tmp_path: Path) -> None:
    calls: list[int] = []
    base = fake_backend()

    def counting(*args, **kwargs):
        calls.append(1)
        return base.background(*args, **kwargs)

    backend = dataclasses.replace(base, background=counting)
    config = SynthConfig(**{**CONFIG.to_dict(), "frames_per_background": 5})
    build(tmp_path / "ds", ["procedural:1"], backend=backend, config=config)
    assert len(calls) == 3  # ceil(12 / 5)
    assert [config.num_backgrounds(n) for n in (1, 5, 6, 40, 41, 1000)] == [1, 1, 2, 8, 8, 8]
    assert SynthConfig().num_backgrounds(130) == 3  # a typical Bandai Namco clip at 30 fps
    for bad in (0, True):
        with pytest.raises(ValueError, match="frames_per_background"):
            SynthConfig(frames_per_background=bad)


def test_paper_split_is_three_to_one_and_by_subject_is_disjoint(tmp_path: Path) -> None:
    ids = [f"s{i:02d}" for i in range(240)]
    s = make_split("paper", ids, subjects={}, frames={}, seed=0)
    assert (len(s.train), len(s.test)) == (180, 60)
    assert make_split("paper", ids[::-1], subjects={}, frames={}, seed=0) == s  # order-free
    # by-subject: 6 subjects with CMU-like frame totals; the test side is near a quarter.
    subjects = {i: f"cmu:{int(i[1:]) % 6:02d}" for i in ids}
    frames = {i: 100 + 37 * (int(i[1:]) % 11) for i in ids}
    b = make_split("by-subject", ids, subjects=subjects, frames=frames, seed=0)
    assert not {subjects[i] for i in b.train} & {subjects[i] for i in b.test}
    frac = b.frames["test"] / (b.frames["train"] + b.frames["test"])
    assert abs(frac - 0.25) < 0.5 / 6  # one of six roughly equal subjects is 1/6 of the frames
    # many subjects (greedy path): still disjoint and close to 1/4
    many = {i: f"procedural:{int(i[1:])}" for i in ids}
    g = make_split("by-subject", ids, subjects=many, frames=frames, seed=3)
    gfrac = g.frames["test"] / (g.frames["train"] + g.frames["test"])
    assert abs(gfrac - 0.25) < 0.002
    # Stored in the dataset and readable.
    build(tmp_path / "ds", ["procedural:8"], split="by-subject")
    train = SyntheticDataset(tmp_path / "ds", "train")
    test = SyntheticDataset(tmp_path / "ds", "test")
    assert train.num_sequences + test.num_sequences == 8
    assert not set(train.sequence_ids) & set(test.sequence_ids)
    assert test.num_sequences == 2  # 8 equal-length subjects: 2 of 8 is exactly a quarter
    splits = json.loads((tmp_path / "ds" / "splits.json").read_text())
    assert sorted(splits["test"]) == sorted(test.sequence_ids)


def test_by_subject_exhaustive_finds_the_best_partition() -> None:
    ids = [f"q{i}" for i in range(6)]
    frames = dict(zip(ids, [400, 300, 250, 200, 120, 80], strict=True))
    subjects = {i: i for i in ids}
    s = make_split("by-subject", ids, subjects=subjects, frames=frames, seed=1)
    values = list(frames.values())
    best = min(
        abs(sum(v for n, v in enumerate(values) if m >> n & 1) - 1350 / 4) for m in range(1, 63)
    )
    assert best == 7.5  # 250 + 80 = 330
    assert abs(s.frames["test"] - 337.5) == best
    assert s.frames["train"] + s.frames["test"] == 1350


def test_keypoint_visibility_against_a_hand_made_depth_map() -> None:
    from egopose.camera import FisheyeCamera

    cam = FisheyeCamera.from_fov(32, 32, 180.0)
    p = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    depth = np.full((1, 32, 32), np.inf, np.float32)
    labels = np.zeros((1, 32, 32), np.uint8)
    own = np.zeros((4, 3), bool)
    own[1, 2] = True
    uv, in_fov, vis = keypoint_visibility(p, cam, depth, labels, own)
    assert in_fov.tolist() == [[True, True, True, False]]
    assert vis.tolist() == [[True, True, True, False]]
    np.testing.assert_allclose(uv[0, 0], [15.5, 15.5])
    # A foreign surface 10 cm in front occludes; 3 cm (inside the 4 cm tolerance) does not.
    depth[0, 15:17, 15:17] = 0.90
    labels[0, 15:17, 15:17] = 2
    _, _, vis = keypoint_visibility(p, cam, depth, labels, own, occlusion_tolerance_m=0.04)
    assert vis[0].tolist() == [False, True, False, False]  # point 1 owns label 2
    depth[0, 15:17, 15:17] = 0.97
    _, _, vis = keypoint_visibility(p, cam, depth, labels, own, occlusion_tolerance_m=0.04)
    assert vis[0].tolist() == [True, True, True, False]
    # Its own part hides it only deeper than own_part_depth_m.
    depth[0, 15:17, 15:17] = 0.70
    _, _, vis = keypoint_visibility(p, cam, depth, labels, own, own_part_depth_m=0.2)
    assert vis[0].tolist() == [False, False, False, False]


def test_stored_visibility_matches_an_independent_ray_cast(tmp_path: Path) -> None:
    build(tmp_path / "ds", ["procedural:3"])
    ds = SyntheticDataset(tmp_path / "ds", "all", fields=("mask", "labels"))
    cam = SynthConfig(image_size=64).camera()
    agree = total = 0
    for s in ds.frames():
        uv, valid = cam.project(s.keypoints_cam_m.astype(np.float64))
        np.testing.assert_allclose(s.uv[valid], uv[valid], atol=1e-3)
        np.testing.assert_array_equal(s.in_fov, valid)
        assert not np.any(s.visible & ~s.in_fov)
        # Exact ray to each keypoint against every other sphere (radius scaled by the shape).
        p = s.keypoints_cam_m.astype(np.float64)
        d = p / np.linalg.norm(p, axis=1, keepdims=True)
        dist = np.linalg.norm(p, axis=1)
        r = SPHERE_RADIUS_M * 1.2  # the largest shape scale: any hit within it is plausible
        for k in np.flatnonzero(s.in_fov):
            others = np.delete(np.arange(len(KEYPOINTS)), k)
            dc = p[others] @ d[k]
            perp = np.linalg.norm(p[others] - dc[:, None] * d[k], axis=1)
            blocked = np.any((perp < r * 0.8) & (dc + r < dist[k] - 0.04))
            clear = not np.any((perp < r * 1.2) & (dc - r < dist[k]))
            if blocked or clear:  # unambiguous cases only (no grazing spheres)
                total += 1
                agree += bool(s.visible[k]) == (not blocked)
        # A visible keypoint lands on a foreground pixel of its own part or of nothing nearer.
        for k in np.flatnonzero(s.visible):
            j, i = np.clip(np.rint(s.uv[k]).astype(int), 0, 63)
            if s.mask[i, j]:
                assert s.labels[i, j] > 0
    assert total > 100
    assert agree / total > 0.97


def test_reader_round_trip_is_exact(tmp_path: Path) -> None:
    from egopose.synthesis.storage import decode_jpeg, unpack_masks

    build(tmp_path / "ds", ["procedural:2"])
    ds = SyntheticDataset(tmp_path / "ds", "all", window=8)
    path = tmp_path / "ds" / "sequences" / "procedural-00001.npz"
    with np.load(path, allow_pickle=False) as npz:
        raw = {k: npz[k] for k in npz.files}
    assert all(a.dtype != object for a in raw.values())
    s = ds[12 + 5]
    assert s.sequence_id == "procedural-00001" and s.frame_index == 5
    np.testing.assert_array_equal(s.keypoints_body_m, raw["keypoints_body_m"][5])
    assert s.keypoints_body_m.dtype == np.float32
    np.testing.assert_array_equal(s.mask, unpack_masks(raw["mask_bits"][5], 64, 64))
    np.testing.assert_array_equal(s.mask, raw["labels"][5] > 0)  # fake: every hit has a part
    assert s.mask.sum() > 0
    jpeg = raw["rgb_jpeg"][raw["rgb_offsets"][5] : raw["rgb_offsets"][6]]
    np.testing.assert_array_equal(s.rgb, decode_jpeg(jpeg))
    np.testing.assert_allclose(s.motion[:, -1], raw["mhi"][5], rtol=0, atol=0)
    np.testing.assert_array_equal(ds.motion_windows(8)[17], s.motion)
    # Window before frame 0: "standing still at the first frame's height".
    first = ds[12]
    assert np.all(first.motion[:12, :-1] == 0) and np.all(first.motion[12] == raw["mhi"][0, 12])
    # g is camera height / standing camera height.
    meta = json.loads(raw["meta_json"].tobytes())
    np.testing.assert_allclose(
        raw["g"], raw["cam_height_m"] / meta["standing_cam_height_m"], rtol=1e-6
    )


def test_bad_bvh_is_skipped_and_recorded_or_fails_under_strict(tmp_path: Path) -> None:
    src = tmp_path / "bvh"
    (src / "07").mkdir(parents=True)
    (src / "07" / "07_01.bvh").write_text(tiny_bvh_text(frames=20))
    (src / "garbage.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zero\n")
    (src / "unmapped.bvh").write_text(
        tiny_bvh_text(
            frames=5,
            rename={"LeftUpLeg": "Wing", "RightUpLeg": "Fin", "LeftLeg": "A", "RightLeg": "B"},
        )
    )
    broken_motion = tiny_bvh_text(frames=20).replace("Frames: 20", "Frames: 40")
    (src / "short.bvh").write_text(broken_motion)
    report = build(tmp_path / "ds", [f"bvh:{src}", "procedural:1"])
    reasons = {Path(s["source"]).name: s["reason"] for s in report.skipped}
    assert sorted(reasons) == ["garbage.bvh", "short.bvh", "unmapped.bvh"]
    assert "BVHError" in reasons["garbage.bvh"] and "not a number" in reasons["garbage.bvh"]
    assert "RigMappingError" in reasons["unmapped.bvh"]
    assert "BVHError" in reasons["short.bvh"]
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert {s["reason"] for s in manifest["skipped"]} == set(reasons.values())
    assert [r["id"] for r in manifest["sequences"]] == ["bvh-07-07_01", "procedural-00000"]
    assert manifest["sequences"][0]["subject"] == "mixamo:07"  # the subject folder
    assert len(manifest["source_files"]) == 4
    assert all(len(h) == 64 for h in manifest["source_files"].values())
    with pytest.raises(SynthError, match="--strict"):
        build(tmp_path / "strict", [f"bvh:{src}"], strict=True)
    # A file that fails only when its motion is read, in a pool: the error comes through
    # whatever order the workers finish in (egopose.synthesis.workers, "urgent" results).
    late = tmp_path / "late"
    (late / "07").mkdir(parents=True)
    (late / "07" / "07_01.bvh").write_text(tiny_bvh_text(frames=20))
    (late / "short.bvh").write_text(broken_motion)
    with pytest.raises(SynthError, match=r"--strict: .*short\.bvh: BVHError"):
        build(tmp_path / "strict2", [f"bvh:{late}", "procedural:2"], strict=True, workers=2)


def test_manifest_tsv_names_subjects_and_checks_hashes(tmp_path: Path) -> None:
    import hashlib

    src = tmp_path / "bandai"
    src.mkdir()
    text = tiny_bvh_text(frames=10)
    for name in ("a.bvh", "b.bvh", "c.bvh"):
        (src / name).write_text(text)
    sha = hashlib.sha256(text.encode()).hexdigest()
    (src / "MANIFEST.tsv").write_text(
        "file\tsubject\tsha256\n"
        f"a.bvh\tperformer7\t{sha}\nb.bvh\tunknown\t{sha}\nc.bvh\tx\t{'0' * 64}\n"
    )
    seqs, skipped = discover_sources([parse_source_spec(f"bvh:{src}")], seed=0, fps=30.0)
    assert [s.subject for s in seqs] == ["mixamo:performer7", "mixamo:unknown"]
    assert [s.sha256 for s in seqs] == [sha, sha]
    assert len(skipped) == 1 and "differs from MANIFEST.tsv" in skipped[0].reason


def test_bad_arguments_fail_before_any_work(tmp_path: Path) -> None:
    for bad in ("bvh:", "nope:3", "procedural:x", "procedural:0", f"bvh:{tmp_path / 'missing'}"):
        with pytest.raises(SynthError, match="--source"):
            build(tmp_path / "ds", [bad])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SynthError, match="no \\*.bvh"):
        build(tmp_path / "ds", [f"bvh:{tmp_path / 'empty'}"])
    with pytest.raises(SynthError, match="split"):
        build(tmp_path / "ds", ["procedural:2"], split="random")
    assert not (tmp_path / "ds").exists()
    for bad in ("3/3", "-1/2", "1", "a/b", "0/0"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard(bad)
    assert parse_shard("2/5") == (2, 5)


def test_seeds_depend_on_names_not_order() -> None:
    a = seed_sequence(3, "sequence", "cmu-01-01_01").generate_state(4)
    b = seed_sequence(3, "sequence", "cmu-01-01_01").generate_state(4)
    c = seed_sequence(3, "sequence", "cmu-01-01_02").generate_state(4)
    d = seed_sequence(4, "sequence", "cmu-01-01_01").generate_state(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, d)


def test_every_keypoint_has_parts() -> None:
    assert set(KEYPOINT_PARTS) == set(KEYPOINTS)
