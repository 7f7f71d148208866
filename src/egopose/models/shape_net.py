"""The space-aware shape net, the shape feature net and balancer, and their inputs (paper 3.2.2).

Pixel conventions (pixel centres at integer coordinates, ``(u, v)`` = (column, row)):
docs/conventions.md. Layer tables: docs/models.md.

Design
------
:class:`ShapeNet` segments the wearer's foreground from the fisheye RGB image. It is fully
convolutional, so on its own it would be translation invariant; the paper makes it *spatially
variant* by appending two coordinate maps (:func:`coordinate_maps`), normalised x and y, to the
image (5 input channels). The encoder has four VGG-style stages (features at 1/2, 1/4, 1/8, 1/16
of the input). Two decoders (``cfg.shape_net_decoder``):

* ``"paper"``: each stage's features are projected by a 1×1 block to a few channels, bilinearly
  upsampled to the target (input) resolution and concatenated — with the coordinate maps again, so
  the full-resolution head sees the spatial prior at pixel precision — and a two-layer 1×1 head
  gives one logit per pixel;
* ``"unet"``: a top-down path from 1/16 to 1/2, each step upsampling by 2, concatenating the
  encoder's features of that scale and mixing them with a 3×3 B block, then a 1×1 layer gives
  logits at 1/2 that are upsampled bilinearly to the input. The paper's head sees each pixel
  through 1×1 layers only, so it cannot shape a boundary from its neighbours; the top-down path
  can, and it spends its compute at 1/2 and below (a 64-px mask upsampled to 128 px keeps an IoU
  of 0.987 with the 128-px truth on the CMU test split, so the output scale costs little).

:meth:`ShapeNet.predict_mask` thresholds the probability at 0.5 (paper), i.e. the logit at 0.

:class:`ShapeFeatureNet` turns the foreground shape, downsampled to ``mask_size`` by
:func:`mask_to_shape_input` (area average: each cell holds its foreground fraction), into the
16-d balanced shape feature: four stride-2 ``B`` blocks, a fully connected layer (the shape feature
proper), and the **balancer**, a small fully connected net that reduces it to 16 dimensions so
that, concatenated with the 512-d motion feature, it carries little voting power and its noise is
smoothed out (paper 3.2.3). In the ``hand_map`` variant the same net takes two hand heat maps
(:func:`hand_heatmaps`) instead of the mask.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float
from torch import Tensor, nn

from egopose.models.blocks import check_shape, conv_bn_relu, conv_stage
from egopose.models.config import ModelConfig

__all__ = [
    "ShapeFeatureNet",
    "ShapeNet",
    "coordinate_maps",
    "hand_heatmaps",
    "mask_to_shape_input",
]


def coordinate_maps(
    height: int,
    width: int,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Float[Tensor, "2 h w"]:
    """The normalised x and y coordinate maps of an image, sampled at the pixel centres.

    Channel 0 is x (along the columns), channel 1 is y (along the rows); the image *edges* are at
    ±1, so pixel ``(i, j)`` holds ``x = (2j + 1)/W − 1``, ``y = (2i + 1)/H − 1`` (the
    ``align_corners=False`` rule). A point of the image has the same value at every resolution,
    so a net trained at one input size sees the same prior at another; for the default 180°
    camera, ``x² + y² = 1`` is the edge of the image circle (θ = 90°).

    Example:
        >>> coordinate_maps(2, 4)[0, 0].tolist()
        [-0.75, -0.25, 0.25, 0.75]
    """
    xs = (2.0 * torch.arange(width, dtype=dtype, device=device) + 1.0) / width - 1.0
    ys = (2.0 * torch.arange(height, dtype=dtype, device=device) + 1.0) / height - 1.0
    return torch.stack(
        (xs.expand(height, width), ys[:, None].expand(height, width)),
    )


class ShapeNet(nn.Module):
    """Space-aware foreground segmentation (module docstring; layers: docs/models.md).

    Args:
        cfg: the model config (``image_size``, ``use_coord_maps``, ``shape_net_*`` widths).
    """

    coords: Float[Tensor, "1 2 h w"]

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.shape_net_widths
        ins = (cfg.shape_net_in_channels, *w[:-1])
        self.stages = nn.ModuleList(conv_stage(a, b, stride=2) for a, b in zip(ins, w, strict=True))
        if cfg.shape_net_decoder == "unet":
            d = cfg.shape_net_decoder_widths
            below = (w[-1], *d[:-1])
            self.ups = nn.ModuleList(
                conv_bn_relu(a + b, c) for a, b, c in zip(below, reversed(w[:-1]), d, strict=True)
            )
            self.head: nn.Module = nn.Conv2d(d[-1], 1, kernel_size=1)
        else:
            k = cfg.shape_net_skip_channels
            self.skips = nn.ModuleList(conv_bn_relu(c, k, kernel=1, padding=0) for c in w)
            head_in = len(w) * k + (2 if cfg.use_coord_maps else 0)
            self.head = nn.Sequential(
                conv_bn_relu(head_in, cfg.shape_net_head_channels, kernel=1, padding=0),
                nn.Conv2d(cfg.shape_net_head_channels, 1, kernel_size=1),
            )
        n = cfg.image_size
        self.register_buffer("coords", coordinate_maps(n, n)[None], persistent=False)

    def forward(self, rgb: Float[Tensor, "b 3 h w"]) -> Float[Tensor, "b 1 h w"]:
        """Foreground logits at the input resolution.

        Args:
            rgb: ``(B, 3, image_size, image_size)`` float in [0, 1].

        Returns:
            ``(B, 1, image_size, image_size)`` logits (``sigmoid`` gives the probability).
        """
        n = self.cfg.image_size
        check_shape(rgb, (None, 3, n, n), "ShapeNet input rgb")
        coords = self.coords.expand(rgb.shape[0], -1, -1, -1)
        x = torch.cat((rgb, coords), dim=1) if self.cfg.use_coord_maps else rgb
        if self.cfg.shape_net_decoder == "unet":
            return self._unet(x, n)
        pieces = []
        for stage, skip in zip(self.stages, self.skips, strict=True):
            x = stage(x)
            pieces.append(F.interpolate(skip(x), size=(n, n), mode="bilinear", align_corners=False))
        if self.cfg.use_coord_maps:
            pieces.append(coords)
        return self.head(torch.cat(pieces, dim=1))

    def _unet(self, x: Tensor, n: int) -> Tensor:
        """The ``unet`` decoder (module docstring)."""
        scales = []
        for stage in self.stages:
            x = stage(x)
            scales.append(x)
        y = scales[-1]
        for up, skip in zip(self.ups, reversed(scales[:-1]), strict=True):
            y = F.interpolate(y, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            y = up(torch.cat((y, skip), dim=1))
        return F.interpolate(self.head(y), size=(n, n), mode="bilinear", align_corners=False)

    @torch.no_grad()
    def predict_mask(self, rgb: Float[Tensor, "b 3 h w"]) -> Bool[Tensor, "b h w"]:
        """The foreground mask: probability > 0.5 (logit > 0), ``(B, H, W)`` bool.

        Runs the net in whatever mode it is in; call it on a net in ``eval()`` mode (BatchNorm
        running statistics) for inference.
        """
        return self(rgb)[:, 0] > 0.0


def mask_to_shape_input(mask: Tensor, size: int) -> Float[Tensor, "b 1 s s"]:
    """Downsample foreground masks to the shape feature net's input by area averaging.

    Args:
        mask: ``(B, H, W)`` bool or float masks, square, ``H`` divisible by ``size``.
        size: the output side (``cfg.mask_size``).

    Returns:
        ``(B, 1, size, size)`` float32: the foreground fraction of each ``H/size``-pixel cell.

    Raises:
        ValueError: the mask is not ``(B, N, N)`` with ``N`` divisible by ``size``.
    """
    if mask.ndim != 3 or mask.shape[1] != mask.shape[2] or mask.shape[1] % size:
        raise ValueError(
            f"mask must be (B, N, N) with N divisible by {size}, got {tuple(mask.shape)}"
        )
    factor = mask.shape[1] // size
    x = mask.to(torch.float32)[:, None]
    return F.avg_pool2d(x, factor) if factor > 1 else x


def hand_heatmaps(
    hand_uv: Float[Tensor, "b 2 2"],
    hand_visible: Bool[Tensor, "b 2"],
    *,
    image_size: int,
    size: int,
    sigma_px: float,
) -> Float[Tensor, "b 2 s s"]:
    """The HandMap variant's input: a Gaussian at each visible hand, zero for a hidden hand.

    Args:
        hand_uv: ``(B, 2, 2)`` left and right hand pixels ``(u, v)`` in the ``image_size``
            image.
        hand_visible: ``(B, 2)`` whether each hand is visible.
        image_size: side of the square image ``hand_uv`` refers to.
        size: side of the heat map (``cfg.mask_size``).
        sigma_px: Gaussian standard deviation in heat-map pixels.

    Returns:
        ``(B, 2, size, size)`` float32 in [0, 1]; channel 0 left, 1 right. A hand at the centre of
        heat-map cell ``(i, j)`` (image pixel ``(j + 0.5)·image_size/size − 0.5``, the pixel-centre
        rule) gives exactly 1 there.
    """
    check_shape(hand_uv, (None, 2, 2), "hand_uv")
    check_shape(hand_visible, (hand_uv.shape[0], 2), "hand_visible")
    scale = size / image_size
    uv = (hand_uv.to(torch.float32) + 0.5) * scale - 0.5
    grid = torch.arange(size, dtype=torch.float32, device=hand_uv.device)
    du = grid[None, None, None, :] - uv[..., 0, None, None]
    dv = grid[None, None, :, None] - uv[..., 1, None, None]
    heat = torch.exp(-(du**2 + dv**2) / (2.0 * sigma_px**2))
    return heat * hand_visible.to(torch.float32)[..., None, None]


class ShapeFeatureNet(nn.Module):
    """Shape features and the balancer: ``(B, C, S, S)`` → ``(B, shape_feature_dim)``.

    ``C`` is 1 (the mask, :func:`mask_to_shape_input`) or 2 for the ``hand_map`` variant
    (:func:`hand_heatmaps`); ``S`` is ``cfg.mask_size``. :attr:`features` is the conv stack and
    fully connected layer, :attr:`balancer` the reduction to the balanced feature (linear output).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.shape_feature_widths
        ins = (cfg.shape_input_channels, *w[:-1])
        side = cfg.mask_size // 2 ** len(w)
        self.features = nn.Sequential(
            *(conv_bn_relu(a, b, stride=2) for a, b in zip(ins, w, strict=True)),
            nn.Flatten(),
            nn.Linear(w[-1] * side * side, cfg.shape_feature_hidden),
            nn.ReLU(inplace=True),
        )
        self.balancer = nn.Sequential(
            nn.Linear(cfg.shape_feature_hidden, cfg.balancer_hidden),
            nn.ReLU(inplace=True),
            nn.Linear(cfg.balancer_hidden, cfg.shape_feature_dim),
        )

    def forward(self, shape_input: Float[Tensor, "b c s s"]) -> Float[Tensor, "b d"]:
        """Balanced shape feature ``(B, shape_feature_dim)`` of ``(B, C, mask_size, mask_size)``."""
        s = self.cfg.mask_size
        check_shape(
            shape_input, (None, self.cfg.shape_input_channels, s, s), "ShapeFeatureNet input"
        )
        return self.balancer(self.features(shape_input))
