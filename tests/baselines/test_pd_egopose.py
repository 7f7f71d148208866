"""pd-egopose: the enlarged motion history image, clip indexing, the recurrent network."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egopose.baselines import PDEgoPose, PDEgoPoseConfig, enlarge_mhi, window_frame_indices


def test_enlarged_image_keeps_corners_and_linear_ramps() -> None:
    t = 60
    cols = torch.arange(t, dtype=torch.float32)
    mhi = (0.1 * cols[None, :] + torch.arange(13.0)[:, None])[None]  # linear in row and column
    img = enlarge_mhi(mhi, 32, 64)
    assert img.shape == (1, 1, 32, 64)
    # corner-aligned bilinear interpolation reproduces a bilinear function exactly
    r = torch.linspace(0, 12, 32)[:, None]
    c = torch.linspace(0, t - 1, 64)[None, :]
    torch.testing.assert_close(img[0, 0], 0.1 * c + r, atol=1e-5, rtol=0)
    torch.testing.assert_close(img[0, 0, :, -1], 0.1 * (t - 1) + torch.linspace(0, 12, 32))


def test_window_frame_indices_clamp_to_the_sequence_start() -> None:
    idx = window_frame_indices(np.array([5, 1, 12]), np.array([3, 0, 10]), 4)
    assert idx.tolist() == [[3, 3, 4, 5], [0, 0, 0, 1], [10, 10, 11, 12]]
    with pytest.raises(ValueError, match="length"):
        window_frame_indices(np.array([0]), np.array([0]), 0)


def test_gru_is_causal_over_the_clip() -> None:
    torch.manual_seed(0)
    net = PDEgoPose(PDEgoPoseConfig(width=4, feature_dim=16, rnn_hidden=16, hidden=32)).eval()
    x = torch.randn(2, 8, 13, 60)
    y = x.clone()
    y[:, 5:] += 1.0  # change the future of frame 4
    a, b = net(x), net(y)
    assert a.keypoints.shape == (2, 8, 17, 3) and a.f.shape == (2, 8, 3)
    torch.testing.assert_close(a.keypoints[:, :5], b.keypoints[:, :5])
    assert (a.keypoints[:, 5:] - b.keypoints[:, 5:]).abs().max() > 1e-6


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="enlarged_rows"):
        PDEgoPoseConfig(enlarged_rows=30)
    with pytest.raises(ValueError, match="clip_frames"):
        PDEgoPoseConfig(clip_frames=0)
