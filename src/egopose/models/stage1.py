"""Stage 1: the initial egopose from the motion and shape features (paper 3.2.3).

Frames: keypoints, f and u are in the body-local frame (hip centre origin, y up, faces +z, +x the
wearer's left), docs/conventions.md. Layer tables: docs/models.md.

Design. :class:`Stage1Features` runs the two branches — the motion feature net on the motion
history window and the shape feature net (with its balancer) on the downsampled foreground mask —
and concatenates the 512-d motion feature with the 16-d balanced shape feature. Three fully
connected heads (``Linear → ReLU → Linear``) regress the 17 keypoints (51 values) and the two head
vectors ``f`` and ``u`` from it (the paper's Fig. 5a). The head vectors come out raw: the
orthogonality loss ``L_o`` keeps them near orthonormal, and a consumer that needs an exact frame
re-orthonormalises (``egopose.losses.camera_pose_from_head``).

Attitude (``cfg.attitude``, beyond the paper; the window then has 16 rows, rows 13-15 the
gravity direction in the camera frame, :mod:`egopose.features.attitude`): ``"window"`` gives all
16 rows to the motion feature net; ``"head"`` gives it the paper's 13 and appends the current
frame's attitude (the last column of rows 13-15) to the fused feature of the ``f`` and ``u``
heads only, so the keypoint head sees what it sees without the attitude. With
``cfg.attitude_snap`` the heads' ``f`` and ``u`` are then mapped to the nearest head pose whose
pitch and roll are the current attitude's (:mod:`egopose.models.attitude_snap`): unit and
orthogonal, only their yaw learnt.

Variants: ``motion_only`` and ``shape_only`` build only one branch (the fused feature is then
512-d or 16-d, and the absent input may be ``None``); ``shape_only`` has no motion feature, so its
:class:`Stage1Output` carries ``motion_feature=None``; ``no_height`` and ``hand_map`` change the
branches' inputs (:mod:`egopose.models.motion_net`, :mod:`egopose.models.shape_net`).

:class:`Stage1RNN` (the ``stage1_rnn`` ablation) runs the same per-frame features over sequences
``(B, L, ...)`` and a single-layer GRU over the fused features before the heads; it is causal, and
:meth:`Stage1RNN.forward_with_state` carries the GRU state for streaming, so feeding a sequence in
pieces equals feeding it whole.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from jaxtyping import Float
from torch import Tensor, nn

from egopose.features.attitude import ATTITUDE_ROWS, NUM_ATTITUDE_ROWS
from egopose.features.motion_history import NUM_MHI_ROWS
from egopose.models.attitude_snap import snap_head_to_gravity
from egopose.models.blocks import check_shape, mlp
from egopose.models.config import ModelConfig
from egopose.models.motion_net import MotionFeatureNet
from egopose.models.shape_net import ShapeFeatureNet
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["Stage1", "Stage1Features", "Stage1Output", "Stage1RNN", "build_stage1"]


class Stage1Output(NamedTuple):
    """Stage-1 estimates (a NamedTuple, so it traces and exports as a plain tuple).

    Attributes:
        keypoints: ``(B, 17, 3)`` body keypoints, metres, body-local frame, ``KEYPOINTS`` order
            (``(B, L, 17, 3)`` from :class:`Stage1RNN`; likewise below).
        f: ``(B, 3)`` facing direction, body-local frame (not normalised).
        u: ``(B, 3)`` head up direction, body-local frame (not normalised).
        motion_feature: ``(B, motion_feature_dim)`` motion feature, the input of stage 2; ``None``
            for the ``shape_only`` variant.
    """

    keypoints: Tensor
    f: Tensor
    u: Tensor
    motion_feature: Tensor | None


class Stage1Features(nn.Module):
    """The two stage-1 branches and their concatenation (the fusion network's input).

    Attributes:
        motion_net: :class:`MotionFeatureNet`, or ``None`` for ``shape_only``.
        shape_net: :class:`ShapeFeatureNet` (with the balancer), or ``None`` for ``motion_only``.
        out_dim: length of the fused feature.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.motion_net = MotionFeatureNet(cfg) if cfg.uses_motion else None
        self.shape_net = ShapeFeatureNet(cfg) if cfg.uses_shape else None
        self.out_dim = cfg.motion_feature_dim * cfg.uses_motion + (
            cfg.shape_feature_dim * cfg.uses_shape
        )

    def forward(
        self, mhi: Float[Tensor, "b r t"] | None, shape_input: Float[Tensor, "b c s s"] | None
    ) -> tuple[Float[Tensor, "b d"], Float[Tensor, "b m"] | None]:
        """Fused feature ``(B, out_dim)`` and the motion feature (``None`` without the branch).
        In the ``"head"`` attitude mode the motion feature net sees rows 0-12 of ``mhi``.

        Args:
            mhi: ``(B, mhi_rows, mhi_window)``; may be ``None`` for ``shape_only``.
            shape_input: ``(B, C, mask_size, mask_size)``; may be ``None`` for ``motion_only``.

        Raises:
            ValueError: an input the variant needs is ``None`` (named).
        """
        parts = []
        motion_feature = None
        if self.motion_net is not None:
            if mhi is None:
                raise ValueError(f"variant {self.cfg.variant!r} needs the mhi input, got None")
            rows = mhi if self.cfg.attitude != "head" else mhi[:, :NUM_MHI_ROWS]
            motion_feature = self.motion_net(rows)
            parts.append(motion_feature)
        if self.shape_net is not None:
            if shape_input is None:
                raise ValueError(
                    f"variant {self.cfg.variant!r} needs the shape_input input, got None"
                )
            parts.append(self.shape_net(shape_input))
        fused = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
        return fused, motion_feature


class _Heads(nn.Module):
    """The three fully connected heads: keypoints, f, u (the last two also take the current
    attitude in the ``"head"`` attitude mode)."""

    def __init__(self, cfg: ModelConfig, d_in: int) -> None:
        super().__init__()
        self.head_attitude = cfg.attitude == "head"
        self.attitude_snap = cfg.attitude_snap
        d_head = d_in + (NUM_ATTITUDE_ROWS if self.head_attitude else 0)
        self.keypoints = mlp(d_in, cfg.keypoint_head_hidden, NUM_KEYPOINTS * 3)
        self.f = mlp(d_head, cfg.head_vector_hidden, 3)
        self.u = mlp(d_head, cfg.head_vector_hidden, 3)

    def forward(
        self, x: Float[Tensor, "*b d"], mhi: Float[Tensor, "*b r t"] | None
    ) -> tuple[Float[Tensor, "*b 17 3"], Float[Tensor, "*b 3"], Float[Tensor, "*b 3"]]:
        kp = self.keypoints(x)
        xh = x
        if self.head_attitude or self.attitude_snap:
            assert mhi is not None  # the attitude rows are in the motion window (config check)
            gravity = mhi[..., ATTITUDE_ROWS, -1]  # the current frame's attitude
            if self.head_attitude:
                xh = torch.cat((x, gravity), dim=-1)
        f, u = self.f(xh), self.u(xh)
        if self.attitude_snap:
            f, u = snap_head_to_gravity(f, u, gravity)
        return kp.reshape(*kp.shape[:-1], NUM_KEYPOINTS, 3), f, u


class Stage1(nn.Module):
    """Per-frame stage 1: ``(mhi, shape_input)`` → :class:`Stage1Output`.

    Args:
        cfg: the model config; any variant but ``stage1_rnn`` (use :class:`Stage1RNN` or
            :func:`build_stage1`).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.variant == "stage1_rnn":
            raise ValueError("variant 'stage1_rnn' is built by Stage1RNN, not Stage1")
        self.cfg = cfg
        self.features = Stage1Features(cfg)
        self.heads = _Heads(cfg, self.features.out_dim)

    def forward(
        self, mhi: Float[Tensor, "b r t"] | None, shape_input: Float[Tensor, "b c s s"] | None
    ) -> Stage1Output:
        """Stage-1 estimates for ``(B, mhi_rows, mhi_window)`` and ``(B, C, S, S)`` inputs."""
        fused, motion_feature = self.features(mhi, shape_input)
        keypoints, f, u = self.heads(fused, mhi)
        return Stage1Output(keypoints, f, u, motion_feature)


class Stage1RNN(nn.Module):
    """Recurrent stage 1 over sequences (the ``stage1_rnn`` ablation).

    Per-frame fused features (both branches) go through a single-layer GRU (``rnn_hidden``) and
    the three heads. Inputs are ``(B, L, mhi_rows, mhi_window)`` and ``(B, L, C, S, S)``; every
    output field gets the extra ``L`` axis; ``motion_feature`` is the per-frame motion feature
    (the GRU's input part), so stage 2 is the same for both stage-1 kinds.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.variant != "stage1_rnn":
            raise ValueError(f"Stage1RNN needs variant 'stage1_rnn', got {cfg.variant!r}")
        self.cfg = cfg
        self.features = Stage1Features(cfg)
        self.gru = nn.GRU(self.features.out_dim, cfg.rnn_hidden, batch_first=True)
        self.heads = _Heads(cfg, cfg.rnn_hidden)

    def forward(
        self, mhi: Float[Tensor, "b l r t"], shape_input: Float[Tensor, "b l c s s"]
    ) -> Stage1Output:
        """Stage-1 estimates for every frame of the sequences (GRU state starts at zero)."""
        return self.forward_with_state(mhi, shape_input, None)[0]

    def forward_with_state(
        self,
        mhi: Float[Tensor, "b l r t"],
        shape_input: Float[Tensor, "b l c s s"],
        hidden: Float[Tensor, "1 b h"] | None,
    ) -> tuple[Stage1Output, Float[Tensor, "1 b h"]]:
        """Like :meth:`forward`, from GRU state ``hidden`` (``(1, B, rnn_hidden)``, ``None`` =
        zeros); also returns the state after the last frame."""
        cfg = self.cfg
        check_shape(mhi, (None, None, cfg.mhi_rows, cfg.mhi_window), "Stage1RNN mhi")
        b, length = mhi.shape[:2]
        s = cfg.mask_size
        check_shape(
            shape_input, (b, length, cfg.shape_input_channels, s, s), "Stage1RNN shape_input"
        )
        fused, motion_feature = self.features(mhi.flatten(0, 1), shape_input.flatten(0, 1))
        seq, hidden = self.gru(fused.reshape(b, length, -1), hidden)
        keypoints, f, u = self.heads(seq, mhi)
        assert motion_feature is not None  # stage1_rnn has both branches
        return Stage1Output(keypoints, f, u, motion_feature.reshape(b, length, -1)), hidden


def build_stage1(cfg: ModelConfig) -> Stage1 | Stage1RNN:
    """The stage-1 network of ``cfg.variant``: :class:`Stage1RNN` for ``stage1_rnn``, else
    :class:`Stage1`."""
    return Stage1RNN(cfg) if cfg.variant == "stage1_rnn" else Stage1(cfg)
