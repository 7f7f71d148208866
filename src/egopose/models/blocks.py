"""Building blocks shared by the networks (layer tables: docs/models.md).

Design. The paper's figures name two blocks, ``B(.)`` and ``C(.)`` (its Fig. 3, whose parameter
lists are "input/output channels, kernel size, stride and padding"); the figures are lost, so
egopose defines them as

* **B(c_in, c_out, k, s, p)**: ``Conv(k, s, p, bias=False) → BatchNorm → ReLU``;
* **C(c_in, c_out)**: two 3×3 ``B`` blocks, the first with stride ``s`` (downsampling), the second
  with stride 1 — a VGG-style stage.

Every op here exports to ONNX (Conv, BatchNormalization, Relu, MaxPool, Resize, Gemm) and an
eval-mode BatchNorm folds into the preceding convolution, so the runtime pays for the convolution
only. No block has data-dependent control flow.
"""

from __future__ import annotations

from torch import SymInt, Tensor, nn

__all__ = ["check_shape", "conv_bn_relu", "conv_stage", "mlp"]


def conv_bn_relu(
    c_in: int, c_out: int, *, kernel: int = 3, stride: int = 1, padding: int = 1, dims: int = 2
) -> nn.Sequential:
    """The B block: ``Conv(kernel, stride, padding, no bias) → BatchNorm → ReLU``.

    Args:
        c_in: input channels.
        c_out: output channels.
        kernel: kernel size (square / cubic).
        stride: stride.
        padding: zero padding.
        dims: 2 for images, 3 for volumes.

    Returns:
        The block; spatial size ``⌊(n + 2p − k)/s⌋ + 1`` per axis.
    """
    if dims == 2:
        conv: nn.Module = nn.Conv2d(c_in, c_out, kernel, stride, padding, bias=False)
        norm: nn.Module = nn.BatchNorm2d(c_out)
    elif dims == 3:
        conv = nn.Conv3d(c_in, c_out, kernel, stride, padding, bias=False)
        norm = nn.BatchNorm3d(c_out)
    else:
        raise ValueError(f"dims must be 2 or 3, got {dims}")
    return nn.Sequential(conv, norm, nn.ReLU(inplace=True))


def conv_stage(c_in: int, c_out: int, *, stride: int = 2, dims: int = 2) -> nn.Sequential:
    """The C block: ``B(c_in, c_out, 3, stride, 1) → B(c_out, c_out, 3, 1, 1)``."""
    return nn.Sequential(
        conv_bn_relu(c_in, c_out, stride=stride, dims=dims),
        conv_bn_relu(c_out, c_out, stride=1, dims=dims),
    )


def mlp(d_in: int, hidden: int, d_out: int, *, zero_last: bool = False) -> nn.Sequential:
    """A two-layer fully connected head ``Linear → ReLU → Linear`` (linear output).

    ``zero_last``: the last layer starts at zero (a residual head that begins as the identity
    of what it corrects)."""
    first = nn.Linear(d_in, hidden)  # built first: the same random draws as ever
    last = nn.Linear(hidden, d_out)
    if zero_last:
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
    return nn.Sequential(first, nn.ReLU(inplace=True), last)


def check_shape(x: Tensor, expected: tuple[int | SymInt | None, ...], name: str) -> None:
    """Raise a ValueError naming ``name`` when ``x.shape`` does not match (``None``: any size;
    sizes are symbolic while ``torch.export`` traces, hence ``SymInt``)."""
    if x.ndim != len(expected) or any(
        e is not None and s != e for s, e in zip(x.shape, expected, strict=True)
    ):
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")
