"""ShapeNet (coordinate maps, mask), ShapeFeatureNet and their input functions."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from egopose.models import (
    ModelConfig,
    ShapeFeatureNet,
    ShapeNet,
    coordinate_maps,
    hand_heatmaps,
    mask_to_shape_input,
)


def test_coordinate_maps_reference_values() -> None:
    maps = coordinate_maps(2, 4)
    assert maps.shape == (2, 2, 4)
    torch.testing.assert_close(maps[0], torch.tensor([[-0.75, -0.25, 0.25, 0.75]] * 2))
    torch.testing.assert_close(maps[1], torch.tensor([[-0.5] * 4, [0.5] * 4]))
    # Image edges at ±1: the mean over the image is 0 and the extreme centres are 1 - 1/W.
    big = coordinate_maps(256, 256)
    assert float(big[0, 0, -1]) == pytest.approx(1.0 - 1.0 / 256)
    assert float(big.mean()) == pytest.approx(0.0, abs=1e-6)


def test_coordinate_maps_are_resolution_independent() -> None:
    # Area-averaging the fine maps over each coarse pixel gives the coarse maps: a point of the
    # image has the same coordinate at every resolution.
    fine, coarse = coordinate_maps(64, 96), coordinate_maps(16, 24)
    torch.testing.assert_close(F.avg_pool2d(fine[None], 4)[0], coarse)


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_shape_net_appends_coordinate_maps(preset: str) -> None:
    cfg = ModelConfig.preset(preset, use_coord_maps=True)
    net = ShapeNet(cfg).eval()
    seen: list[torch.Tensor] = []
    net.stages[0].register_forward_hook(lambda m, inputs, out: seen.append(inputs[0]))
    rgb = torch.rand(2, 3, cfg.image_size, cfg.image_size)
    logits = net(rgb)
    assert logits.shape == (2, 1, cfg.image_size, cfg.image_size)
    assert torch.isfinite(logits).all()
    x = seen[0]
    assert x.shape[1] == 5
    torch.testing.assert_close(x[:, :3], rgb)
    expected = coordinate_maps(cfg.image_size, cfg.image_size).expand(2, -1, -1, -1)
    torch.testing.assert_close(x[:, 3:], expected)


def test_shape_net_without_coordinate_maps_takes_rgb_only() -> None:
    cfg = ModelConfig.preset("cpu")
    assert not cfg.use_coord_maps and ModelConfig.preset("paper").use_coord_maps
    net = ShapeNet(cfg).eval()
    assert net.stages[0][0][0].in_channels == 3
    assert net(torch.rand(1, 3, 128, 128)).shape == (1, 1, 128, 128)


def test_predict_mask_thresholds_probability_at_half() -> None:
    torch.manual_seed(0)
    net = ShapeNet(ModelConfig.preset("cpu")).eval()
    rgb = torch.rand(2, 3, 128, 128)
    mask = net.predict_mask(rgb)
    assert mask.dtype == torch.bool and mask.shape == (2, 128, 128)
    with torch.no_grad():
        prob = torch.sigmoid(net(rgb))[:, 0]
    assert torch.equal(mask, prob > 0.5)


def test_shape_net_rejects_wrong_size() -> None:
    net = ShapeNet(ModelConfig.preset("cpu"))
    with pytest.raises(ValueError, match=r"ShapeNet input rgb.*\(\*, 3, 128, 128\)"):
        net(torch.rand(1, 3, 256, 256))


def test_mask_to_shape_input_is_the_foreground_fraction() -> None:
    mask = torch.zeros(1, 4, 4, dtype=torch.bool)
    mask[0, 0, 0] = True  # 1 of the 4 pixels of the top-left cell
    mask[0, 2:, 2:] = True  # the whole bottom-right cell
    out = mask_to_shape_input(mask, 2)
    torch.testing.assert_close(out, torch.tensor([[[[0.25, 0.0], [0.0, 1.0]]]]))
    same = mask_to_shape_input(mask, 4)
    torch.testing.assert_close(same[:, 0], mask.float())
    with pytest.raises(ValueError, match="divisible by 3"):
        mask_to_shape_input(mask, 3)


def test_hand_heatmaps_peak_at_the_hand() -> None:
    # Heat-map cell (i, j) = (5, 7) of a 16-cell map over a 64-px image is centred at image pixel
    # (j + 0.5) * 4 - 0.5 = 29.5 (u) and 21.5 (v).
    uv = torch.tensor([[[29.5, 21.5], [0.0, 0.0]]])
    visible = torch.tensor([[True, False]])
    sigma = 1.5
    heat = hand_heatmaps(uv, visible, image_size=64, size=16, sigma_px=sigma)
    assert heat.shape == (1, 2, 16, 16)
    left = heat[0, 0]
    assert float(left[5, 7]) == pytest.approx(1.0)
    assert divmod(int(left.argmax()), 16) == (5, 7)
    assert float(left[5, 8]) == pytest.approx(math.exp(-1.0 / (2 * sigma**2)), rel=1e-6)
    assert float(left[6, 8]) == pytest.approx(math.exp(-2.0 / (2 * sigma**2)), rel=1e-6)
    assert torch.count_nonzero(heat[0, 1]) == 0


@pytest.mark.parametrize("variant", ["full", "hand_map"])
def test_shape_feature_net_output(variant: str) -> None:
    cfg = ModelConfig.preset("cpu", variant=variant)
    net = ShapeFeatureNet(cfg).eval()
    c = 2 if variant == "hand_map" else 1
    out = net(torch.rand(3, c, 64, 64))
    assert out.shape == (3, 16)
    # The balancer reduces the shape feature to the balanced feature.
    assert net.balancer[0].in_features == cfg.shape_feature_hidden
    assert net.balancer[-1].out_features == cfg.shape_feature_dim
    with pytest.raises(ValueError, match="ShapeFeatureNet input"):
        net(torch.rand(3, 3 - c, 64, 64))


@settings(max_examples=25, deadline=None)
@given(
    i=st.integers(0, 15),
    j=st.integers(0, 15),
    factor=st.sampled_from([1, 2, 4]),
    sigma=st.floats(0.5, 4.0),
)
def test_hand_heatmap_peak_follows_the_pixel_centre_rule(
    i: int, j: int, factor: int, sigma: float
) -> None:
    size = 16
    uv = torch.tensor([[[(j + 0.5) * factor - 0.5, (i + 0.5) * factor - 0.5]] * 2])
    heat = hand_heatmaps(
        uv, torch.tensor([[True, True]]), image_size=size * factor, size=size, sigma_px=sigma
    )
    assert float(heat[0, 0, i, j]) == pytest.approx(1.0)
    assert float(heat.max()) == pytest.approx(1.0)
    torch.testing.assert_close(heat[0, 0], heat[0, 1])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), factor=st.sampled_from([1, 2, 4, 8]))
def test_mask_downsampling_preserves_the_foreground_area(seed: int, factor: int) -> None:
    g = torch.Generator().manual_seed(seed)
    mask = torch.rand(2, 8 * factor, 8 * factor, generator=g) > 0.6
    out = mask_to_shape_input(mask, 8)
    assert out.shape == (2, 1, 8, 8)
    torch.testing.assert_close(out.mean(dim=(1, 2, 3)), mask.float().mean(dim=(1, 2)))
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0


def test_shape_net_gradients_reach_every_parameter() -> None:
    torch.manual_seed(0)
    net = ShapeNet(ModelConfig.preset("cpu")).train()
    rgb = torch.rand(2, 3, 128, 128)
    target = (torch.rand(2, 1, 128, 128) > 0.8).float()
    F.binary_cross_entropy_with_logits(net(rgb), target).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert float(p.grad.abs().max()) > 0.0, name


def test_unet_decoder_shapes_and_the_paper_decoder_stays_selectable() -> None:
    torch.manual_seed(0)
    unet = ModelConfig.preset("cpu", shape_net_decoder="unet")
    net = ShapeNet(unet).eval()
    assert not hasattr(net, "skips") and len(net.ups) == 3
    assert [m[0].out_channels for m in net.ups] == list(unet.shape_net_decoder_widths)
    with torch.no_grad():
        logits = net(torch.rand(2, 3, 128, 128))
    assert logits.shape == (2, 1, 128, 128) and torch.isfinite(logits).all()
    # Logits are made at 1/2 and upsampled bilinearly, so the map is smooth: neighbouring pixels
    # differ far less than the range.
    step = (logits[..., 1:] - logits[..., :-1]).abs().max()
    assert float(step) < 0.5 * float(logits.max() - logits.min())
    paper = ShapeNet(ModelConfig.preset("cpu", shape_net_decoder="paper"))
    assert hasattr(paper, "skips") and not hasattr(paper, "ups")


def test_config_saved_before_the_decoder_choice_loads_the_paper_decoder() -> None:
    saved = ModelConfig.preset("cpu", shape_net_decoder="unet").to_dict()
    assert ModelConfig.from_dict(saved).shape_net_decoder == "unet"
    del saved["shape_net_decoder"]
    assert ModelConfig.from_dict(saved).shape_net_decoder == "paper"
    # A bad name: the ValueError of the config (or, under the test suite's run-time type checks,
    # the type error of the Literal annotation, which comes first).
    with pytest.raises((ValueError, TypeError), match="shape_net_decoder|fpn"):
        ModelConfig.preset("cpu", shape_net_decoder="fpn")
