"""``egopose demo``: the end-to-end demo on procedural motion (see :mod:`egopose.demo`)."""

from __future__ import annotations

from pathlib import Path

import typer

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
    sequences: int = typer.Option(8, "--sequences", min=1, help="Procedural sequences."),
    duration_s: float = typer.Option(30.0, "--duration-s", min=2.0, help="Seconds each."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first sequence."),
    shape_steps: int = typer.Option(400, "--shape-steps", min=1, help="Shape-net steps."),
    stage1_steps: int = typer.Option(800, "--stage1-steps", min=1, help="Stage-1 steps."),
    stage2_steps: int = typer.Option(300, "--stage2-steps", min=1, help="Stage-2 steps."),
    baseline_steps: int = typer.Option(
        300, "--baseline-steps", min=1, help="Steps of each trained baseline."
    ),
    baseline_batch_size: int = typer.Option(
        32, "--baseline-batch-size", min=1, help="Batch size of the trained baselines."
    ),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes rendering the dataset."),
    train: bool = typer.Option(True, "--train/--no-train", help="Train and evaluate."),
) -> None:
    """Run the whole pipeline on the project's own procedural motion (no data needed): motion,
    synthetic dataset, training (full model, two ablations, the trained baselines), evaluation, and
    the paper's table against AllStand / AllSit."""
    from egopose.demo import DemoConfig, run_demo

    try:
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
            train=train,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    run_demo(out, config, log=typer.echo)
