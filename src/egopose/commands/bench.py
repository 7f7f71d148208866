"""``egopose bench latency``: per-stage per-frame latency and memory of the streaming estimator.

``egopose bench latency --run RUN_DIR --backend torch|onnx [--backend ...] [--device cpu|cuda]
[--frames N] [--warmup N] [--threads N] [--json FILE]`` prints one table (a column per backend)
and writes the reports as JSON (:mod:`egopose.runtime.latency`, docs/runtime.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

__all__ = ["bench_app", "latency", "register"]

bench_app = typer.Typer(
    name="bench",
    help="Benchmarks of the runtime.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def register(app: typer.Typer) -> None:
    """Mount the ``bench`` group on the root CLI."""
    app.add_typer(bench_app, name="bench")


@bench_app.command("latency")
def latency(
    run: Path = typer.Option(..., "--run", help="A stage2 or stage1 run folder."),
    backend: list[str] = typer.Option(
        ["torch"], "--backend", help="torch or onnx (repeat for both)."
    ),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    frames: int = typer.Option(200, "--frames", help="Timed frames."),
    warmup: int = typer.Option(20, "--warmup", help="Untimed frames first."),
    threads: int | None = typer.Option(None, "--threads", help="torch intra-op threads."),
    onnx_dir: Path | None = typer.Option(
        None, "--onnx-dir", help="Folder from export-onnx (default: export to a temp folder)."
    ),
    json_path: Path | None = typer.Option(None, "--json", help="Write the reports here."),
) -> None:
    """Time every stage of the per-frame path and print a median / p99 table."""
    import torch

    from egopose.runtime.latency import format_table, measure_latency
    from egopose.runtime.streaming import StreamingEstimator
    from egopose.training.checkpoint import CheckpointError

    bad = sorted(set(backend) - {"torch", "onnx"})
    if bad:
        typer.echo(f"error: --backend must be torch or onnx, got {bad}", err=True)
        raise typer.Exit(code=2)
    if device not in ("cpu", "cuda"):
        typer.echo(f"error: --device must be cpu or cuda, got {device!r}", err=True)
        raise typer.Exit(code=2)
    if threads is not None:
        torch.set_num_threads(threads)
    reports = []
    try:
        for name in backend:
            est = StreamingEstimator.from_run(
                run, name, device=device, onnx_dir=onnx_dir if name == "onnx" else None
            )
            reports.append(measure_latency(est, backend=name, frames=frames, warmup=warmup))
    except (CheckpointError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    typer.echo(format_table(reports))
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps([r.to_dict() for r in reports], indent=1) + "\n")
        typer.echo(f"wrote {json_path}")
