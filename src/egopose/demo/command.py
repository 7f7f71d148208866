"""``egopose demo``: the quick demo with the shipped model, or ``--train``: train everything.

Mounted by :mod:`egopose.cli` from :func:`register` (``commands`` may not import ``demo``:
docs/architecture.md).
"""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.demo.pretrained import PretrainedDemoConfig, run_pretrained_demo
from egopose.demo.training import DemoConfig, run_demo

__all__ = ["demo_command", "register"]


def register(app: typer.Typer) -> None:
    """Mount ``egopose demo`` on the root CLI."""
    app.command("demo")(demo_command)


def demo_command(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
    train: bool = typer.Option(
        False,
        "--train/--pretrained",
        help="Train every model on procedural motion first (about 13 min), instead of running "
        "the shipped model (about 1 min).",
    ),
    run: str = typer.Option(
        "pretrained", "--run", help="The shipped model the quick demo runs (not with --train)."
    ),
    frames: int = typer.Option(450, "--frames", help="Video frames of the quick demo (30 fps)."),
    ablations: bool = typer.Option(
        True,
        "--ablations/--no-ablations",
        help="The quick demo also runs and scores the ablations the model ships "
        "(MotionOnly, ShapeOnly).",
    ),
    sequences: int = typer.Option(8, "--sequences", help="--train: procedural sequences."),
    duration_s: float = typer.Option(30.0, "--duration-s", help="--train: seconds each."),
    seed: int = typer.Option(0, "--seed", help="--train: seed of the first sequence."),
    shape_steps: int = typer.Option(400, "--shape-steps", help="--train: shape-net steps."),
    stage1_steps: int = typer.Option(800, "--stage1-steps", help="--train: stage-1 steps."),
    stage2_steps: int = typer.Option(300, "--stage2-steps", help="--train: stage-2 steps."),
    baseline_steps: int = typer.Option(
        300, "--baseline-steps", help="--train: steps of each trained baseline."
    ),
    baseline_batch_size: int = typer.Option(
        32, "--baseline-batch-size", help="--train: batch size of the trained baselines."
    ),
    workers: int = typer.Option(2, "--workers", help="--train: processes rendering the data."),
) -> None:
    """Run the shipped model on a fisheye video it has never seen and score it against the truth
    (about 1 minute), or with --train the whole pipeline on procedural motion: synthetic dataset,
    training, evaluation against AllStand / AllSit (about 13 minutes on a 2-core CPU)."""
    if out.exists() and not out.is_dir():  # before any work (commands.outputs, one rank up)
        raise typer.BadParameter(f"--out {out}: is a file, want a folder")
    try:
        if not train:
            quick = PretrainedDemoConfig(model=run, frames=frames, ablations=ablations)
        else:
            config = DemoConfig(
                sequences=sequences,
                duration_s=duration_s,
                seed=seed,
                shape_steps=shape_steps,
                stage1_steps=stage1_steps,
                stage2_steps=stage2_steps,
                baseline_steps=baseline_steps,
                baseline_batch_size=baseline_batch_size,
                workers=workers,
            )
    except ValueError as exc:  # the root command reports it as a bad argument (exit 2)
        raise typer.BadParameter(str(exc)) from exc
    if train:
        run_demo(out, config, log=typer.echo)
    else:
        run_pretrained_demo(out, quick, log=typer.echo)
