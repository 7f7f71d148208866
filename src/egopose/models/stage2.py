"""Stage 2: 3D egopose refinement from the pose volume (paper 3.3).

Frames: the pose volume and the keypoints are in the body-local frame (docs/conventions.md); the
volume's axes are the body's (x, y, z), as :func:`egopose.features.pose_volume.pose_volume`
writes them. Layer table: docs/models.md.

Design. The 41³ binary pose volume (the body's envelope: voxels that project onto the foreground
from the stage-1 head pose) goes through a 3D CNN of four stride-2 ``B`` blocks
(41 → 21 → 11 → 6 → 3 voxels per side), is flattened — position in the volume is what matters,
so no global pooling — and projected by a fully connected layer. That feature, the stage-1 motion
feature and the flattened stage-1 keypoints are concatenated and a ``Linear → ReLU → Linear``
regressor (the fusion network's structure, paper 3.3) outputs the body keypoints alone; the head
pose of stage 1 is kept.

The ``crops`` design (``cfg.stage2_design``, beyond the paper) keeps the volume net but replaces
the regressor with :class:`~egopose.models.keypoint_crops.KeypointCropHead`: every keypoint's
correction comes from the volume around its stage-1 position, with the regressor's inputs (volume
feature, motion feature, stage-1 keypoints) as a per-frame context.

Either head predicts a **correction** added to the stage-1 keypoints, and its last layer starts
at zero, so an untrained stage 2 returns the stage-1 pose exactly and training starts from the
stage-1 error instead of from scratch. Stage 2 is trained on fixed stage-1 outputs: the caller
passes detached keypoints and motion feature (the network does not detach them). The
``shape_only`` variant has no motion feature; its stage 2 takes the volume and keypoints only,
as does a stage 2 trained on out-of-fold stage-1 outputs (``cfg.stage2_motion_feature`` off).
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor, nn

from egopose.models.blocks import check_shape, conv_bn_relu, mlp
from egopose.models.config import ModelConfig
from egopose.models.keypoint_crops import KeypointCropHead
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["Stage2"]


class Stage2(nn.Module):
    """``(volume, motion_feature, kp_stage1)`` → refined keypoints ``(B, 17, 3)``.

    Args:
        cfg: the model config (``volume_size``, ``volume_net_widths``, ``volume_feature_dim``,
            ``motion_feature_dim``, ``stage2_hidden``, ``variant``).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.volume_net_widths
        side = cfg.volume_size
        for _ in w:
            side = (side - 1) // 2 + 1
        self.volume_net = nn.Sequential(
            *(conv_bn_relu(a, b, stride=2, dims=3) for a, b in zip((1, *w[:-1]), w, strict=True)),
            nn.Flatten(),
            nn.Linear(w[-1] * side**3, cfg.volume_feature_dim),
            nn.ReLU(inplace=True),
        )
        self.uses_motion = cfg.uses_motion and cfg.stage2_motion_feature
        d_in = cfg.volume_feature_dim + NUM_KEYPOINTS * 3
        d_in += cfg.motion_feature_dim if self.uses_motion else 0
        self.regressor: nn.Sequential | None = None
        self.crops: KeypointCropHead | None = None
        if cfg.stage2_design == "crops":
            self.crops = KeypointCropHead(
                d_in,
                extent_m=cfg.volume_extent_m,
                radius=cfg.stage2_crop_radius,
                hidden=cfg.stage2_hidden,
            )
        else:
            self.regressor = mlp(d_in, cfg.stage2_hidden, NUM_KEYPOINTS * 3, zero_last=True)

    def forward(
        self,
        volume: Float[Tensor, "b 1 n n n"] | Float[Tensor, "b n n n"],
        motion_feature: Float[Tensor, "b d"] | None,
        kp_stage1: Float[Tensor, "b 17 3"],
    ) -> Float[Tensor, "b 17 3"]:
        """Refined body keypoints, metres, body-local frame.

        Args:
            volume: ``(B, 1, n, n, n)`` pose volume, ``n = volume_size`` (``(B, n, n, n)`` is
                accepted too), float {0, 1}.
            motion_feature: ``(B, motion_feature_dim)`` from stage 1; ignored (may be ``None``)
                for the ``shape_only`` variant and without ``stage2_motion_feature``.
            kp_stage1: ``(B, 17, 3)`` stage-1 keypoints.

        Raises:
            ValueError: a shape does not match, or the motion feature is missing (named).
        """
        n = self.cfg.volume_size
        if volume.ndim == 4:
            volume = volume[:, None]
        check_shape(volume, (None, 1, n, n, n), "Stage2 volume")
        b = volume.shape[0]
        check_shape(kp_stage1, (b, NUM_KEYPOINTS, 3), "Stage2 kp_stage1")
        volume = volume.float()
        parts = [self.volume_net(volume)]
        if self.uses_motion:
            if motion_feature is None:
                raise ValueError(f"variant {self.cfg.variant!r} needs motion_feature, got None")
            check_shape(motion_feature, (b, self.cfg.motion_feature_dim), "Stage2 motion_feature")
            parts.append(motion_feature)
        parts.append(kp_stage1.flatten(1))
        context = torch.cat(parts, dim=1)
        if self.crops is not None:
            return kp_stage1 + self.crops(volume, kp_stage1, context)
        assert self.regressor is not None
        delta = self.regressor(context)
        return kp_stage1 + delta.reshape(b, NUM_KEYPOINTS, 3)
