"""``egopose synth``: build a synthetic training dataset (paper 3.2.2, 3.5; docs/dataset.md).

``egopose synth --source bvh:DIR --source amc:DIR --source procedural:N --out DIR`` discovers the
sequences, renders every frame's self-view (mask, part labels, RGB composite on a background),
records the poses, head vectors, motion history columns and keypoint visibility, and writes
``DIR/sequences/<id>.npz`` plus ``DIR/manifest.json`` and ``DIR/splits.json``. Reruns resume;
``--shard I/N`` builds one slice of a SLURM array; ``--phases K`` and ``--speeds LIST`` add
time-phase and playback-speed variants of every source as sequences of their own;
``--source-stride NAME=K`` keeps every K-th frame of a train-only source (docs/dataset.md).
"""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.errors import BadArgument, BadData, config_arguments
from egopose.commands.options import SplitMethodChoice
from egopose.commands.outputs import check_output_dir

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    app.command("synth")(synth)


def synth(
    source: list[str] = typer.Option(
        ...,
        "--source",
        help="bvh:DIR (every *.bvh under DIR), amc:DIR (every *.amc under DIR, each on the .asf "
        "in its folder) or procedural:N (N sequences); repeatable.",
    ),
    out: Path = typer.Option(..., "--out", help="Dataset folder (created; reruns resume)."),
    split_method: SplitMethodChoice = typer.Option(
        "paper", "--split-method", help="How the split is made: paper (random 3:1) or by-subject."
    ),
    train_only: list[str] | None = typer.Option(
        None,
        "--train-only",
        help="A source (folder name, e.g. bandai_namco_1) used as extra training data only: "
        "always on the train side; the split is made over the others. Repeatable.",
    ),
    test_subjects: list[str] | None = typer.Option(
        None,
        "--test-subjects",
        help="by-subject: a subject of the test side (e.g. cmu:06, acclaim:dg) instead of the "
        "frame-balanced choice. Repeatable.",
    ),
    source_stride: list[str] | None = typer.Option(
        None,
        "--source-stride",
        help="NAME=K: keep every K-th frame of a --train-only source's sequences (motion "
        "windows stay at --fps). Repeatable.",
    ),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate to resample to."),
    image_size: int = typer.Option(256, "--image-size", help="Square image side in pixels."),
    fov_deg: float = typer.Option(180.0, "--fov-deg", help="Field of view of the fisheye lens."),
    workers: int = typer.Option(1, "--workers", help="Processes (spawn); output is the same."),
    shard: str = typer.Option("0/1", "--shard", help="I/N: only sequences with index % N == I."),
    seed: int = typer.Option(0, "--seed", help="Global seed."),
    strict: bool = typer.Option(
        False, "--strict", help="Fail on a bad mocap file instead of skipping it."
    ),
    max_frames: int | None = typer.Option(
        None, "--max-frames-per-sequence", help="Keep at most M frames per sequence."
    ),
    backgrounds: Path | None = typer.Option(
        None, "--backgrounds", help="Folder of background photos (default: procedural)."
    ),
    phases: int = typer.Option(
        1,
        "--phases",
        help="Time phases per mocap file whose rate is m x --fps (at most m; CMU 120 fps: 4).",
    ),
    speeds: str = typer.Option(
        "1.0", "--speeds", help="Comma-separated playback speeds in [0.5, 2], e.g. 0.85,1.0,1.15."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Render a synthetic dataset from mocap folders (BVH, ASF/AMC) and/or procedural motion."""
    check_output_dir(out)
    from egopose.synthesis.config import SynthConfig, parse_speeds
    from egopose.synthesis.dataset import SynthError, build_dataset, parse_shard
    from egopose.synthesis.sources import parse_source_spec
    from egopose.synthesis.strides import parse_source_strides

    if workers < 1:
        raise BadArgument(f"--workers must be >= 1, got {workers}")
    if backgrounds is not None and not backgrounds.is_dir():
        raise BadArgument(f"--backgrounds {backgrounds}: not a folder")
    with config_arguments():  # SourceSpecError is a ValueError too
        specs = [parse_source_spec(s) for s in source]
        shard_ij = parse_shard(shard)
        strides = parse_source_strides(list(source_stride or ()))
        config = SynthConfig(
            fps=fps,
            image_size=image_size,
            fov_deg=fov_deg,
            seed=seed,
            max_frames_per_sequence=max_frames,
            backgrounds_dir=None if backgrounds is None else str(backgrounds.resolve()),
            phases=phases,
            speeds=parse_speeds(speeds),
        )
    try:
        report = build_dataset(
            specs,
            out,
            config,
            split=split_method,
            train_only=list(train_only or ()),
            test_subjects=list(test_subjects or ()),
            source_strides=strides,
            shard=shard_ij,
            workers=workers,
            strict=strict,
            progress=progress,
        )
    except SynthError as exc:
        raise BadData(str(exc)) from exc
    rate = report.frames / report.seconds if report.seconds > 0 else float("nan")
    typer.echo(
        f"wrote {report.manifest_path}: {report.sequences} sequences, {report.frames} frames "
        f"({report.built} built, {report.reused} reused, {len(report.skipped)} skipped) "
        f"in {report.seconds:.1f} s ({rate:.1f} frames/s)"
    )
    padding = report.window_padding
    typer.echo(
        f"frames whose {padding['window']}-frame motion window starts before the clip (padded "
        "by standing still at its first frame): "
        + ", ".join(
            f"{name} {row['padded_frames']} of {row['frames']} "
            f"({row['shorter_than_window']} clips shorter than the window)"
            for name, row in padding["by_source"].items()
        )
    )
    if any(k != 1 for k in strides.values()):
        typer.echo(
            "strided (every K-th frame kept, motion windows at --fps): "
            + ", ".join(f"{name} K={k}" for name, k in strides.items() if k != 1)
        )
    if report.phases_limited:
        typer.echo(
            f"{len(report.phases_limited)} sources have fewer than --phases {phases} phases "
            f"(e.g. {next(iter(report.phases_limited.values()))}); see the manifest's variants",
            err=True,
        )
    for s in report.skipped:
        typer.echo(f"skipped {s['source']}: {s['reason']}", err=True)
    for d in report.damaged:
        typer.echo(f"rebuilt damaged {d['file']}: {d['problem']}", err=True)
