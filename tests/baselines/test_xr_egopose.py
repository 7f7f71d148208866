"""xr-egopose: ground-truth heat maps (reference values, visibility, mirror), the reconstruction
loss, and the network's two branches."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from egopose.baselines import (
    XREgoPose,
    XREgoPoseConfig,
    heatmap_reconstruction_loss,
    keypoint_heatmaps,
)
from egopose.training import augment


def test_heatmap_reference_values() -> None:
    # image 128 px, heat map 64: cell (i, j) is centred at image pixel 2 j + 0.5.
    uv = torch.tensor([[[2 * 10 + 0.5, 2 * 20 + 0.5], [0.0, 0.0]]])
    heat = keypoint_heatmaps(uv, torch.tensor([[True, False]]), image_size=128, size=64,
                             sigma_px=2.0)  # fmt: skip
    assert heat.shape == (1, 2, 64, 64)
    assert float(heat[0, 0, 20, 10]) == pytest.approx(1.0, abs=1e-6)
    assert float(heat[0, 0, 20, 11]) == pytest.approx(math.exp(-1 / 8), abs=1e-6)
    assert float(heat[0, 0, 22, 12]) == pytest.approx(math.exp(-8 / 8), abs=1e-6)
    assert int(heat[0, 0].argmax()) == 20 * 64 + 10
    assert float(heat[0, 1].abs().max()) == 0.0  # a hidden keypoint has an empty map


def test_heatmaps_of_the_mirrored_frame_are_the_flipped_maps() -> None:
    rng = np.random.default_rng(0)
    size = 64
    cx = (size - 1) / 2
    uv = rng.uniform(0, size - 1, (3, 17, 2)).astype(np.float32)
    vis = rng.random((3, 17)) < 0.6
    heat = keypoint_heatmaps(torch.from_numpy(uv), torch.from_numpy(vis), image_size=size,
                             size=size, sigma_px=1.5)  # fmt: skip
    mirrored = keypoint_heatmaps(
        torch.from_numpy(augment.mirror_uv(uv, cx)),
        torch.from_numpy(augment.mirror_flags(vis)),
        image_size=size,
        size=size,
        sigma_px=1.5,
    )
    expected = heat[:, augment.MIRRORED_KEYPOINT_ORDER].flip(-1)
    torch.testing.assert_close(mirrored, expected, atol=1e-6, rtol=0)


def test_reconstruction_loss_reference_value() -> None:
    sigma = 1.5
    uv = torch.tensor([[[32.0, 32.0]] * 17])
    vis = torch.zeros(1, 17, dtype=torch.bool)
    vis[0, 0] = True
    target = keypoint_heatmaps(uv, vis, image_size=64, size=64, sigma_px=sigma)
    assert float(heatmap_reconstruction_loss(target, target)[0]) == 0.0
    missed = float(heatmap_reconstruction_loss(torch.zeros_like(target), target)[0])
    # sum of exp(-r²/σ²) over the grid ≈ π σ², averaged over the 17 maps
    assert missed == pytest.approx(math.pi * sigma**2 / 17, rel=1e-3)


def test_network_branches_and_gradients() -> None:
    torch.manual_seed(0)
    net = XREgoPose(XREgoPoseConfig(width=8, embedding_dim=16, hidden=32))
    x = torch.rand(2, 17, 64, 64)
    out = net(x)
    assert out.keypoints.shape == (2, 17, 3) and out.heatmaps is not None
    assert out.heatmaps.shape == x.shape
    heatmap_reconstruction_loss(out.heatmaps, x).sum().backward()
    # the reconstruction trains the encoder and the decoder, not the pose heads
    assert net.encoder[0][0][0].weight.grad.abs().sum() > 0
    assert net.decoder[-1].weight.grad.abs().sum() > 0
    assert net.heads.keypoints[0].weight.grad is None


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="heatmap_size"):
        XREgoPoseConfig(heatmap_size=48)
    with pytest.raises(ValueError, match="sigma_px"):
        XREgoPoseConfig(sigma_px=0.0)
    with pytest.raises(ValueError, match="unknown"):
        XREgoPoseConfig.from_dict({"bogus": 1})
