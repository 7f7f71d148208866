"""xr-egopose (Tome et al., ICCV 2019) as the paper used it on synthetic data (its section 4).

Design. xr-egopose lifts 2D keypoint heat maps of a downward fisheye view to 3D: an encoder turns
the heat maps into a low-dimensional pose embedding, one decoder regresses the 3D pose from the
embedding, and a second decoder reconstructs the heat maps from the same embedding, so that the
embedding keeps the heat maps' uncertainty (the "dual-branch" auto-encoder). The paper replaces
xr-egopose's first stage (the heat-map network) by **ground-truth heat maps** ("we reasonably
assume the initial keypoint heat map estimation network can give a perfect result"), so here:

* the input is :func:`keypoint_heatmaps` of the 17 keypoints' pixels ``uv`` in our fisheye view,
  a Gaussian at each **visible** keypoint and an all-zero map for a keypoint that is hidden or out
  of view (that is what the paper's human vision span means for xr-egopose: most maps are empty);
* :class:`XREgoPose` = encoder (strided convolutions, 64 → 4 px) → embedding → pose decoder
  (keypoints in the body-local frame and the head's ``f``/``u``, as every method of the table) and
  heat-map decoder (transposed convolutions back to 64 px);
* the loss is the paper's stage-1 loss (``L_d + α L_o + β L_s``, :func:`egopose.losses.total_loss`)
  plus ``heatmap_weight`` times the reconstruction error :func:`heatmap_reconstruction_loss`.

Pixels follow the pixel-centre rule of docs/conventions.md (centres at integer coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from jaxtyping import Bool, Float
from torch import Tensor, nn

from egopose.baselines.common import BaselineConfig, BaselineOutput, PoseHeads
from egopose.models.blocks import check_shape, conv_stage
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = [
    "XREgoPose",
    "XREgoPoseConfig",
    "heatmap_reconstruction_loss",
    "keypoint_heatmaps",
]


@dataclass(frozen=True)
class XREgoPoseConfig(BaselineConfig):
    """Sizes of :class:`XREgoPose`.

    Attributes:
        heatmap_size: side of the square heat maps (px); a power of two >= 8.
        sigma_px: Gaussian standard deviation in heat-map pixels.
        width: channels of the first encoder stage (doubled per stage, at most 4×).
        embedding_dim: the pose embedding's size.
        hidden: hidden units of the pose heads.
        heatmap_weight: weight of the heat-map reconstruction term in the loss.
    """

    heatmap_size: int = 64
    sigma_px: float = 1.5
    width: int = 16
    embedding_dim: int = 64
    hidden: int = 256
    heatmap_weight: float = 0.1

    def __post_init__(self) -> None:
        s = self.heatmap_size
        if not (isinstance(s, int) and s >= 8 and s & (s - 1) == 0):
            raise ValueError(f"XREgoPoseConfig.heatmap_size must be a power of two >= 8, got {s!r}")
        self._check_positive_ints(("width", "embedding_dim", "hidden"))
        if not self.sigma_px > 0:
            raise ValueError(f"XREgoPoseConfig.sigma_px must be > 0, got {self.sigma_px!r}")
        if not self.heatmap_weight >= 0:
            raise ValueError(
                f"XREgoPoseConfig.heatmap_weight must be >= 0, got {self.heatmap_weight!r}"
            )


def keypoint_heatmaps(
    uv: Float[Tensor, "b k 2"],
    visible: Bool[Tensor, "b k"],
    *,
    image_size: int,
    size: int,
    sigma_px: float,
) -> Float[Tensor, "b k s s"]:
    """Ground-truth 2D heat maps: a Gaussian at each visible keypoint's pixel, zero if hidden.

    Args:
        uv: ``(B, K, 2)`` keypoint pixels ``(u, v)`` in the square ``image_size`` image.
        visible: ``(B, K)`` visibility flags (docs/dataset.md, "Visibility").
        image_size: side of the image ``uv`` refers to.
        size: side of the heat map.
        sigma_px: Gaussian standard deviation in heat-map pixels.

    Returns:
        ``(B, K, size, size)`` float32 in [0, 1]. A keypoint at the centre of heat-map cell
        ``(i, j)``, i.e. image pixel ``(j + 0.5) · image_size / size − 0.5`` (pixel-centre rule),
        gives exactly 1 at row ``i``, column ``j``.
    """
    check_shape(uv, (None, None, 2), "uv")
    check_shape(visible, (uv.shape[0], uv.shape[1]), "visible")
    scale = size / image_size
    p = (uv.to(torch.float32) + 0.5) * scale - 0.5
    grid = torch.arange(size, dtype=torch.float32, device=uv.device)
    du = grid[None, None, None, :] - p[..., 0, None, None]
    dv = grid[None, None, :, None] - p[..., 1, None, None]
    # separable: exp(-(du² + dv²)/2σ²) = exp(-du²/2σ²) · exp(-dv²/2σ²)
    heat = torch.exp(-(du**2) / (2.0 * sigma_px**2)) * torch.exp(-(dv**2) / (2.0 * sigma_px**2))
    return heat * visible.to(torch.float32)[..., None, None]


def heatmap_reconstruction_loss(
    recon: Float[Tensor, "b k s s"], target: Float[Tensor, "b k s s"]
) -> Float[Tensor, " b"]:
    """Per-sample reconstruction error: the squared error summed over pixels, averaged over the
    ``K`` maps (so an all-missed Gaussian of σ px costs about ``π σ²`` / K)."""
    check_shape(recon, tuple(target.shape), "recon")
    return (recon - target).pow(2).sum(dim=(2, 3)).mean(dim=1)


class XREgoPose(nn.Module):
    """Heat maps → embedding → (3D pose, head ``f``/``u``) and → reconstructed heat maps."""

    def __init__(self, cfg: XREgoPoseConfig) -> None:
        super().__init__()
        self.cfg = cfg
        s, w = cfg.heatmap_size, cfg.width
        stages: list[nn.Module] = []
        chans: list[int] = []
        c_in, side = NUM_KEYPOINTS, s
        while side > 4:
            c_out = min(w * 2 ** len(stages), 4 * w)
            stages.append(conv_stage(c_in, c_out, stride=2))
            chans.append(c_out)
            c_in, side = c_out, side // 2
        self.encoder = nn.Sequential(*stages)
        self.c_bottleneck = c_in
        self.to_embedding = nn.Linear(c_in * 16, cfg.embedding_dim)
        self.heads = PoseHeads(cfg.embedding_dim, cfg.hidden)
        self.from_embedding = nn.Linear(cfg.embedding_dim, c_in * 16)
        ups: list[nn.Module] = []
        c = c_in
        for c_out in reversed(chans[:-1]):
            ups += [nn.ConvTranspose2d(c, c_out, 4, stride=2, padding=1), nn.ReLU(inplace=True)]
            c = c_out
        ups.append(nn.ConvTranspose2d(c, NUM_KEYPOINTS, 4, stride=2, padding=1))  # linear out
        self.decoder = nn.Sequential(*ups)

    def forward(self, heatmaps: Float[Tensor, "b 17 s s"]) -> BaselineOutput:
        s = self.cfg.heatmap_size
        check_shape(heatmaps, (None, NUM_KEYPOINTS, s, s), "XREgoPose heatmaps")
        z = self.to_embedding(self.encoder(heatmaps).flatten(1))
        keypoints, f, u = self.heads(z)
        x = self.from_embedding(z).reshape(-1, self.c_bottleneck, 4, 4)
        recon = self.decoder(torch.relu(x))
        assert recon.shape[-1] == s, recon.shape
        return BaselineOutput(keypoints, f, u, recon)
