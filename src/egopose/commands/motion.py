"""``egopose motion``: write procedural motion (docs/procedural_motion.md) as BVH files.

``egopose motion generate --out DIR --count N --seed S [--duration-s D] [--actions a,b,...]
[--fps 30]`` writes ``DIR/procedural_XXXX.bvh`` (centimetres, ``ZYX`` Euler channels, +y up)
and ``DIR/manifest.json`` with, per file, the seed, subject, frame count, the action segments
and the measured stance foot slide.
"""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.errors import BadArgument
from egopose.commands.outputs import check_output_dir

motion_app = typer.Typer(
    name="motion",
    help="Generate procedural full-body motion (the embedded default data).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def register(app: typer.Typer) -> None:
    """Mount the ``motion`` group on the root CLI."""
    app.add_typer(motion_app, name="motion")


@motion_app.command("generate")
def generate(
    out: Path = typer.Option(..., "--out", help="Output folder (created if missing)."),
    count: int = typer.Option(1, "--count", help="Number of sequences (one subject each)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the whole set."),
    duration_s: float = typer.Option(30.0, "--duration-s", help="Length of each sequence."),
    actions: str | None = typer.Option(
        None, "--actions", help="Comma-separated actions to draw from (default: all)."
    ),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate."),
) -> None:
    """Write COUNT procedural BVH files, a MANIFEST.tsv (subject per file) and a manifest.json."""
    check_output_dir(out)
    import numpy as np

    from egopose.atomic import write_json_atomic
    from egopose.motion import ACTIONS, foot_slide, generate_sequence
    from egopose.motion.folder import write_motion_folder

    if count < 1:
        raise BadArgument(f"--count must be >= 1, got {count}")
    if not duration_s > 0:
        raise BadArgument(f"--duration-s must be positive, got {duration_s}")
    if not fps > 0:
        raise BadArgument(f"--fps must be positive, got {fps}")
    pool = None
    if actions:
        pool = [a.strip() for a in actions.split(",") if a.strip()]
        unknown = [a for a in pool if a not in ACTIONS]
        if unknown:
            raise BadArgument(f"--actions: unknown actions {unknown}; known: {', '.join(ACTIONS)}")
    out.mkdir(parents=True, exist_ok=True)
    seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(seed).spawn(count)]
    motions = [generate_sequence(s, duration_s, fps, pool) for s in seeds]
    names = [f"procedural_{k:04d}.bvh" for k in range(count)]
    write_motion_folder(motions, out, names, [f"procedural:{s}" for s in seeds])
    entries = []
    for name, s, motion in zip(names, seeds, motions, strict=True):
        meta = motion.meta
        entries.append(
            {
                "file": name,
                "seed": s,
                "source": motion.source,
                "fps": motion.fps,
                "frames": motion.num_frames,
                "height_m": meta["height_m"],
                "subject": meta["subject"],
                "segments": meta["segments"],
                "props": meta["props"],
                "foot_slide": foot_slide(motion),
            }
        )
        typer.echo(f"{out / name}: {motion.num_frames} frames, height {meta['height_m']:.2f} m")
    manifest = {
        "generator": "egopose.motion.procedural",
        "seed": seed,
        "count": count,
        "duration_s": duration_s,
        "fps": fps,
        "actions": pool or list(ACTIONS),
        "units": "BVH in centimetres, ZYX Euler channels, +y up, body faces +z",
        "files": entries,
    }
    write_json_atomic(out / "manifest.json", manifest)
    typer.echo(f"{out / 'manifest.json'}: {count} file(s)")
