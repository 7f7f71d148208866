"""pd-egopose (Yuan & Kitani, ICCV 2019) without the physics simulator, as the paper's section 4.

Design. pd-egopose feeds optical flow of a head-mounted camera to a CNN and a recurrent network
that drive a physics-based humanoid (a proportional-derivative controller tracked in a simulator).
The paper evaluates it on synthetic data with "the enlarged motion history image as the surrogate
for the optical flow". Here, exactly:

* **input**: the motion history image (paper 3.2.1, :mod:`egopose.features.motion_history`) over a
  window twice the default (``window = 60`` frames, 2 s at 30 fps), **enlarged** by bilinear
  interpolation (corners aligned) from ``13 × window`` to an image of ``enlarged_rows ×
  enlarged_cols`` (:func:`enlarge_mhi`), the stand-in for a flow image;
* **network** (:class:`PDEgoPose`): a per-frame CNN on that image → a GRU over ``clip_frames``
  consecutive frames (state zero at the clip's first frame) → fully connected heads for the 17
  keypoints and the head's ``f``/``u`` (body-local frame);
* **simplified away**: the humanoid, the physics simulator, the PD controller and its
  reinforcement-learning policy, the reward, and the optical flow itself; the outputs are the
  body-local keypoints of the 1.70 m normalised body ("outputs ... normalized for valid
  comparison") and are trained with the paper's stage-1 loss instead of a control objective.

Clips. A frame's prediction is the GRU's output at that frame after the ``clip_frames − 1`` frames
before it; frames before a sequence's start repeat its first frame (the wearer stood still, the
motion history image's own padding rule). Training, validation and prediction use the same clips
(:func:`egopose.baselines.common.window_frame_indices`), so the network is scored as it is trained.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn

from egopose.baselines.common import BaselineConfig, BaselineOutput, PoseHeads
from egopose.features.motion_history import NUM_MHI_ROWS
from egopose.models.blocks import check_shape, conv_stage

__all__ = ["PDEgoPose", "PDEgoPoseConfig", "enlarge_mhi"]


@dataclass(frozen=True)
class PDEgoPoseConfig(BaselineConfig):
    """Sizes of :class:`PDEgoPose`.

    Attributes:
        window: motion history columns per frame (default 60: twice the 30-frame default).
        enlarged_rows, enlarged_cols: size of the enlarged image (multiples of 8).
        width: channels of the first CNN stage (doubled twice).
        feature_dim: per-frame CNN feature size.
        rnn_hidden: GRU state size.
        hidden: hidden units of the pose heads.
        clip_frames: frames the GRU runs over before the predicted frame, that frame included.
    """

    window: int = 60
    enlarged_rows: int = 32
    enlarged_cols: int = 64
    width: int = 16
    feature_dim: int = 128
    rnn_hidden: int = 128
    hidden: int = 256
    clip_frames: int = 8

    def __post_init__(self) -> None:
        self._check_positive_ints(
            ("window", "width", "feature_dim", "rnn_hidden", "hidden", "clip_frames")
        )
        for name in ("enlarged_rows", "enlarged_cols"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 8 and v % 8 == 0):
                raise ValueError(f"PDEgoPoseConfig.{name} must be a multiple of 8, got {v!r}")


def enlarge_mhi(
    mhi: Float[Tensor, "b 13 t"], rows: int, cols: int
) -> Float[Tensor, "b 1 {rows} {cols}"]:
    """The enlarged motion history image: bilinear resize (corners aligned) to ``rows × cols``.

    Corner-aligned interpolation keeps the first and last columns (the oldest and the current
    frame) and the first and last rows exactly.
    """
    check_shape(mhi, (None, NUM_MHI_ROWS, None), "mhi")
    return F.interpolate(mhi[:, None], size=(rows, cols), mode="bilinear", align_corners=True)


class PDEgoPose(nn.Module):
    """Per-frame CNN on the enlarged motion history image → GRU over a clip → pose heads."""

    def __init__(self, cfg: PDEgoPoseConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.cnn = nn.Sequential(
            conv_stage(1, w), conv_stage(w, 2 * w), conv_stage(2 * w, 4 * w)
        )  # /8
        cells = (cfg.enlarged_rows // 8) * (cfg.enlarged_cols // 8)
        self.to_feature = nn.Sequential(
            nn.Flatten(1), nn.Linear(4 * w * cells, cfg.feature_dim), nn.ReLU(inplace=True)
        )
        self.gru = nn.GRU(cfg.feature_dim, cfg.rnn_hidden, batch_first=True)
        self.heads = PoseHeads(cfg.rnn_hidden, cfg.hidden)

    def forward(self, mhi: Float[Tensor, "b l 13 t"]) -> BaselineOutput:
        """Estimates for every frame of the clips (outputs carry the ``(B, L)`` axes)."""
        cfg = self.cfg
        check_shape(mhi, (None, None, NUM_MHI_ROWS, cfg.window), "PDEgoPose mhi")
        b, length = mhi.shape[:2]
        image = enlarge_mhi(mhi.flatten(0, 1), cfg.enlarged_rows, cfg.enlarged_cols)
        feature = self.to_feature(self.cnn(image)).reshape(b, length, -1)
        seq, _ = self.gru(feature)
        keypoints, f, u = self.heads(seq)
        return BaselineOutput(keypoints, f, u)
