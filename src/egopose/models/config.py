"""One frozen, validated configuration for every network of the pipeline (docs/models.md).

Design. :class:`ModelConfig` holds the input sizes the networks are built for, the paper's
feature sizes (a 512-d motion feature, a 16-d balanced shape feature, a 41³ pose volume over
2 m), the widths of every layer, and the ablation ``variant``. Two presets:

* ``"paper"``: the paper's input sizes (shape net on 256×256 images, paper 3.2.2) with modest
  widths (the paper's own widths are in its lost figures);
* ``"cpu"``: the same feature sizes and volume, a 128×128 shape-net input (the caller resizes the
  fisheye image) without the coordinate maps (the paper's 3.2.2 has them; without them the shape
  net's held-out IoU is higher, docs/training.md "Coordinate maps") and narrower layers, sized for
  the ≤ 20 ms per frame CPU target of the whole pipeline (measured by ``benchmarks/models.py``).

``ModelConfig.preset(name, **overrides)`` builds a preset with some fields replaced; the plain
constructor takes every value as given (its defaults are the paper preset's), which is what
:meth:`ModelConfig.from_dict` needs to restore a saved config exactly.

Variants (paper 4, the ablations): ``full``; ``motion_only`` and ``shape_only`` drop a stage-1
branch; ``no_height`` zeroes the height row of the motion history image inside the motion feature
net; ``stage1_rnn`` is stage 1 with a GRU over time (:class:`egopose.models.Stage1RNN`);
``hand_map`` feeds a 2-channel hand heat map to the shape feature net instead of the mask.

Beyond the paper: ``attitude`` appends the head's attitude against gravity (three rows, the
gravity direction in the camera frame: :mod:`egopose.features.attitude`) to the motion history
window, so ``mhi_rows`` is 16; the paper's Table 1 variants leave it off (``"off"``). Where it
goes: ``"head"``, the current frame's attitude joins the fused feature of the ``f`` and ``u``
heads only (the motion feature net and the keypoint head see the paper's 13 rows); ``"window"``,
the motion feature net sees all 16 rows (every output sees the attitude). docs/models.md has
what each measured.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, get_args, overload

from egopose.features.attitude import ATTITUDE_ROWS
from egopose.features.motion_history import HEIGHT_ROW, NUM_MHI_ROWS

__all__ = [
    "ATTITUDES",
    "PRESETS",
    "SHAPE_DECODERS",
    "STAGE2_DESIGNS",
    "VARIANTS",
    "Attitude",
    "ModelConfig",
    "ShapeDecoder",
    "Stage2Design",
    "Variant",
]

PRESETS: tuple[str, ...] = ("paper", "cpu")
Variant = Literal["full", "motion_only", "shape_only", "no_height", "stage1_rnn", "hand_map"]
"""The ablation variants (module docstring)."""
VARIANTS: tuple[str, ...] = get_args(Variant)
ShapeDecoder = Literal["paper", "unet"]
Stage2Design = Literal["paper", "crops"]
"""Stage 2's design: the paper's (the whole volume in one feature) or ``crops`` (beyond the
paper: the volume around each stage-1 keypoint as well, :mod:`egopose.models.keypoint_crops`)."""
STAGE2_DESIGNS: tuple[str, ...] = get_args(Stage2Design)
SHAPE_DECODERS: tuple[str, ...] = get_args(ShapeDecoder)
Attitude = Literal["off", "head", "window"]
"""Where the attitude rows go (module docstring)."""
ATTITUDES: tuple[str, ...] = get_args(Attitude)

SHAPE_NET_STAGES = 4
"""Stride-2 stages of the shape net (features at 1/2 … 1/16): the image side must divide by 16."""
SHAPE_FEATURE_STAGES = 4
"""Stride-2 stages of the shape feature net: the mask side must divide by 16."""
VOLUME_NET_STAGES = 4
"""Stride-2 stages of the 3D CNN (41 → 21 → 11 → 6 → 3 voxels per side; any size works)."""


if TYPE_CHECKING:

    class _PresetBuilder(Protocol):
        def __call__(self, name: str, /, **overrides: Any) -> ModelConfig: ...

    class _PresetField:
        """Type-only: ``ModelConfig.preset`` builds a preset, ``cfg.preset`` is its name."""

        @overload
        def __get__(self, obj: None, owner: type[ModelConfig]) -> _PresetBuilder: ...
        @overload
        def __get__(self, obj: ModelConfig, owner: type[ModelConfig]) -> str: ...
        def __get__(
            self, obj: ModelConfig | None, owner: type[ModelConfig]
        ) -> _PresetBuilder | str: ...
        def __set__(self, obj: ModelConfig, value: str) -> None: ...


@dataclass(frozen=True)
class ModelConfig:
    """Sizes, widths and variant of the networks.

    Attributes:
        preset: the preset the values started from (``"paper"`` or ``"cpu"``); recorded, not
            used by the networks.
        variant: one of :data:`VARIANTS`.
        image_size: side of the square RGB image the shape net takes (and predicts a mask at).
        use_coord_maps: append the normalised x/y coordinate maps to the shape-net input (paper
            3.2.2; 5 input channels instead of 3).
        mhi_window: motion history columns per window (frames).
        mhi_rows: motion history rows (13: ``vec(R−I)``, ``a·d̂``, ``c(g−m)``; 16 with
            ``attitude``).
        attitude: whether the motion window carries the head's attitude against gravity (rows
            13-15, :mod:`egopose.features.attitude`) and where it goes, one of
            :data:`ATTITUDES` (module docstring); beyond the paper, ``"off"`` in its variants.
        attitude_snap: stage 1's ``f`` and ``u`` are mapped to the nearest head pose whose
            pitch and roll are the attitude's, so only the yaw is learnt
            (:mod:`egopose.models.attitude_snap`); needs ``attitude``. Beyond the paper.
        motion_feature_dim: length of the motion feature (paper: 512).
        shape_feature_dim: length of the balanced shape feature (paper: 16).
        mask_size: side of the shape feature net's input (the mask or hand map, downsampled).
        volume_size: pose-volume voxels per side (paper: 41).
        volume_extent_m: side of the pose-volume cube (paper: 2 m).
        hand_map_sigma_px: standard deviation of the HandMap Gaussians, in pixels of the
            ``mask_size`` grid.
        shape_net_widths: channels of the shape net's four stages (at 1/2, 1/4, 1/8, 1/16).
        shape_net_skip_channels: channels each scale is projected to before upsampling.
        shape_net_head_channels: hidden channels of the full-resolution 1×1 head (``paper``
            decoder).
        shape_net_decoder: how the shape net turns its four scales into logits: ``"paper"``
            (each scale projected, upsampled to the input and fused by a 1×1 head, paper 3.2.2)
            or ``"unet"`` (a top-down decoder from 1/16 to 1/2 with skip connections, logits at
            1/2 upsampled bilinearly; :class:`egopose.models.shape_net.ShapeNet`).
        shape_net_decoder_widths: channels of the ``unet`` decoder at 1/8, 1/4 and 1/2.
        motion_net_widths: channels of the motion feature net's two conv stages.
        shape_feature_widths: channels of the shape feature net's four stride-2 convolutions.
        shape_feature_hidden: length of the (unbalanced) shape feature after the conv stack.
        balancer_hidden: hidden width of the balancer.
        keypoint_head_hidden: hidden width of the stage-1 keypoint head.
        head_vector_hidden: hidden width of the f and u heads.
        rnn_hidden: GRU state size of the ``stage1_rnn`` variant.
        volume_net_widths: channels of the 3D CNN's four stride-2 convolutions.
        volume_feature_dim: length of the flattened-and-projected volume feature.
        stage2_hidden: hidden width of the stage-2 regressor.
        stage2_motion_feature: stage 2 takes stage 1's motion feature (the paper's). ``False``
            for a stage 2 trained on out-of-fold stage-1 outputs (``egopose train stage2
            --fold-run``): each fold run's motion feature is its own network's, not the stage-1
            run's, so that stage 2 takes the pose volume and the stage-1 keypoints only.
        stage2_design: one of :data:`STAGE2_DESIGNS`: ``"paper"`` (a regressor on the whole
            volume's feature) or ``"crops"`` (a correction per keypoint from the volume around
            it, :mod:`egopose.models.keypoint_crops`; beyond the paper).
        stage2_crop_radius: half-width in voxels of the ``crops`` design's crops (4: 9³ voxels,
            ±20 cm at the paper's 5 cm grid).
    """

    if TYPE_CHECKING:
        # ``preset`` is both a str field and the classmethod that builds a preset (see below the
        # class); a descriptor is how the type system spells a name that differs per access.
        preset: _PresetField = _PresetField()
    else:
        preset: str = "paper"
    variant: Variant = "full"
    image_size: int = 256
    use_coord_maps: bool = True
    mhi_window: int = 30
    mhi_rows: int = 13
    attitude: Attitude = "off"
    attitude_snap: bool = False
    motion_feature_dim: int = 512
    shape_feature_dim: int = 16
    mask_size: int = 64
    volume_size: int = 41
    volume_extent_m: float = 2.0
    hand_map_sigma_px: float = 2.0
    shape_net_widths: tuple[int, ...] = (16, 32, 48, 64)
    shape_net_skip_channels: int = 8
    shape_net_head_channels: int = 16
    shape_net_decoder: ShapeDecoder = "paper"
    shape_net_decoder_widths: tuple[int, ...] = (32, 24, 16)
    motion_net_widths: tuple[int, ...] = (32, 64)
    shape_feature_widths: tuple[int, ...] = (16, 32, 64, 64)
    shape_feature_hidden: int = 256
    balancer_hidden: int = 64
    keypoint_head_hidden: int = 512
    head_vector_hidden: int = 128
    rnn_hidden: int = 512
    volume_net_widths: tuple[int, ...] = (8, 16, 32, 64)
    volume_feature_dim: int = 256
    stage2_hidden: int = 512
    stage2_motion_feature: bool = True
    stage2_design: Stage2Design = "paper"
    stage2_crop_radius: int = 4

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"ModelConfig.preset must be one of {PRESETS}, got {self.preset!r}")
        if self.shape_net_decoder not in SHAPE_DECODERS:
            raise ValueError(
                f"ModelConfig.shape_net_decoder must be one of {SHAPE_DECODERS}, "
                f"got {self.shape_net_decoder!r}"
            )
        if self.variant not in VARIANTS:
            raise ValueError(f"ModelConfig.variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in ("use_coord_maps", "stage2_motion_feature"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if self.stage2_design not in STAGE2_DESIGNS:
            raise ValueError(
                f"ModelConfig.stage2_design must be one of {STAGE2_DESIGNS}, "
                f"got {self.stage2_design!r}"
            )
        if self.attitude not in ATTITUDES:
            raise ValueError(
                f"ModelConfig.attitude must be one of {ATTITUDES}, got {self.attitude!r}"
            )
        for name in (
            "image_size",
            "mhi_window",
            "mhi_rows",
            "motion_feature_dim",
            "shape_feature_dim",
            "mask_size",
            "volume_size",
            "shape_net_skip_channels",
            "shape_net_head_channels",
            "shape_feature_hidden",
            "balancer_hidden",
            "keypoint_head_hidden",
            "head_vector_hidden",
            "rnn_hidden",
            "volume_feature_dim",
            "stage2_hidden",
            "stage2_crop_radius",
        ):
            _check_positive_int(name, getattr(self, name))
        for name, length in (
            ("shape_net_widths", SHAPE_NET_STAGES),
            ("shape_net_decoder_widths", SHAPE_NET_STAGES - 1),
            ("motion_net_widths", 2),
            ("shape_feature_widths", SHAPE_FEATURE_STAGES),
            ("volume_net_widths", VOLUME_NET_STAGES),
        ):
            value = getattr(self, name)
            if not (
                isinstance(value, tuple)
                and len(value) == length
                and all(_is_int(w) and w >= 1 for w in value)
            ):
                raise ValueError(
                    f"ModelConfig.{name} must be a tuple of {length} positive ints, got {value!r}"
                )
        if self.image_size % 2**SHAPE_NET_STAGES:
            raise ValueError(
                f"ModelConfig.image_size must be divisible by {2**SHAPE_NET_STAGES} (the shape "
                f"net's downsampling), got {self.image_size}"
            )
        if self.mask_size % 2**SHAPE_FEATURE_STAGES:
            raise ValueError(
                f"ModelConfig.mask_size must be divisible by {2**SHAPE_FEATURE_STAGES} (the shape "
                f"feature net's downsampling), got {self.mask_size}"
            )
        if self.variant == "no_height" and self.mhi_rows <= HEIGHT_ROW:
            raise ValueError(
                f"ModelConfig.mhi_rows must exceed the height row {HEIGHT_ROW} for the no_height "
                f"variant, got {self.mhi_rows}"
            )
        if self.attitude == "head" and not self.uses_motion:
            raise ValueError(
                "ModelConfig.attitude 'head' reads the attitude from the motion window; the "
                f"{self.variant!r} variant has none"
            )
        if not isinstance(self.attitude_snap, bool):
            raise ValueError(
                f"ModelConfig.attitude_snap must be true or false, got {self.attitude_snap!r}"
            )
        if self.attitude_snap and not self.has_attitude:
            raise ValueError(
                "ModelConfig.attitude_snap snaps the head to the attitude input; it needs "
                "attitude 'head' or 'window', got 'off'"
            )
        if self.has_attitude and self.mhi_rows != ATTITUDE_ROWS.stop:
            raise ValueError(
                f"ModelConfig.mhi_rows must be {ATTITUDE_ROWS.stop} with attitude (the motion "
                f"history's {NUM_MHI_ROWS} rows and 3 attitude rows), got {self.mhi_rows}"
            )
        for name in ("volume_extent_m", "hand_map_sigma_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (
                isinstance(value, int | float) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"ModelConfig.{name} must be a positive number, got {value!r}")

    # Derived properties: what each variant builds.
    @property
    def has_attitude(self) -> bool:
        """Whether the motion window carries the attitude rows (``attitude`` not ``"off"``)."""
        return self.attitude != "off"

    @property
    def motion_net_rows(self) -> int:
        """Rows the motion feature net sees: the paper's 13 in ``"head"`` mode, else all."""
        return NUM_MHI_ROWS if self.attitude == "head" else self.mhi_rows

    @property
    def uses_motion(self) -> bool:
        """Whether stage 1 has the motion branch (all variants but ``shape_only``)."""
        return self.variant != "shape_only"

    @property
    def uses_shape(self) -> bool:
        """Whether stage 1 has the shape branch (all variants but ``motion_only``)."""
        return self.variant != "motion_only"

    @property
    def shape_input_channels(self) -> int:
        """Channels of the shape feature net's input: 2 for ``hand_map``, else 1 (the mask)."""
        return 2 if self.variant == "hand_map" else 1

    @property
    def shape_net_in_channels(self) -> int:
        """Channels of the shape net's input: RGB plus the two coordinate maps when used."""
        return 5 if self.use_coord_maps else 3

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-compatible dict (tuples become lists)."""
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in dataclasses.fields(self)
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Rebuild a config saved by :meth:`to_dict`.

        Fields missing from ``data`` take the values of ``data["preset"]`` (default ``"paper"``),
        so a config saved before a field existed still loads.

        Raises:
            ValueError: ``data`` has keys that are not fields (named), or a value is invalid.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"ModelConfig.from_dict: unknown field(s) {unknown}")
        values: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in data.items()
        }
        # Configs saved before the decoder was a choice had the paper's, whatever their preset.
        values.setdefault("shape_net_decoder", "paper")
        # The attitude was first a bool: True fed the motion net all 16 rows.
        if isinstance(values.get("attitude"), bool):
            values["attitude"] = "window" if values["attitude"] else "off"
        return _preset(cls, values.pop("preset", "paper"), **values)


def _preset(cls: type[ModelConfig], name: str, **overrides: Any) -> ModelConfig:
    """``ModelConfig.preset(name, **overrides)``: the named preset with some fields replaced.

    Args:
        name: ``"paper"`` or ``"cpu"`` (module docstring).
        **overrides: field values that replace the preset's.

    Raises:
        ValueError: unknown preset or field (named), or an invalid value.

    Example:
        >>> ModelConfig.preset("cpu", variant="motion_only").image_size
        128
    """
    if name not in _PRESET_VALUES:
        raise ValueError(f"ModelConfig.preset: unknown preset {name!r}; one of {PRESETS}")
    names = {f.name for f in dataclasses.fields(cls)} - {"preset"}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"ModelConfig.preset: unknown field(s) {unknown}")
    if overrides.get("attitude", "off") != "off":
        overrides.setdefault("mhi_rows", ATTITUDE_ROWS.stop)
    return cls(**{**_PRESET_VALUES[name], **overrides, "preset": name})


# The API names both the field (``cfg.preset == "cpu"``) and the constructor
# (``ModelConfig.preset("cpu")``) ``preset``. A classmethod set on the class after the dataclass is
# built serves both: the generated ``__init__`` already holds the field's default, and an
# instance's own attribute shadows a non-data descriptor such as a classmethod. (The type checker
# sees the type-only ``_PresetField`` instead, hence the ignore.)
ModelConfig.preset = classmethod(_preset)  # type: ignore[assignment]

_PRESET_VALUES: dict[str, dict[str, Any]] = {
    "paper": {},
    "cpu": {
        "image_size": 128,
        "use_coord_maps": False,
        "shape_net_widths": (16, 32, 48, 64),
        "shape_net_decoder": "unet",
        "shape_net_decoder_widths": (32, 24, 16),
        "shape_net_skip_channels": 8,
        "shape_net_head_channels": 8,
        "motion_net_widths": (16, 32),
        "shape_feature_widths": (8, 16, 32, 32),
        "shape_feature_hidden": 128,
        "balancer_hidden": 32,
        "keypoint_head_hidden": 256,
        "head_vector_hidden": 64,
        "rnn_hidden": 256,
        "volume_net_widths": (8, 16, 24, 32),
        "volume_feature_dim": 128,
        "stage2_hidden": 256,
    },
}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_positive_int(name: str, value: Any) -> None:
    if not (_is_int(value) and value >= 1):
        raise ValueError(f"ModelConfig.{name} must be a positive int, got {value!r}")
