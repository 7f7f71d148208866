"""Stage-1 masks predicted once per frame before training: equal to the per-batch shape-net
masks, mirrored by an exact flip, cached on disk and reused."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch

from egopose.data import SyntheticDataset
from egopose.models import ModelConfig, ShapeNet
from egopose.runs.inputs import resize_rgb
from egopose.training.data import FramePool, open_training_data
from egopose.training.frame_inputs import PoseInputs


def _net(rgb: torch.Tensor) -> ShapeNet:
    """An untrained shape net (seeded) whose last bias puts the median logit of ``rgb`` at 0:
    its masks are irregular, so a flip is visible."""
    torch.manual_seed(0)
    net = ShapeNet(ModelConfig.preset("cpu")).eval().requires_grad_(False)
    last = [m for m in net.head.modules() if isinstance(m, torch.nn.Conv2d)][-1]
    last.bias -= net(resize_rgb(rgb, net.cfg.image_size)).median()
    return net


def _inputs(data, net) -> PoseInputs:
    cfg = ModelConfig.preset("cpu")
    return PoseInputs(
        cfg, data.train.camera, data.info.head_to_camera_m,
        mask_source="shape_net", shape_net=net,
    )  # fmt: skip


def test_precomputed_masks_equal_the_nets_and_mirror_exactly(
    tiny_dataset: Path, tmp_path: Path
) -> None:
    data = open_training_data([tiny_dataset], fields=("rgb",), window=30, val_subjects=None, seed=0)
    net = _net(data.train.batch(np.arange(4)).rgb)
    lazy, pre = _inputs(data, net), _inputs(data, net)
    assert pre.needs_rgb
    pre.precompute([data.train, data.val], cache_dir=tmp_path, cache_key="k")
    assert not pre.needs_rgb and lazy.needs_rgb
    idx = np.arange(0, len(data.train), 3)
    mirror = np.arange(len(idx)) % 2 == 1
    plain = data.train.batch(idx)
    with torch.no_grad():
        want = net.predict_mask(resize_rgb(plain.rgb, net.cfg.image_size)).numpy()
    got = pre.masks(data.train.batch(idx, mirror, rgb=False)).numpy()
    assert got.shape == want.shape and got.dtype == bool
    assert 0.05 < want.mean() < 0.95 and (want != want[..., ::-1]).any()
    np.testing.assert_array_equal(got[~mirror], want[~mirror])
    np.testing.assert_array_equal(got[mirror], want[mirror][..., ::-1])
    np.testing.assert_array_equal(lazy.masks(plain).numpy(), want)  # the per-batch path
    # The cache: one file per sequence, reused (a net that would give other masks is never run).
    ids = [*data.train.sequence_ids, *data.val.sequence_ids]
    files = sorted(p.name for p in tmp_path.glob("*.npy"))
    assert len(files) == len(ids) and sorted(f.rsplit("-", 1)[0] for f in files) == sorted(ids)
    reused = _inputs(data, copy.deepcopy(net))
    reused.shape_net.predict_mask = None  # type: ignore[assignment]  # fails if it runs
    reused.precompute([data.train, data.val], cache_dir=tmp_path, cache_key="k")
    np.testing.assert_array_equal(reused._pool_masks["train"], pre._pool_masks["train"])
    # Another pool of some of the same sequences (another --sources view) reuses their files
    # and predicts only the rest.
    dataset = SyntheticDataset(tiny_dataset, "train", fields=())
    part = FramePool(dataset, data.train.sequence_ids[1:], fields=("rgb",), name="p")
    calls: list[int] = []
    inner = net.predict_mask

    def counting(rgb: torch.Tensor) -> torch.Tensor:
        calls.append(len(rgb))
        return inner(rgb)

    partial = _inputs(data, copy.deepcopy(net))
    partial.shape_net.predict_mask = counting  # type: ignore[assignment]
    partial.precompute([part], cache_dir=tmp_path, cache_key="k")
    assert calls == []
    first = int(np.sum(data.train.sequence_of_frame == 0))
    np.testing.assert_array_equal(partial._pool_masks["p"], pre._pool_masks["train"][first:])
    # Another key (another shape run or dataset) does not reuse it.
    other = _inputs(data, net)
    other.precompute([data.train], cache_dir=tmp_path, cache_key="other")
    assert len(list(tmp_path.glob("*.npy"))) == len(ids) + len(data.train.sequence_ids)
