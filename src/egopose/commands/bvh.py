"""``egopose bvh``: look at BVH files through the rig mapping.

``egopose bvh inspect FILE [--json] [--rig NAME | --mapping FILE] [--fps F]`` prints the joint
tree, frame rate, frames, duration, the subject's estimated standing height, the rig and the
keypoint → joint mapping it uses (docs/skeleton.md). Problems exit with one
line in the style of :mod:`egopose.commands.errors`: a malformed file as ``error: file:line:
message``, an unmappable rig with the keypoints it could not map.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from egopose.commands.errors import BadArgument, BadData

bvh_app = typer.Typer(
    name="bvh",
    help="Inspect BVH motion files and their rig mapping.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def register(app: typer.Typer) -> None:
    """Mount the ``bvh`` group on the root CLI."""
    app.add_typer(bvh_app, name="bvh")


def _tree(names: tuple[str, ...], parents: tuple[int, ...]) -> list[dict[str, Any]]:
    depth: list[int] = []
    out = []
    for name, p in zip(names, parents, strict=True):
        depth.append(0 if p < 0 else depth[p] + 1)
        out.append({"name": name, "parent": None if p < 0 else names[p], "depth": depth[-1]})
    return out


@bvh_app.command("inspect")
def inspect(
    file: Path = typer.Argument(..., help="The BVH file.", exists=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
    rig: str | None = typer.Option(None, "--rig", help="A built-in rig: cmu, bandai, daz, mixamo."),
    mapping: Path | None = typer.Option(None, "--mapping", help="A rig mapping JSON file."),
    fps: float | None = typer.Option(
        None, "--fps", help="Resample to this rate (default: the file's rate)."
    ),
) -> None:
    """Show a BVH file's joint tree, timing, standing height and keypoint mapping."""
    from egopose.motion.bvh_loading import load_body_poses
    from egopose.skeleton.bvh_header import BVHError, read_bvh_header
    from egopose.skeleton.rig_mapping import RigMapping, RigMappingError

    if rig is not None and mapping is not None:
        raise BadArgument("give either --rig or --mapping, not both")
    if fps is not None and not fps > 0:
        raise BadArgument(f"--fps must be positive, got {fps}")
    if not file.is_file():
        raise BadArgument(f"{file}: no such file")
    try:
        chosen: RigMapping | str | None = RigMapping.from_json(mapping) if mapping else rig
        info = read_bvh_header(file)
        poses = load_body_poses(file, target_fps=fps, rig=chosen)
    except BVHError as exc:
        raise BadData(str(exc), hint="docs/skeleton.md describes what the reader accepts") from exc
    except RigMappingError as exc:
        raise BadData(str(exc), file=file, hint="pass --rig NAME or --mapping FILE") from exc
    except OSError as exc:
        raise BadData(exc.strerror or str(exc), file=file) from exc
    meta = poses.meta
    report = {
        "file": str(file),
        "num_joints": info.num_joints,
        "joints": _tree(info.names, info.parents),
        "source_fps": info.fps,
        "frames_in_file": info.num_frames,
        "fps": poses.fps,
        "frames": poses.num_frames,
        "duration_s": poses.num_frames / poses.fps,
        "dropped_leading_frames": meta.get("dropped_leading_frames", 0),
        "units_to_m": meta.get("units_to_m"),
        "original_height_m": meta["original_height_m"],
        "height_scale": meta["height_scale"],
        "floor_offset_m": meta["floor_offset_m"],
        "rig": meta["rig"],
        "keypoints": meta["keypoint_joints"],
        "head_joint": meta["head_joint"],
        "head_forward_local": list(meta["head_forward_local"]),
        "head_up_local": list(meta["head_up_local"]),
        "head_axes_estimated": meta["head_axes_estimated"],
        "head_top_source": meta["head_top_source"],
        "warnings": list(meta.get("warnings", [])),
    }
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    lines = [
        f"{file}",
        f"  joints: {info.num_joints}",
    ]
    lines += [f"    {'  ' * j['depth']}{j['name']}" for j in report["joints"]]
    lines += [
        f"  frames: {report['frames_in_file']} at {report['source_fps']:g} fps in the file; "
        f"{report['frames']} at {report['fps']:g} fps after dropping "
        f"{report['dropped_leading_frames']} leading frame(s)",
        f"  duration: {report['duration_s']:.2f} s",
        f"  original standing height: {report['original_height_m']:.3f} m "
        f"(scale {report['height_scale']:.4f} to 1.70 m; head top by {report['head_top_source']})",
        f"  rig: {report['rig']}",
        f"  head joint: {report['head_joint']}, forward (local) "
        f"{tuple(round(v, 3) for v in report['head_forward_local'])}, up (local) "
        f"{tuple(round(v, 3) for v in report['head_up_local'])}"
        + (" (estimated from the motion)" if report["head_axes_estimated"] else ""),
        "  keypoints:",
    ]
    lines += [f"    {k:15} {v}" for k, v in report["keypoints"].items()]
    lines += [f"  warning: {w}" for w in report["warnings"]]
    typer.echo("\n".join(lines))
