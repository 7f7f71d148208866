"""Clips shorter than the motion window (HDM05 has 14 frames at 30 fps): every frame is a
sample whose window is padded by the one rule (standing still at the first frame), the
``stage1_rnn`` clips keep the clip, and the synth report counts the padded frames per source.

A 14-frame toeless ("Daz-friendly") BVH and two 40-frame procedural sequences, rendered by the
analytic fake backend (tests/synthesis/synth_fake_backend.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TESTS / "synthesis"))
sys.path.insert(0, str(TESTS / "skeleton"))

from daz_friendly_bvh import daz_friendly_joints, write_bvh  # noqa: E402
from synth_fake_backend import fake_backend  # noqa: E402

from egopose.data import SyntheticDataset  # noqa: E402
from egopose.features import HEIGHT_ROW, padded_window_frames, window_frame_indices  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import build_dataset  # noqa: E402
from egopose.training.data import FramePool  # noqa: E402

WINDOW = 30


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    tmp = tmp_path_factory.mktemp("short")
    clips = tmp / "short_clips"
    clips.mkdir()
    write_bvh(clips / "hop.bvh", daz_friendly_joints(), {}, 14)
    config = SynthConfig(image_size=64, max_frames_per_sequence=40, batch_frames=20, seed=5)
    report = build_dataset(
        [f"bvh:{clips}", "procedural:2"],
        tmp / "ds",
        config,
        backend=fake_backend(),
        progress=False,
    )
    return tmp / "ds", report


def test_synth_report_counts_frames_whose_window_starts_before_the_clip(built) -> None:
    root, report = built
    expected = {
        "window": WINDOW,
        "by_source": {
            "short_clips": {
                "sequences": 1,
                "frames": 14,
                "padded_frames": 14,
                "shorter_than_window": 1,
            },
            "procedural": {
                "sequences": 2,
                "frames": 80,
                "padded_frames": 58,
                "shorter_than_window": 0,
            },
        },
    }
    assert report.window_padding == expected
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["window_padding"] == expected
    assert padded_window_frames(14, WINDOW) == 14 and padded_window_frames(40, WINDOW) == 29
    # The toeless rig's derived toes are recorded with the sequence.
    ds = SyntheticDataset(root, "all", fields=())
    s = [r["source"].endswith("hop.bvh") for r in ds.records].index(True)
    meta = ds.sequence(s).meta
    assert meta["rig"] == "daz"
    assert {k: v["method"] for k, v in meta["derived_keypoints"].items()} == {
        "left_toe": "end_site",
        "right_toe": "end_site",
    }


def test_a_14_frame_clip_gives_14_samples_with_standing_still_windows(built) -> None:
    root, _ = built
    ds = SyntheticDataset(root, "all", fields=())
    s = [r["source"].endswith("hop.bvh") for r in ds.records].index(True)
    sid = ds.records[s]["id"]
    columns = np.asarray(ds.sequence(s)["mhi"], np.float64).T  # (13, 14)
    assert columns.shape == (13, 14)
    pool = FramePool(ds, [sid], window=WINDOW)
    assert len(pool) == 14 and pool.motion is not None
    np.testing.assert_array_equal(
        pool.motion, ds.motion_windows(WINDOW)[ds._starts[s] : ds._starts[s + 1]]
    )
    standing = np.zeros(13)
    standing[HEIGHT_ROW] = columns[HEIGHT_ROW, 0]
    assert np.array_equal(columns[:, 0], standing)  # no motion into the first frame
    for t in range(14):
        pad = WINDOW - 1 - t
        window = pool.motion[t].astype(np.float64)
        # padding: the first column repeated (zero rotation and translation, its height) ...
        np.testing.assert_allclose(window[:, :pad], np.tile(standing[:, None], (1, pad)), atol=1e-7)
        # ... then the clip's own columns 0..t
        np.testing.assert_allclose(window[:, pad:], columns[:, : t + 1], atol=1e-7)
    assert float(np.abs(columns[9:12, 1:]).max()) > 0.01  # the clip moves: the test can fail

    # stage1_rnn clips: the 14-frame sequence is one 16-frame clip, its first frame repeated.
    clips = pool.clips(16)
    assert clips.tolist() == [[0, 0, *range(14)]]
    assert pool.clip_starts(16).size == 0  # (a full-length clip does not fit)
    np.testing.assert_array_equal(window_frame_indices(np.array([13]), np.array([0]), 16), clips)


def test_full_length_sequences_keep_their_clips(built) -> None:
    root, _ = built
    ds = SyntheticDataset(root, "all", fields=())
    ids = [r["id"] for r in ds.records if r["kind"] == "procedural"]
    pool = FramePool(ds, ids)
    starts = pool.clip_starts(16)
    assert len(starts) == 2 * (40 - 16 + 1)
    np.testing.assert_array_equal(pool.clips(16), starts[:, None] + np.arange(16))
