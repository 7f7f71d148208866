"""Training data: whole-subject hold-out inside the train side, the in-memory pool against the
dataset reader, mirrored batches, the camera offset measured from the data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from egopose.data import SyntheticDataset
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.dataset import build_dataset
from egopose.training import augment
from egopose.training.data import FramePool, holdout_subjects, manifest_hash


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("train_data") / "ds"
    build_dataset(
        ["procedural:5"],
        root,
        SynthConfig(image_size=64, max_frames_per_sequence=20, seed=4),
        progress=False,
    )
    return root


def test_holdout_is_whole_subjects_of_the_train_side_only(dataset_root: Path) -> None:
    ds = SyntheticDataset(dataset_root, "train", fields=())
    train_ids, val_ids, subjects = holdout_subjects(ds, None, seed=0)
    test_ids = set(ds.split.test)
    assert test_ids and not (set(train_ids) | set(val_ids)) & test_ids
    assert set(train_ids) | set(val_ids) == set(ds.split.train)
    subj = {r["id"]: r["subject"] for r in ds.records}
    assert {subj[i] for i in val_ids} == set(subjects)
    assert not {subj[i] for i in train_ids} & set(subjects)
    assert holdout_subjects(ds, None, seed=0) == (train_ids, val_ids, subjects)
    named = subj[train_ids[0]]
    assert holdout_subjects(ds, [named], seed=0)[2] == [named]
    with pytest.raises(ValueError, match="not in the train split"):
        holdout_subjects(ds, ["cmu:99"], seed=0)
    with pytest.raises(ValueError, match="train side"):
        holdout_subjects(SyntheticDataset(dataset_root, "test", fields=()), None, seed=0)
    assert len(manifest_hash(ds)) == 64


def test_pool_matches_the_reader_and_mirrors_every_field(dataset_root: Path) -> None:
    ds = SyntheticDataset(dataset_root, "train", fields=("mask", "rgb"), window=30)
    pool = FramePool(ds, fields=("mask", "rgb"), window=30, name="train")
    assert len(pool) == len(ds)
    idx = np.array([0, 7, 25, len(ds) - 1])
    plain = pool.batch(idx)
    for k, i in enumerate(idx):
        s = ds[int(i)]
        np.testing.assert_array_equal(plain.keypoints_body_m[k].numpy(), s.keypoints_body_m)
        np.testing.assert_array_equal(plain.motion[k].numpy(), s.motion)
        np.testing.assert_array_equal(plain.mask[k].numpy(), s.mask)
        np.testing.assert_allclose(plain.rgb[k].permute(1, 2, 0).numpy() * 255, s.rgb, atol=1e-3)
    flip = np.array([True, False, True, False])
    m = pool.batch(idx, flip)
    assert m.pool == "train" and m.mirrored.tolist() == flip.tolist()
    cx = pool.camera.cx
    np.testing.assert_array_equal(
        m.keypoints_body_m[0].numpy(), augment.mirror_keypoints(plain.keypoints_body_m[0].numpy())
    )
    np.testing.assert_array_equal(m.keypoints_body_m[1], plain.keypoints_body_m[1])
    np.testing.assert_array_equal(m.f_body[2].numpy(), plain.f_body[2].numpy() * [-1, 1, 1])
    np.testing.assert_array_equal(m.motion[2].numpy(), augment.mirror_mhi(plain.motion[2].numpy()))
    np.testing.assert_array_equal(m.mask[0].numpy(), plain.mask[0].numpy()[:, ::-1])
    np.testing.assert_array_equal(m.rgb[2].numpy(), plain.rgb[2].numpy()[:, :, ::-1])
    np.testing.assert_allclose(
        m.hand_uv[0].numpy(), augment.mirror_uv(plain.hand_uv[0].numpy(), cx)
    )


def test_clips_stay_inside_sequences_and_camera_offset_is_measured(dataset_root: Path) -> None:
    ds = SyntheticDataset(dataset_root, "train", fields=())
    pool = FramePool(ds)
    starts = pool.clip_starts(8)
    # 20-frame sequences hold 13 clips of 8 frames each.
    assert len(starts) == 13 * ds.num_sequences
    assert (pool.sequence_of_frame[starts] == pool.sequence_of_frame[starts + 7]).all()
    lateral, up, forward = pool.head_to_camera_m()
    # The rig puts the camera 8.5 cm ahead of the head's axis, centred between the eyes (mount
    # jitter averages out), and above the procedural skeleton's head pivot.
    assert abs(lateral) < 0.01 and forward == pytest.approx(0.085, abs=0.01) and 0.0 < up < 0.15
