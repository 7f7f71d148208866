"""``egopose bench latency``: per-stage per-frame latency and memory of the streaming estimator.

``egopose bench latency --run RUN_DIR --backend torch|onnx [--backend ...] [--device cpu|cuda]
[--frames N] [--warmup N] [--threads N] [--out FILE.json]`` prints one table (a column per backend)
and writes the reports as JSON (:mod:`egopose.runtime.latency`, docs/runtime.md).
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import typer

from egopose.atomic import write_json_atomic
from egopose.commands.errors import BadData
from egopose.commands.options import Device
from egopose.commands.outputs import check_output_file
from egopose.commands.run_arg import RUN_HELP, run_folder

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


class BackendName(StrEnum):
    """:data:`egopose.commands.options.Backend` as an enum (a repeatable option's choices)."""

    torch = "torch"
    onnx = "onnx"


@bench_app.command("latency")
def latency(
    run: str = typer.Option("pretrained", "--run", help="The model: " + RUN_HELP + "."),
    backend: list[BackendName] = typer.Option(
        [BackendName.torch], "--backend", help="Where the networks run (repeat for both)."
    ),
    device: Device = typer.Option("cpu", "--device", help="Torch device."),
    frames: int = typer.Option(200, "--frames", help="Timed frames."),
    warmup: int = typer.Option(20, "--warmup", help="Untimed frames first."),
    threads: int | None = typer.Option(None, "--threads", help="torch intra-op threads."),
    onnx_dir: Path | None = typer.Option(
        None, "--onnx-dir", help="Folder from export-onnx (default: export to a temp folder)."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write the reports here (JSON)."),
    remap: bool = typer.Option(
        True,
        "--remap/--no-remap",
        help="Time the lens remap from a 384-px 200-degree lens into the training camera too.",
    ),
    smooth: bool = typer.Option(
        True, "--smooth/--no-smooth", help="Time infer's smoother too (on by default)."
    ),
) -> None:
    """Time every stage of the per-frame path and print a median / p99 table."""
    if out is not None:
        check_output_file(out)
    import torch

    from egopose.camera import FisheyeCamera
    from egopose.device import LensRemap
    from egopose.runs import CheckpointError
    from egopose.runtime.latency import format_table, measure_latency
    from egopose.runtime.smoothing import SmoothingConfig
    from egopose.runtime.stream_config import StreamConfig
    from egopose.runtime.streaming import StreamingEstimator

    if threads is not None:
        torch.set_num_threads(threads)
    run_dir = run_folder(run)
    reports = []
    try:
        for name in (b.value for b in backend):
            config = StreamConfig(smoothing=SmoothingConfig() if smooth else None)
            est = StreamingEstimator.from_run(
                run_dir,
                name,
                device=device,
                config=config,
                onnx_dir=onnx_dir if name == "onnx" else None,
            )
            lens = LensRemap.between(FisheyeCamera.from_fov(384, 384, 200.0), est.camera)
            reports.append(
                measure_latency(
                    est, backend=name, frames=frames, warmup=warmup, remap=lens if remap else None
                )
            )
    except (CheckpointError, ValueError) as exc:
        raise BadData(str(exc)) from exc
    typer.echo(format_table(reports))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out, [r.to_dict() for r in reports])
        typer.echo(f"wrote {out}")
