"""``egopose demo``: the end-to-end demo on procedural motion (see :mod:`egopose.demo`)."""

from __future__ import annotations

from pathlib import Path

import typer

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)


def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output folder."),
    sequences: int = typer.Option(3, "--sequences", min=1, help="Procedural sequences."),
    duration_s: float = typer.Option(20.0, "--duration-s", min=2.0, help="Seconds each."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first sequence."),
) -> None:
    """Run the pipeline end to end on the project's own procedural motion (no data needed)."""
    from egopose.demo import DemoConfig, run_demo

    run_demo(out, DemoConfig(sequences=sequences, duration_s=duration_s, seed=seed), log=typer.echo)
