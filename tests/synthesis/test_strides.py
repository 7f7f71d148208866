"""Per-source frame strides (``--source-stride``): ceil(L / k) stored frames, every pose array
and motion window equal to the unstrided sequence's at frames 0, k, 2k, ..., the motion windows
cut at the full rate, the record and hash, and clip tasks training on unstrided sequences only.

Uses the analytic fake backend at 16x16 (tests/synthesis/synth_fake_backend.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from synth_fake_backend import fake_backend  # noqa: E402

from egopose.data import SyntheticDataset  # noqa: E402
from egopose.features import mhi_windows  # noqa: E402
from egopose.motion import generate_sequence  # noqa: E402
from egopose.motion.folder import write_motion_folder  # noqa: E402
from egopose.synthesis import storage  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import SynthError, build_dataset  # noqa: E402
from egopose.synthesis.integrity import check_sequence_file  # noqa: E402
from egopose.synthesis.strides import parse_source_strides, stride_frames  # noqa: E402
from egopose.training.data import FramePool, open_training_data  # noqa: E402

CONFIG = SynthConfig(image_size=16, max_frames_per_sequence=33, batch_frames=8, seed=5)
WINDOW = 30
POSE = ("keypoints_body_m", "keypoints_cam_m", "f_body", "u_body", "Ts_world_cam",
        "Ts_world_body", "cam_height_m", "g", "uv", "in_fov", "visible", "hand_uv")  # fmt: skip


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("strides")
    studio = root / "studio"
    write_motion_folder(
        [generate_sequence(s, 2.0, 30.0) for s in (200, 201)],
        studio,
        ["take_a.bvh", "take_b.bvh"],
        ["actor_a", "actor_b"],
    )
    out = {"studio": studio}
    for name, strides in (("plain", {}), ("strided", {"studio": 2}), ("three", {"studio": 3})):
        build_dataset(
            ["procedural:4", f"bvh:{studio}"], root / name, CONFIG, backend=fake_backend(),
            progress=False, train_only=["studio"], source_strides=strides,
        )  # fmt: skip
        out[name] = root / name
    return out


def _records(root: Path) -> dict[str, dict]:
    return {r["id"]: r for r in storage.read_json(root / "manifest.json")["sequences"]}


def test_parse_and_count() -> None:
    assert parse_source_strides(["bandai_namco_2=4", "hdm05=2"]) == {
        "bandai_namco_2": 4,
        "hdm05": 2,
    }
    for bad, match in (("hdm05", "want NAME=K"), ("=2", "want NAME=K"), ("x=two", "integer"),
                       ("x=0", ">= 1")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            parse_source_strides([bad])
    with pytest.raises(ValueError, match="given twice"):
        parse_source_strides(["x=2", "x=3"])
    assert [stride_frames(n, k) for n, k in ((41, 1), (41, 2), (41, 3), (40, 2), (1, 4))] == [
        41, 21, 14, 20, 1,
    ]  # fmt: skip


def test_strided_records_and_arrays_equal_the_unstrided_at_every_kth_frame(
    builds: dict[str, Path],
) -> None:
    plain, strided, three = (_records(builds[k]) for k in ("plain", "strided", "three"))
    studio = sorted(i for i in plain if i.startswith("studio-"))
    assert len(studio) == 2
    for sid in studio:
        loaded = plain[sid]["frames"]
        assert loaded == 33 and plain[sid]["stride"] == 1 and plain[sid]["loaded_frames"] == 33
        assert (strided[sid]["frames"], strided[sid]["stride"]) == (17, 2)  # ceil(33 / 2)
        assert (three[sid]["frames"], three[sid]["stride"]) == (11, 3)  # ceil(33 / 3)
        assert strided[sid]["loaded_frames"] == three[sid]["loaded_frames"] == 33
        assert len({plain[sid]["config_hash"], strided[sid]["config_hash"],
                    three[sid]["config_hash"]}) == 3  # fmt: skip
        with (
            np.load(builds["plain"] / plain[sid]["file"]) as a,
            np.load(builds["strided"] / strided[sid]["file"]) as b,
        ):
            np.testing.assert_array_equal(b["frame_index"], np.arange(0, 33, 2))
            for name in POSE:
                np.testing.assert_array_equal(b[name], a[name][::2], err_msg=name)
            # The motion history keeps every full-rate column of the loaded sequence.
            assert b["mhi"].shape == (33, 13)
            np.testing.assert_array_equal(b["mhi"], a["mhi"])
            assert b["mask_bits"].shape[0] == len(b["rgb_offsets"]) - 1 == 17
        check = check_sequence_file(
            builds["strided"] / strided[sid]["file"], frames=17,
            sha256=strided[sid]["file_sha256"], deep=True,
        )  # fmt: skip
        assert check.ok, check.problems
    for sid in set(plain) - set(studio):  # unstrided sources keep their hashes and frames
        assert strided[sid]["config_hash"] == plain[sid]["config_hash"]
        assert strided[sid]["frames"] == plain[sid]["frames"] and strided[sid]["stride"] == 1
    manifest = storage.read_json(builds["strided"] / "manifest.json")
    assert manifest["source_strides"] == {"studio": 2}
    # Padded windows: stored frames j*2 < 29, i.e. 15 of each 17-frame studio sequence.
    pad = manifest["window_padding"]["by_source"]["studio"]
    assert pad == {"sequences": 2, "frames": 34, "padded_frames": 30, "shorter_than_window": 0}


def test_motion_windows_are_cut_at_the_full_rate(builds: dict[str, Path]) -> None:
    plain = SyntheticDataset(builds["plain"], "train", fields=(), window=WINDOW)
    strided = SyntheticDataset(builds["strided"], "train", fields=(), window=WINDOW)
    assert plain.sequence_ids == strided.sequence_ids
    for s, sid in enumerate(strided.sequence_ids):
        full = plain.sequence(s).motion_windows(WINDOW)
        step = 2 if sid.startswith("studio-") else 1
        np.testing.assert_array_equal(strided.sequence(s).motion_windows(WINDOW), full[::step])
        np.testing.assert_array_equal(
            strided.sequence(s).frame_mhi(), plain.sequence(s)["mhi"][::step]
        )
    # Stored frame 5 of a strided sequence is frame 10 of the loaded one: its window ends there.
    s = next(k for k, sid in enumerate(strided.sequence_ids) if sid.startswith("studio-"))
    k = strided._starts[s] + 5
    columns = plain.sequence(s)["mhi"].T.astype(np.float64)
    assert strided[k].frame_index == 10 and strided[k].time_s == pytest.approx(10 / 30)
    np.testing.assert_allclose(strided[k].motion, mhi_windows(columns, WINDOW)[10], atol=1e-7)
    pool = FramePool(strided, window=WINDOW)
    assert pool.motion is not None
    np.testing.assert_array_equal(pool.motion, strided.motion_windows(WINDOW))
    assert strided.array("mhi").shape == (len(strided), 13)


def test_clip_tasks_train_on_unstrided_sequences_only(builds: dict[str, Path]) -> None:
    kw = {"fields": (), "window": None, "val_subjects": None, "seed": 0}
    every = open_training_data([builds["strided"]], **kw)
    full_rate = open_training_data([builds["strided"]], full_rate_only=True, **kw)
    studio = {i for i in every.train.sequence_ids if i.startswith("studio-")}
    assert len(studio) == 2
    assert set(full_rate.train.sequence_ids) == set(every.train.sequence_ids) - studio
    assert len(every.train) - len(full_rate.train) == 34
    assert full_rate.val.sequence_ids == every.val.sequence_ids  # validation is never strided


def test_only_train_only_sources_may_be_strided(builds: dict[str, Path]) -> None:
    out = builds["plain"].parent / "bad"
    kw = {"backend": fake_backend(), "progress": False}
    with pytest.raises(SynthError, match="studio is not a --train-only source"):
        build_dataset([f"bvh:{builds['studio']}", "procedural:2"], out, CONFIG,
                      source_strides={"studio": 2}, **kw)  # fmt: skip
    with pytest.raises(SynthError, match="--source-stride: unknown source 'nope'"):
        build_dataset(["procedural:2"], out, CONFIG, source_strides={"nope": 2}, **kw)
    assert not out.exists()
