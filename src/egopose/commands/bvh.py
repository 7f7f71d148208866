"""``egopose bvh``: look at mocap files (BVH, ASF/AMC) through the rig mapping.

``egopose bvh inspect FILE [--json] [--rig NAME | --mapping FILE] [--fps F] [--asf ASF]`` prints
the joint tree, frame rate, frames, duration, the subject's estimated standing height, the rig
and the keypoint → joint mapping it uses, with the keypoints the rig has no joint for and how
they were derived (``derived_keypoints``; docs/skeleton.md). ``FILE`` is a BVH file, an AMC file
(on ``--asf``, else the single ``.asf`` beside it) or an ASF file alone (its rest pose: no
frames, the height and mapping of its skeleton). Problems exit with one line in the style of
:mod:`egopose.commands.errors`: a malformed file as ``error: file:line: message``, an
unmappable rig with the keypoints it could not map.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from egopose.commands.errors import BadArgument, BadData

bvh_app = typer.Typer(
    name="bvh",
    help="Inspect motion capture files (BVH, ASF/AMC) and their rig mapping.",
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
    file: Path = typer.Argument(..., help="A BVH, AMC or ASF file.", exists=False),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
    rig: str | None = typer.Option(
        None, "--rig", help="A built-in rig: cmu, bandai, daz, mixamo, acclaim."
    ),
    mapping: Path | None = typer.Option(None, "--mapping", help="A rig mapping JSON file."),
    fps: float | None = typer.Option(
        None, "--fps", help="Resample to this rate (default: the file's rate)."
    ),
    asf: Path | None = typer.Option(
        None, "--asf", help="An AMC file's skeleton (default: the single .asf beside it)."
    ),
) -> None:
    """Show a mocap file's joint tree, timing, standing height and keypoint mapping."""
    from egopose.skeleton.mocap_errors import MocapFileError
    from egopose.skeleton.rig_mapping import RigMapping, RigMappingError

    if rig is not None and mapping is not None:
        raise BadArgument("give either --rig or --mapping, not both")
    if fps is not None and not fps > 0:
        raise BadArgument(f"--fps must be positive, got {fps}")
    if not file.is_file():
        raise BadArgument(f"{file}: no such file")
    if asf is not None and (file.suffix.lower() != ".amc" or not asf.is_file()):
        raise BadArgument(f"--asf {asf}: give an existing .asf with an .amc FILE")
    try:
        chosen: RigMapping | str | None = RigMapping.from_json(mapping) if mapping else rig
        info, poses = _load(file, fps, chosen, asf)
    except MocapFileError as exc:
        raise BadData(str(exc), hint="docs/skeleton.md describes what the reader accepts") from exc
    except RigMappingError as exc:
        raise BadData(str(exc), file=file, hint="pass --rig NAME or --mapping FILE") from exc
    except OSError as exc:
        raise BadData(exc.strerror or str(exc), file=file) from exc
    meta = poses.meta
    report = {
        "file": str(file),
        **info,
        "fps": poses.fps if info["frames_in_file"] else None,
        "frames": poses.num_frames if info["frames_in_file"] else 0,
        "duration_s": poses.num_frames / poses.fps if info["frames_in_file"] else 0.0,
        "dropped_leading_frames": meta.get("dropped_leading_frames", 0),
        "units_to_m": meta.get("units_to_m"),
        "original_height_m": meta["original_height_m"],
        "height_scale": meta["height_scale"],
        "floor_offset_m": meta["floor_offset_m"],
        "rig": meta["rig"],
        "keypoints": meta["keypoint_joints"],
        "derived_keypoints": meta["derived_keypoints"],
        "head_joint": meta["head_joint"],
        "head_forward_local": list(meta["head_forward_local"]),
        "head_up_local": list(meta["head_up_local"]),
        "head_axes_estimated": meta["head_axes_estimated"],
        "head_top_source": meta["head_top_source"],
        "units_reason": meta.get("units_reason", ""),
        "warnings": list(meta.get("warnings", [])),
    }
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    lines = [f"{file}"]
    if report["skeleton"]:
        lines.append(f"  skeleton: {report['skeleton']}")
    lines.append(f"  joints: {report['num_joints']}")
    lines += [f"    {'  ' * j['depth']}{j['name']}" for j in report["joints"]]
    if report["frames_in_file"]:
        lines.append(
            f"  frames: {report['frames_in_file']} at {report['source_fps']:g} fps in the file"
            + (f" ({report['fps_reason']})" if report["fps_reason"] else "")
            + f"; {report['frames']} at {report['fps']:g} fps after dropping "
            f"{report['dropped_leading_frames']} leading frame(s)"
        )
        lines.append(f"  duration: {report['duration_s']:.2f} s")
    else:
        lines.append("  frames: none (a skeleton file: the height and mapping of its rest pose)")
    lines += [
        f"  units: {report['units_to_m']:.6g} m per file unit ({report['units_reason']})",
        f"  original standing height: {report['original_height_m']:.3f} m "
        f"(scale {report['height_scale']:.4f} to 1.70 m; head top by {report['head_top_source']})",
        f"  rig: {report['rig']}",
        f"  head joint: {report['head_joint']}, forward (local) "
        f"{tuple(round(v, 3) for v in report['head_forward_local'])}, up (local) "
        f"{tuple(round(v, 3) for v in report['head_up_local'])}"
        + (" (estimated from the motion)" if report["head_axes_estimated"] else ""),
        "  keypoints:",
    ]
    derived = report["derived_keypoints"]
    lines += [
        f"    {k:15} {v}" + (f" (derived: {derived[k]['how']})" if k in derived else "")
        for k, v in report["keypoints"].items()
    ]
    lines += [f"  warning: {w}" for w in report["warnings"]]
    typer.echo("\n".join(lines))


def _load(file: Path, fps: float | None, rig: Any, asf: Path | None) -> tuple[dict[str, Any], Any]:
    """The file's own facts for the report and its body poses (an ASF: its rest pose)."""
    import numpy as np

    from egopose.motion.bvh_loading import is_amc, load_body_poses
    from egopose.skeleton.amc_reader import read_amc_info, resolve_asf
    from egopose.skeleton.asf_reader import read_asf
    from egopose.skeleton.body import body_poses
    from egopose.skeleton.bvh_header import read_bvh_header
    from egopose.skeleton.rig_detection import resolve_rig
    from egopose.skeleton.types import Motion

    def facts(names: Any, parents: Any, fps_: float, frames: int, **more: Any) -> dict[str, Any]:
        out = {"num_joints": len(names), "joints": _tree(names, parents), "source_fps": fps_}
        return {**out, "frames_in_file": frames, "skeleton": "", "fps_reason": "", **more}

    if file.suffix.lower() == ".asf":
        skel = read_asf(file)
        sk = skel.skeleton()
        J = sk.num_joints
        why = f"ASF :units length {skel.length_unit:g} (1/{skel.length_unit:g} inch)"
        units = {"units_to_m": skel.units_to_m, "units_reason": why}
        eye = np.tile(np.eye(3), (1, J, 1, 1))
        rest = Motion(sk, eye, sk.offsets_m[None].copy(), 1.0, str(file), units)
        return facts(sk.names, sk.parents, 0.0, 0), body_poses(rest, resolve_rig(sk, rig))
    if is_amc(file):
        skel = resolve_asf(file, asf)
        amc = read_amc_info(file)
        poses = load_body_poses(file, target_fps=fps, rig=rig, asf=skel)
        info = facts(skel.names, skel.parents, amc.fps, amc.num_frames, skeleton=skel.source)
        return {**info, "fps_reason": amc.fps_reason}, poses
    header = read_bvh_header(file)
    poses = load_body_poses(file, target_fps=fps, rig=rig)
    return facts(header.names, header.parents, header.fps, header.num_frames), poses
