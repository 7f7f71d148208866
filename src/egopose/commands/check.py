"""``egopose check --data DATASET``: verify a synthetic dataset, every file (docs/dataset.md).

Validates the manifests (schema, shards, configs) and checks every sequence file against its
record (:func:`egopose.data.verify.verify_dataset`): size and sha256, members, dtypes, shapes,
frame count; with ``--deep`` (and always for files with no recorded hash) every member's CRC-32.
Prints one line per damaged sequence and a summary with the rate; exits 1 when any sequence is
damaged, 0 when the dataset is clean.
"""

from __future__ import annotations

import typer

from egopose.commands.errors import BadData
from egopose.commands.options import Data

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    app.command("check")(check)


def check(
    data: Data,
    deep: bool = typer.Option(
        False, "--deep", help="Also inflate every array and check its CRC-32 (slower)."
    ),
    threads: int = typer.Option(4, "--threads", min=1, help="Files checked at once."),
) -> None:
    """Verify a dataset: manifest schema, every sequence file's hash, shapes and frame count."""
    from egopose.data.verify import verify_dataset

    result = verify_dataset([str(r) for r in data], deep=deep, threads=threads)
    for sid, c in result.damaged.items():
        typer.echo(f"damaged {sid}: {c.path}: {'; '.join(c.problems)}")
    mb = result.nbytes / 1e6
    rate = mb / result.seconds if result.seconds > 0 else float("nan")
    unhashed = len(result.unhashed)
    typer.echo(
        f"checked {len(result.checks)} sequences ({result.frames} frames, {mb:.1f} MB) in "
        f"{result.seconds:.2f} s ({rate:.0f} MB/s, {result.frames / max(result.seconds, 1e-9):.0f}"
        f" frames/s): {len(result.damaged)} damaged"
        + (f", {unhashed} with no hash recorded (checked by CRC)" if unhashed else "")
    )
    if result.damaged:
        raise BadData(
            f"{len(result.damaged)} of {len(result.checks)} sequences damaged",
            file=", ".join(str(r) for r in result.roots),
            hint="rerun 'egopose synth' with the same options: it rebuilds exactly these",
        )
