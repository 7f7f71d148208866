"""ModelConfig: presets, overrides, validation messages, JSON round trip."""

from __future__ import annotations

import dataclasses
import json

import pytest
from jaxtyping import TypeCheckError

from egopose.models import PRESETS, VARIANTS, ModelConfig

# Under the jaxtyping import hook (pytest --jaxtyping-packages) a value outside a field's type (a
# variant not in the Literal, an int for a bool) is caught by the generated __init__
# (TypeCheckError, listing the fields) before __post_init__'s ValueError.
REJECTED = (ValueError, TypeCheckError)


def test_presets_differ_where_documented() -> None:
    paper, cpu = ModelConfig.preset("paper"), ModelConfig.preset("cpu")
    assert (paper.preset, cpu.preset) == ("paper", "cpu")
    assert (paper.image_size, cpu.image_size) == (256, 128)
    # The paper's feature sizes and volume are kept by both presets.
    for cfg in (paper, cpu):
        assert (cfg.motion_feature_dim, cfg.shape_feature_dim) == (512, 16)
        assert (cfg.volume_size, cfg.volume_extent_m, cfg.mhi_window, cfg.mhi_rows) == (
            41,
            2.0,
            30,
            13,
        )
    assert ModelConfig() == paper


def test_preset_is_both_field_and_constructor() -> None:
    cfg = ModelConfig.preset("cpu", variant="hand_map", mask_size=32)
    assert cfg.preset == "cpu"
    assert (cfg.variant, cfg.mask_size, cfg.image_size) == ("hand_map", 32, 128)
    assert cfg.shape_input_channels == 2
    assert dataclasses.replace(cfg, variant="full").preset == "cpu"


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_json_round_trip(preset: str, variant: str) -> None:
    cfg = ModelConfig.preset(preset, variant=variant)
    text = json.dumps(cfg.to_dict())
    assert ModelConfig.from_dict(json.loads(text)) == cfg


def test_from_dict_missing_fields_take_preset_values() -> None:
    cfg = ModelConfig.from_dict({"preset": "cpu", "variant": "no_height"})
    # ... except the shape net's decoder: a config without the field predates the choice, when
    # every shape net had the paper's.
    assert cfg == ModelConfig.preset("cpu", variant="no_height", shape_net_decoder="paper")


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"variant": "rnn"}, "variant"),
        ({"image_size": 100}, "image_size"),
        ({"image_size": 0}, "image_size"),
        ({"mask_size": 40}, "mask_size"),
        ({"shape_net_widths": (8, 8, 8)}, "shape_net_widths"),
        ({"motion_net_widths": (8, 0)}, "motion_net_widths"),
        ({"volume_extent_m": -1.0}, "volume_extent_m"),
        ({"use_coord_maps": 1}, "use_coord_maps"),
        ({"motion_feature_dim": True}, "motion_feature_dim"),
        ({"variant": "no_height", "mhi_rows": 12}, "mhi_rows"),
        ({"stage2_design": "local"}, "stage2_design"),
        ({"stage2_crop_radius": 0}, "stage2_crop_radius"),
    ],
)
def test_invalid_values_name_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(REJECTED, match=field):
        ModelConfig.preset("cpu", **overrides)


def test_unknown_names_are_rejected() -> None:
    with pytest.raises(ValueError, match="gpu"):
        ModelConfig.preset("gpu")
    with pytest.raises(ValueError, match="depth"):
        ModelConfig.preset("cpu", depth=3)
    with pytest.raises(ValueError, match="depth"):
        ModelConfig.from_dict({"preset": "cpu", "depth": 3})
    with pytest.raises(ValueError, match="preset"):
        ModelConfig(preset="tiny")


def test_variant_properties() -> None:
    def cfg(v: str) -> ModelConfig:
        return ModelConfig.preset("cpu", variant=v)

    assert not cfg("shape_only").uses_motion and cfg("shape_only").uses_shape
    assert cfg("motion_only").uses_motion and not cfg("motion_only").uses_shape
    assert cfg("full").shape_net_in_channels == 3  # the cpu preset: no coordinate maps
    assert ModelConfig.preset("cpu", use_coord_maps=True).shape_net_in_channels == 5
    assert ModelConfig.preset("paper").shape_net_in_channels == 5
