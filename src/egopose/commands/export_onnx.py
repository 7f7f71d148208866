"""``egopose export-onnx --run RUN --out DIR``: write a run's networks as ONNX (docs/runtime.md).

Writes ``shape_net.onnx``, ``stage1.onnx`` and (stage-2 runs) ``stage2.onnx`` with
``export.json`` (:mod:`egopose.runtime.onnx_export`), then checks every graph in onnxruntime
against torch on random inputs and prints the largest difference.
"""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.errors import BadData
from egopose.commands.outputs import check_output_dir
from egopose.commands.run_arg import RUN_HELP, run_folder

__all__ = ["export_onnx_command", "register"]

TOLERANCE = 1e-4
"""Largest accepted absolute difference between onnxruntime and torch outputs."""


def register(app: typer.Typer) -> None:
    """Mount ``export-onnx`` on the root CLI."""
    app.command("export-onnx")(export_onnx_command)


def export_onnx_command(
    run: str = typer.Option("pretrained", "--run", help="The model: " + RUN_HELP + "."),
    out: Path = typer.Option(..., "--out", help="Output folder (new or empty)."),
    opset: int = typer.Option(18, "--opset", help="ONNX opset."),
) -> None:
    """Export the run's networks (shape net, stage 1, stage 2) to ONNX and verify them."""
    check_output_dir(out)
    from egopose.runs import CheckpointError
    from egopose.runtime.backends import load_run_networks
    from egopose.runtime.onnx_export import (
        OnnxNetworks,
        compare_with_torch,
        export_networks,
    )

    try:
        nets = load_run_networks(run_folder(run))
        manifest = export_networks(nets, out, opset=opset)
        diffs = compare_with_torch(nets, OnnxNetworks(out, expected_sha256=nets.weights_sha256))
    except (CheckpointError, ValueError, FileExistsError) as exc:
        raise BadData(str(exc)) from exc
    for name, graph in manifest["graphs"].items():
        typer.echo(
            f"{out / graph['file']}: inputs {', '.join(graph['inputs'])}; "
            f"max |onnxruntime - torch| = {diffs[name]:.2e}"
        )
    worst = max(diffs.values())
    if worst > TOLERANCE:
        raise BadData(
            f"onnxruntime differs from torch by {worst:.2e} > {TOLERANCE}",
            hint="report it with the run and the onnxruntime version",
        )
