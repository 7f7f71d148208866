"""Stage 2's local evidence (beyond the paper): the pose volume around each stage-1 keypoint.

Frames: keypoints and volume in the body-local frame, the volume's axes ``(x, y, z)`` the body's
and its middle voxel the hip centre (:func:`egopose.features.pose_volume.pose_volume`,
docs/conventions.md).

Design. The paper's stage 2 flattens the whole 41³ volume into one feature, so a correction of
one keypoint has to be read out of a global code. Here each keypoint looks at its own
neighbourhood: the ``(2r + 1)³`` voxels around the voxel nearest its stage-1 position
(:func:`keypoint_crops`, one gather, zeros beyond the cube), a small 3D CNN shared by all
keypoints turns a crop into a feature, and a head shared by all keypoints maps
``[crop feature, the keypoint's offset from its voxel centre, which keypoint, a context]`` to
the keypoint's correction. The context is what the paper's stage 2 concatenates (the global
volume feature, the stage-1 keypoints, the motion feature), projected once per frame. The head's
last layer starts at zero, so an untrained model returns the stage-1 keypoints.

Every op exports to ONNX (Pad, Round, Clip, Gather, Conv, Gemm); there is no data-dependent
control flow.
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor, nn

from egopose.models.blocks import conv_bn_relu, mlp
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["KeypointCropHead", "keypoint_crops"]

_CONTEXT_DIM = 64
_CROP_FEATURE_DIM = 64
_CROP_WIDTHS = (8, 16, 32)


def _steps(c: int, device: torch.device) -> Tensor:
    """``0..c-1`` as int64 (a constant of the graph, not an ``arange`` op)."""
    return torch.tensor(list(range(c)), dtype=torch.int64, device=device)


def keypoint_crops(
    volume: Float[Tensor, "b 1 n n n"],
    keypoints: Float[Tensor, "b k 3"],
    *,
    extent_m: float,
    radius: int,
) -> tuple[Float[Tensor, "b k c c c"], Float[Tensor, "b k 3"]]:
    """The ``c = 2·radius + 1`` voxels per side around each keypoint, and its offset.

    Args:
        volume: ``(B, 1, n, n, n)`` pose volume, axes ``(x, y, z)``, centred on the body origin,
            side ``extent_m``.
        keypoints: ``(B, K, 3)`` metres, body-local frame.
        extent_m: the volume's side (voxel pitch ``extent_m / (n - 1)``).
        radius: crop half-width in voxels.

    Returns:
        ``crops (B, K, c, c, c)``, the voxels centred on the one nearest each keypoint (zero
        beyond the cube; a keypoint outside the cube is centred on the nearest voxel of the
        cube), and ``offset (B, K, 3)``, the keypoint's position minus that centre, in voxels
        (beyond ±0.5 only outside the cube).
    """
    b, k = keypoints.shape[0], keypoints.shape[1]
    n = volume.shape[-1]
    c = 2 * radius + 1
    m = n + 2 * radius  # the padded side
    grid = keypoints * ((n - 1) / extent_m) + (n - 1) / 2.0
    centre = torch.clamp(torch.round(grid), 0.0, float(n - 1))
    offset = grid - centre
    padded = nn.functional.pad(volume, (radius,) * 6).reshape(b, m * m * m)
    # Flat index of every crop voxel in the padded volume: voxel v sits at v + radius there, so
    # a crop around v starts at v along each axis.
    start = centre.to(torch.int64)  # (B, K, 3), in 0..n-1
    step = _steps(c, volume.device)
    ix = (start[..., 0, None] + step)[:, :, :, None, None] * (m * m)
    iy = (start[..., 1, None] + step)[:, :, None, :, None] * m
    iz = (start[..., 2, None] + step)[:, :, None, None, :]
    flat = (ix + iy + iz).reshape(b, k * c * c * c)
    crops = torch.gather(padded, 1, flat).reshape(b, k, c, c, c)
    return crops, offset


class KeypointCropHead(nn.Module):
    """``(volume, keypoints, context)`` → a correction per keypoint ``(B, K, 3)``, metres.

    Args:
        context_dim: length of the per-frame context vector.
        extent_m: the volume's side.
        radius: crop half-width in voxels.
        hidden: hidden width of the shared per-keypoint head.
    """

    which: Tensor  # (17, 17) identity: row k says "keypoint k" to the shared head

    def __init__(self, context_dim: int, *, extent_m: float, radius: int, hidden: int) -> None:
        super().__init__()
        self.extent_m = float(extent_m)
        self.radius = int(radius)
        side = 2 * self.radius + 1
        layers: list[nn.Module] = [conv_bn_relu(1, _CROP_WIDTHS[0], dims=3)]
        for a, w in zip(_CROP_WIDTHS[:-1], _CROP_WIDTHS[1:], strict=True):
            layers.append(conv_bn_relu(a, w, stride=2, dims=3))
            side = (side - 1) // 2 + 1
        self.crop_net = nn.Sequential(
            *layers,
            nn.Flatten(),
            nn.Linear(_CROP_WIDTHS[-1] * side**3, _CROP_FEATURE_DIM),
            nn.ReLU(inplace=True),
        )
        self.context = nn.Sequential(nn.Linear(context_dim, _CONTEXT_DIM), nn.ReLU(inplace=True))
        self.register_buffer("which", torch.eye(NUM_KEYPOINTS), persistent=False)
        self.head = mlp(
            _CROP_FEATURE_DIM + 3 + NUM_KEYPOINTS + _CONTEXT_DIM, hidden, 3, zero_last=True
        )

    def forward(
        self,
        volume: Float[Tensor, "b 1 n n n"],
        keypoints: Float[Tensor, "b 17 3"],
        context: Float[Tensor, "b d"],
    ) -> Float[Tensor, "b 17 3"]:
        b, k = keypoints.shape[0], keypoints.shape[1]
        crops, offset = keypoint_crops(
            volume, keypoints, extent_m=self.extent_m, radius=self.radius
        )
        side = crops.shape[-1]
        feat = self.crop_net(crops.reshape(b * k, 1, side, side, side)).reshape(b, k, -1)
        ctx = self.context(context)[:, None, :].expand(b, k, _CONTEXT_DIM)
        which = self.which[None].expand(b, k, NUM_KEYPOINTS)
        offset = torch.clamp(offset, -float(self.radius), float(self.radius))
        out: Tensor = self.head(torch.cat([feat, offset, which, ctx], dim=-1))
        return out
