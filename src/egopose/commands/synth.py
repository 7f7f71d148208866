"""``egopose synth``: build a synthetic training dataset (paper 3.2.2, 3.5; docs/dataset.md).

``egopose synth --source bvh:DIR --source procedural:N --out DIR`` discovers the sequences,
renders every frame's self-view (mask, part labels, RGB composite on a background), records the
poses, head vectors, motion history columns and keypoint visibility, and writes
``DIR/sequences/<id>.npz`` plus ``DIR/manifest.json`` and ``DIR/splits.json``. Reruns resume;
``--shard I/N`` builds one slice of a SLURM array; ``--phases K`` and ``--speeds LIST`` add
time-phase and playback-speed variants of every source as sequences of their own
(docs/dataset.md).
"""

from __future__ import annotations

from pathlib import Path

import typer

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    app.command("synth")(synth)


def synth(
    source: list[str] = typer.Option(
        ...,
        "--source",
        help="bvh:DIR (every *.bvh under DIR) or procedural:N (N sequences); repeatable.",
    ),
    out: Path = typer.Option(..., "--out", help="Dataset folder (created; reruns resume)."),
    split: str = typer.Option("paper", "--split", help="paper (random 3:1) or by-subject."),
    train_only: list[str] | None = typer.Option(
        None,
        "--train-only",
        help="A source (folder name, e.g. bandai_namco_1) used as extra training data only: "
        "always on the train side; the split is made over the others. Repeatable.",
    ),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate to resample to."),
    image_size: int = typer.Option(256, "--image-size", help="Square image side in pixels."),
    workers: int = typer.Option(1, "--workers", help="Processes (spawn); output is the same."),
    shard: str = typer.Option("0/1", "--shard", help="I/N: only sequences with index % N == I."),
    seed: int = typer.Option(0, "--seed", help="Global seed."),
    strict: bool = typer.Option(False, "--strict", help="Fail on a bad BVH instead of skipping."),
    max_frames: int | None = typer.Option(
        None, "--max-frames-per-sequence", help="Keep at most M frames per sequence."
    ),
    backgrounds: Path | None = typer.Option(
        None, "--backgrounds", help="Folder of background photos (default: procedural)."
    ),
    phases: int = typer.Option(
        1,
        "--phases",
        help="Time phases per BVH file whose rate is m x --fps (at most m; CMU 120 fps: 4).",
    ),
    speeds: str = typer.Option(
        "1.0", "--speeds", help="Comma-separated playback speeds in [0.5, 2], e.g. 0.85,1.0,1.15."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Render a synthetic dataset from BVH folders and/or procedural motion."""
    from egopose.synthesis.dataset import (
        SynthConfig,
        SynthError,
        build_dataset,
        parse_shard,
        parse_speeds,
    )
    from egopose.synthesis.sources import SourceSpecError, parse_source_spec
    from egopose.synthesis.splits import SPLIT_METHODS

    try:
        specs = [parse_source_spec(s) for s in source]
    except SourceSpecError as exc:
        raise typer.BadParameter(str(exc), param_hint="--source") from None
    try:
        shard_ij = parse_shard(shard)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--shard") from None
    if split not in SPLIT_METHODS:
        raise typer.BadParameter(
            f"{split!r}: want one of {', '.join(SPLIT_METHODS)}", param_hint="--split"
        )
    if workers < 1:
        raise typer.BadParameter(f"{workers}: want >= 1", param_hint="--workers")
    if phases < 1:
        raise typer.BadParameter(f"{phases}: want >= 1", param_hint="--phases")
    try:
        speed_values = parse_speeds(speeds)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--speeds") from None
    if backgrounds is not None and not backgrounds.is_dir():
        raise typer.BadParameter(f"{backgrounds} is not a folder", param_hint="--backgrounds")
    try:
        config = SynthConfig(
            fps=fps,
            image_size=image_size,
            seed=seed,
            max_frames_per_sequence=max_frames,
            backgrounds_dir=None if backgrounds is None else str(backgrounds.resolve()),
            phases=phases,
            speeds=speed_values,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    try:
        report = build_dataset(
            specs,
            out,
            config,
            split=split,
            train_only=list(train_only or ()),
            shard=shard_ij,
            workers=workers,
            strict=strict,
            progress=progress,
        )
    except SynthError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    rate = report.frames / report.seconds if report.seconds > 0 else float("nan")
    typer.echo(
        f"wrote {report.manifest_path}: {report.sequences} sequences, {report.frames} frames "
        f"({report.built} built, {report.reused} reused, {len(report.skipped)} skipped) "
        f"in {report.seconds:.1f} s ({rate:.1f} frames/s)"
    )
    if report.phases_limited:
        typer.echo(
            f"{len(report.phases_limited)} sources have fewer than --phases {phases} phases "
            f"(e.g. {next(iter(report.phases_limited.values()))}); see the manifest's variants",
            err=True,
        )
    for s in report.skipped:
        typer.echo(f"skipped {s['source']}: {s['reason']}", err=True)
