"""The networks behind the streaming estimator: what it calls per frame (:class:`Networks`), the
torch backend (:class:`TorchNetworks`) and the runs streaming can feed (:func:`load_run_networks`).
The onnxruntime backend is :class:`egopose.runtime.onnx_export.OnnxNetworks`."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from egopose.models import Stage1RNN
from egopose.runs.networks import RunNetworks, load_networks

__all__ = ["Networks", "TorchNetworks", "load_run_networks"]


def load_run_networks(run_dir: Path) -> RunNetworks:
    """The networks of a ``stage2`` run (full model) or a ``stage1`` run that streaming can feed
    from images and camera poses (:func:`egopose.runs.networks.load_networks`: upstream runs
    verified by the weights' sha256 recorded at training time).

    Raises:
        CheckpointError: not a run folder, missing or changed upstream runs.
        ValueError: a run the streaming path cannot feed: a shape run alone, the ``hand_map``
            variant (needs hand pixels), or a run that needs a mask but was trained on the
            rendered ones (``--gt-mask``: no shape net to predict it).
    """
    nets = load_networks(Path(run_dir))
    stage1_dir = nets.stage1_dir
    if nets.cfg1.variant == "hand_map":
        raise ValueError(
            f"{stage1_dir}: the hand_map variant needs hand pixels per frame; streaming from "
            "images is defined for the mask-based variants"
        )
    needs_mask = nets.stage == "stage2" or nets.cfg1.uses_shape
    if needs_mask and nets.shape_net is None:
        raise ValueError(
            f"{stage1_dir}: trained on rendered masks (--gt-mask) without a shape net; "
            "streaming predicts the mask, so it needs a run trained with --shape-run"
        )
    if not needs_mask and nets.shape_net is not None:  # a mask only for L_c: not run live
        sha = {k: v for k, v in nets.weights_sha256.items() if k != "shape_net"}
        nets = dataclasses.replace(nets, shape_net=None, weights_sha256=sha)
    return nets


@runtime_checkable  # checked at run time under the test suite's jaxtyping/beartype hook
class Networks(Protocol):
    """What the estimator calls per frame; tensors in, tensors out (CPU or the device).

    ``stage1`` takes ``(1, 13, W)`` windows and ``(1, C, S, S)`` shape input (either may be
    ``None`` where the variant lacks the branch) and the GRU state (``None`` = zeros; ignored
    by per-frame stage 1) and returns ``(keypoints (1, 17, 3), f (1, 3), u (1, 3),
    motion_feature (1, D) or None, state)``.
    """

    device: torch.device

    def shape_logits(self, rgb: Tensor) -> Tensor: ...

    def stage1(
        self, mhi: Tensor | None, shape_input: Tensor | None, hidden: Any
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Any]: ...

    def stage2(self, volume: Tensor, motion_feature: Tensor | None, kp1: Tensor) -> Tensor: ...


class TorchNetworks:
    """The run's torch modules as :class:`Networks` (eval mode, on ``device``)."""

    def __init__(self, nets: RunNetworks, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' requested but torch sees no CUDA GPU")
        self.shape_net = None if nets.shape_net is None else nets.shape_net.to(self.device)
        self.net1 = nets.stage1.to(self.device)
        self.net2 = None if nets.stage2 is None else nets.stage2.to(self.device)
        self.rnn = nets.is_rnn

    def shape_logits(self, rgb: Tensor) -> Tensor:
        assert self.shape_net is not None
        return self.shape_net(rgb)

    def stage1(
        self, mhi: Tensor | None, shape_input: Tensor | None, hidden: Any
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Any]:
        if isinstance(self.net1, Stage1RNN):  # ``self.rnn``
            assert mhi is not None and shape_input is not None
            out, hidden = self.net1.forward_with_state(mhi[:, None], shape_input[:, None], hidden)
            mf = out.motion_feature
            assert mf is not None  # stage1_rnn has both branches
            return out.keypoints[:, 0], out.f[:, 0], out.u[:, 0], mf[:, 0], hidden
        out = self.net1(mhi, shape_input)
        return out.keypoints, out.f, out.u, out.motion_feature, None

    def stage2(self, volume: Tensor, motion_feature: Tensor | None, kp1: Tensor) -> Tensor:
        assert self.net2 is not None
        return self.net2(volume, motion_feature, kp1)
