"""Storage round trips and the dataset readers (SyntheticDataset, TorchFrames, collate)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "synthesis"))

from synth_fake_backend import fake_backend  # noqa: E402

from egopose.data import (  # noqa: E402
    DatasetError,
    SyntheticDataset,
    TorchFrames,
    collate_samples,
    dataset_statistics,
)
from egopose.synthesis import storage  # noqa: E402
from egopose.synthesis.config import SynthConfig  # noqa: E402
from egopose.synthesis.dataset import build_dataset  # noqa: E402

CONFIG = SynthConfig(image_size=48, max_frames_per_sequence=10, batch_frames=4, seed=1)


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    build_dataset(["procedural:4"], root, CONFIG, backend=fake_backend(), progress=False)
    return root


@pytest.mark.parametrize(("h", "w"), [(5, 7), (48, 48), (1, 9)])
def test_mask_bits_round_trip(h: int, w: int) -> None:
    rng = np.random.default_rng(h * w)
    masks = rng.random((3, h, w)) < 0.4
    bits = storage.pack_masks(masks)
    assert bits.shape == (3, (h * w + 7) // 8) and bits.dtype == np.uint8
    np.testing.assert_array_equal(storage.unpack_masks(bits, h, w), masks)


def test_jpeg_round_trip_is_close_and_keeps_rgb_order() -> None:
    img = np.zeros((32, 32, 3), np.uint8)
    img[..., 0] = 200  # red, with a smooth green ramp (JPEG keeps smooth colour well)
    img[..., 1] = np.linspace(0, 120, 32).astype(np.uint8)[None, :]
    out = storage.decode_jpeg(np.frombuffer(storage.encode_jpeg(img, 95), np.uint8))
    assert out.shape == img.shape
    assert np.abs(out.astype(int) - img).mean() < 2.0
    assert out[0, 0, 0] > 180 and out[0, 0, 2] < 30  # still red, not blue


def test_sequence_file_is_pickle_free_and_exact(dataset_root: Path) -> None:
    path = dataset_root / "sequences" / "procedural-00002.npz"
    with np.load(path, allow_pickle=False) as npz:
        assert set(npz.files) == set(storage.SEQUENCE_ARRAYS)
        for name in npz.files:
            assert npz[name].dtype == np.dtype(storage.SEQUENCE_ARRAYS[name][0]), name
        kp = npz["keypoints_body_m"]
        offsets = npz["rgb_offsets"]
        assert offsets[0] == 0 and offsets[-1] == npz["rgb_jpeg"].size
        assert np.all(np.diff(offsets) > 100)
    ds = SyntheticDataset(dataset_root, "all")
    start = ds.sequence_ids.index("procedural-00002") * 10
    np.testing.assert_array_equal(np.stack([ds[start + k].keypoints_body_m for k in range(10)]), kp)
    meta = storage.read_sequence_meta(path)
    assert meta is not None and meta["id"] == "procedural-00002" and len(meta["config_hash"]) == 64


def test_write_sequence_rejects_bad_members(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="missing"):
        storage.write_sequence(tmp_path / "x.npz", {"g": np.zeros(3, np.float32)}, {})
    assert not list(tmp_path.iterdir())  # nothing half-written
    truncated = tmp_path / "t.npz"
    truncated.write_bytes(b"PK\x03\x04 not really a zip")
    assert storage.read_sequence_meta(truncated) is None


def test_splits_partition_the_frames(dataset_root: Path) -> None:
    train = SyntheticDataset(dataset_root, "train", fields=())
    test = SyntheticDataset(dataset_root, "test", fields=())
    every = SyntheticDataset(dataset_root, "all", fields=())
    assert (train.num_sequences, test.num_sequences) == (3, 1)  # round(4 / 4) = 1 test
    assert len(train) + len(test) == len(every) == 40
    assert sorted(train.sequence_ids + test.sequence_ids) == sorted(every.sequence_ids)
    with pytest.raises(IndexError):
        every[40]
    assert every[-1].frame_index == 9


def test_motion_windows_stay_inside_their_sequence(dataset_root: Path) -> None:
    ds = SyntheticDataset(dataset_root, "all", fields=(), window=4)
    windows = ds.motion_windows(4)
    assert windows.shape == (40, 13, 4)
    mhi = ds.array("mhi")  # (40, 13): row t = column t
    # Frame 10 is the first frame of the second sequence: its window is padding + its own column.
    np.testing.assert_array_equal(windows[10, :, -1], mhi[10])
    assert np.all(windows[10, :12, :-1] == 0)
    np.testing.assert_array_equal(windows[13], mhi[10:14].T)
    np.testing.assert_array_equal(ds[13].motion, windows[13])


def test_torch_adapter_and_collate(dataset_root: Path) -> None:
    import torch

    ds = SyntheticDataset(dataset_root, "all", window=5)
    frames = TorchFrames(ds)
    loader = torch.utils.data.DataLoader(frames, batch_size=6, collate_fn=collate_samples)
    batch = next(iter(loader))
    assert batch.rgb.shape == (6, 3, 48, 48) and batch.rgb.dtype == torch.float32
    assert 0.0 <= float(batch.rgb.min()) and float(batch.rgb.max()) <= 1.0
    assert batch.mask.shape == (6, 48, 48) and batch.mask.dtype == torch.bool
    assert batch.labels.dtype == torch.int64 and batch.motion.shape == (6, 13, 5)
    np.testing.assert_array_equal(batch.keypoints_body_m[3].numpy(), ds[3].keypoints_body_m)
    np.testing.assert_allclose(
        batch.rgb[2].permute(1, 2, 0).numpy() * 255.0, ds[2].rgb.astype(np.float32), atol=1e-3
    )
    batches = frames.sequence_batches(7, seed=0, sequences_per_block=2)
    flat = [i for b in batches for i in b]
    assert sorted(flat) == list(range(40))
    for b in batches:  # each batch stays within one block of two sequences
        assert len({ds.locate(i)[0] for i in b}) <= 2


def test_statistics_count_what_the_arrays_say(dataset_root: Path) -> None:
    ds = SyntheticDataset(dataset_root, "all", fields=("mask", "labels"))
    stats = dataset_statistics(ds)
    masks = np.stack([s.mask for s in ds.frames()])
    labels = np.stack([s.labels for s in ds.frames()])
    vis = ds.array("visible")
    assert stats["frames"] == 40 and stats["sequences"] == 4
    assert stats["any_part_visible"] == pytest.approx(masks.reshape(40, -1).any(1).mean())
    assert stats["any_keypoint_visible"] == pytest.approx(vis.any(1).mean())
    assert stats["keypoint_visible"]["left_toe"] == pytest.approx(vis[:, 12].mean())
    torso = list(ds.sequence(0).meta["part_names"]).index("torso")
    assert stats["part_visible"]["torso"] == pytest.approx(
        (labels == torso).reshape(40, -1).any(1).mean()
    )
    assert sum(stats["g_histogram"]["counts"]) == 40
    g = ds.array("g")
    assert stats["g_standing_fraction"] == pytest.approx((g >= 0.9).mean())
    json.dumps(stats)  # JSON-ready


def test_merging_folders_with_different_configs_fails(tmp_path: Path, dataset_root: Path) -> None:
    other = tmp_path / "other"
    cfg = SynthConfig(**{**CONFIG.to_dict(), "jpeg_quality": 60})
    build_dataset(
        ["procedural:4"], other, cfg, backend=fake_backend(), progress=False, shard=(1, 2)
    )
    with pytest.raises(DatasetError, match="different config"):
        SyntheticDataset([dataset_root, other], "all")
    with pytest.raises(DatasetError, match="no manifest"):
        SyntheticDataset(tmp_path, "all")
    with pytest.raises(ValueError, match="split"):
        SyntheticDataset(dataset_root, "validation")
    with pytest.raises(ValueError, match="unknown fields"):
        SyntheticDataset(dataset_root, "all", fields=("depth",))
