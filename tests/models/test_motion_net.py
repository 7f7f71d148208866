"""MotionFeatureNet and the NoHeight variant."""

from __future__ import annotations

import pytest
import torch

from egopose.features import HEIGHT_ROW
from egopose.models import ModelConfig, MotionFeatureNet


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_motion_feature_shape_and_relu(preset: str) -> None:
    net = MotionFeatureNet(ModelConfig.preset(preset)).eval()
    out = net(torch.randn(4, 13, 30))
    assert out.shape == (4, 512)
    assert float(out.detach().min()) >= 0.0  # the motion feature is taken after the ReLU


def test_other_window_lengths_build() -> None:
    net = MotionFeatureNet(ModelConfig.preset("cpu", mhi_window=15)).eval()
    assert net(torch.randn(2, 13, 15)).shape == (2, 512)
    with pytest.raises(ValueError, match=r"mhi must have shape \(\*, 13, 15\)"):
        net(torch.randn(2, 13, 30))


def test_no_height_ignores_the_height_row() -> None:
    torch.manual_seed(0)
    full = MotionFeatureNet(ModelConfig.preset("cpu")).eval()
    no_height = MotionFeatureNet(ModelConfig.preset("cpu", variant="no_height")).eval()
    no_height.load_state_dict(full.state_dict())  # same weights; the row mask is not a parameter
    x = torch.randn(3, 13, 30)
    y = x.clone()
    y[:, HEIGHT_ROW] += 5.0
    with torch.no_grad():
        torch.testing.assert_close(no_height(x), no_height(y), rtol=0, atol=0)
        x0 = x.clone()
        x0[:, HEIGHT_ROW] = 0.0
        torch.testing.assert_close(no_height(x), full(x0))
        assert not torch.allclose(full(x), full(y))
