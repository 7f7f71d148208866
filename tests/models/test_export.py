"""The networks export as static graphs of ONNX-mappable ops (no data-dependent control flow).

``torch.export`` fails on Python control flow that depends on tensor values; running the exported
program on *other* inputs and matching the eager result checks that nothing was baked in.
"""

from __future__ import annotations

import pytest
import torch

from egopose.models import ModelConfig, ShapeNet, Stage1, Stage1RNN, Stage2

# torch.export's own deprecation notices, and its note that nn.GRU re-assigns its flat weights.
pytestmark = [
    pytest.mark.filterwarnings("ignore:.*LeafSpec.*:FutureWarning"),
    pytest.mark.filterwarnings("ignore:.*_flat_weights.*:UserWarning"),
]

# Core aten ops after decomposition, each with a direct ONNX counterpart.
ONNX_MAPPABLE = {
    "<built-in function getitem>",
    "aten._assert_tensor_metadata.default",
    "aten._to_copy.default",  # Cast (stage 2's crops: voxel indices)
    "aten.clamp.default",  # Clip
    "aten.clone.default",  # Identity
    "aten.constant_pad_nd.default",  # Pad
    "aten.gather.default",  # GatherElements
    "aten.round.default",  # Round
    "aten.select.int",  # Gather
    "aten._native_batch_norm_legit_no_training.default",
    "aten.add.Tensor",
    "aten.addmm.default",
    "aten.bmm.default",
    "aten.cat.default",
    "aten.convolution.default",
    "aten.expand.default",
    "aten.full.default",
    "aten.max_pool2d_with_indices.default",
    "aten.mm.default",
    "aten.mul.Tensor",
    "aten.permute.default",
    "aten.relu.default",
    "aten.sigmoid.default",
    "aten.slice.Tensor",
    "aten.split_with_sizes.default",
    "aten.squeeze.dims",
    "aten.sub.Tensor",
    "aten.t.default",
    "aten.tanh.default",
    "aten.unsqueeze.default",
    "aten.upsample_bilinear2d.vec",
    "aten.view.default",
}


def _cases() -> list[tuple[str, torch.nn.Module, object]]:
    cpu = ModelConfig.preset("cpu")
    torch.manual_seed(0)
    return [
        ("ShapeNet", ShapeNet(cpu), lambda: (torch.rand(2, 3, 128, 128),)),
        ("Stage1", Stage1(cpu), lambda: (torch.randn(2, 13, 30), torch.rand(2, 1, 64, 64))),
        (
            "Stage1 shape_only",
            Stage1(ModelConfig.preset("cpu", variant="shape_only")),
            lambda: (None, torch.rand(2, 1, 64, 64)),
        ),
        (
            "Stage1RNN",
            Stage1RNN(ModelConfig.preset("cpu", variant="stage1_rnn")),
            lambda: (torch.randn(2, 3, 13, 30), torch.rand(2, 3, 1, 64, 64)),
        ),
        (
            "Stage2",
            Stage2(cpu),
            lambda: (
                (torch.rand(2, 1, 41, 41, 41) > 0.8).float(),
                torch.rand(2, 512),
                torch.randn(2, 17, 3),
            ),
        ),
        (
            "Stage2 crops",
            Stage2(ModelConfig.preset("cpu", stage2_design="crops")),
            lambda: (
                (torch.rand(2, 1, 41, 41, 41) > 0.8).float(),
                torch.rand(2, 512),
                0.6 * torch.randn(2, 17, 3),  # some outside the 2 m cube
            ),
        ),
    ]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: c[0])
def test_exports_static_graph_of_onnx_ops(case) -> None:
    _, net, make_inputs = case
    net.eval()
    with torch.no_grad():
        program = torch.export.export(net, make_inputs()).run_decompositions()
    ops = {str(n.target) for n in program.graph.nodes if n.op == "call_function"}
    assert ops <= ONNX_MAPPABLE, ops - ONNX_MAPPABLE
    fresh = make_inputs()
    with torch.no_grad():
        got, want = program.module()(*fresh), net(*fresh)
    got_t = [t for t in (got if isinstance(got, tuple) else (got,)) if t is not None]
    want_t = [t for t in (want if isinstance(want, tuple) else (want,)) if t is not None]
    assert len(got_t) == len(want_t)
    for a, b in zip(got_t, want_t, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
