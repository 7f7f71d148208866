"""``egopose show ...``: features as pictures for a person to look at.

``egopose show mhi --source FILE.bvh|FILE.amc|procedural [--seed S] --out PNG`` loads a motion,
attaches the virtual head camera (:func:`egopose.camera.rig.head_camera`), computes the motion
history image over the whole sequence (so the first column of the window has its true motion)
and draws one window of it above skeleton snapshots of the same window
(:func:`egopose.viz.mhi_figure`).

``egopose show mask IMAGE_OR_VIDEO --camera CAM.json --run RUN --out PNG [--frame-index N]
[--save-mask MASK.png] [--camera-tilt-deg PITCH]`` remaps a user's frame into the run's training
camera as ``egopose infer`` does and draws the shape net's mask over it, beside the frame
(:func:`egopose.runtime.frame_mask.frame_mask`, :func:`egopose.viz.mask_view.mask_view_figure`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import numpy as np
import typer

from egopose.commands.errors import BadArgument, BadData
from egopose.commands.options import CameraTiltDeg, Data
from egopose.commands.outputs import check_output_dir, check_output_file
from egopose.commands.run_arg import RUN_HELP, run_folder
from egopose.skeleton.types import BodyPoses

if TYPE_CHECKING:
    from egopose.data import SyntheticDataset

__all__ = ["register", "show_app"]

show_app = typer.Typer(
    help="Draw features (the motion history image, ...) as pictures.", no_args_is_help=True
)

Subset = Annotated[
    Literal["train", "test", "all"],
    typer.Option("--subset", help="The part drawn from: a side of the split, or every sequence."),
]


def register(app: typer.Typer) -> None:
    app.add_typer(show_app, name="show")


def _load_body(source: str, seed: int, fps: float, duration_s: float) -> BodyPoses:
    """A BVH or AMC file via the rig loader, or ``procedural`` (seeded by ``seed``) via the
    generator."""
    if source == "procedural":
        from egopose.motion import generate_sequence

        result = generate_sequence(seed, duration_s, fps)
        if isinstance(result, BodyPoses):
            return result
        from egopose.skeleton.body import body_poses

        return body_poses(result)
    path = Path(source)
    if not path.is_file():
        raise BadArgument(f"--source {path}: no such file (want a BVH or AMC file, or procedural)")
    from egopose.motion.bvh_loading import load_body_poses

    return load_body_poses(path, target_fps=fps)


@show_app.command("mhi")
def show_mhi(
    source: str = typer.Option(
        "procedural",
        "--source",
        help="A BVH or AMC file (on the .asf beside it), or procedural (the generator, --seed).",
    ),
    seed: int = typer.Option(0, "--seed", help="Seed of the procedural motion."),
    out: Path = typer.Option(..., "--out", help="PNG to write (atomically)."),
    start_s: float = typer.Option(0.0, "--start-s", min=0.0, help="Window start (s)."),
    window_s: float = typer.Option(
        4.0,
        "--window-s",
        min=0.05,
        help="Window length (s). The network sees 1 s; a longer span is easier to read.",
    ),
    fps: float = typer.Option(30.0, "--fps", min=1.0, help="Frame rate to resample to."),
    snapshots: int = typer.Option(8, "--snapshots", min=0, max=16, help="Skeleton snapshots."),
    linear: bool = typer.Option(False, "--linear", help="Linear colour scale (default: symlog)."),
    no_height: bool = typer.Option(False, "--no-height", help="The NoHeight variant (row 12 = 0)."),
) -> None:
    """Draw the motion history image of a window above skeleton snapshots (paper Fig. 3)."""
    check_output_file(out)
    from egopose.camera.rig import head_camera
    from egopose.features import motion_history_image
    from egopose.viz import mhi_window_figure, save_figure

    body = _load_body(source, seed, fps, start_s + window_s)
    traj = head_camera(body)
    columns = motion_history_image(
        traj.Ts_world_cam, body.height_m, traj.standing_cam_height_m, include_height=not no_height
    )
    N = body.num_frames
    start = int(round(start_s * body.fps))
    if start >= N:
        raise BadArgument(f"--start-s {start_s} is past the end of {source} ({N / body.fps:.2f} s)")
    stop = min(N, start + max(1, int(round(window_s * body.fps))))
    name = f"procedural (seed {seed})" if source == "procedural" else Path(source).name
    title = (
        f"Motion history image: {name}, {start / body.fps:.2f}–{(stop - 1) / body.fps:.2f} s "
        f"at {body.fps:g} fps "
        f"(camera standing height {traj.standing_cam_height_m:.3f} m)"
    )
    fig = mhi_window_figure(
        body, traj, columns, start, stop, snapshots=snapshots, title=title, symlog=not linear
    )
    written = save_figure(fig, out)
    n_snaps = len(np.unique(np.linspace(start, stop - 1, snapshots).round()))
    typer.echo(f"wrote {written} ({stop - start} frames, {n_snaps} snapshots)")


@show_app.command("sample")
def show_sample(
    dataset: Data,
    frame_index: int = typer.Option(0, "--frame-index", help="Frame index within the subset."),
    out: Path = typer.Option(..., "--out", help="PNG to write (atomically)."),
    subset: Subset = "all",
    mhi_window: int = typer.Option(
        30, "--mhi-window", min=1, help="Motion history window (frames)."
    ),
) -> None:
    """Draw one synthetic frame: composite + mask, motion history window, 3D skeleton (Fig. 1)."""
    check_output_file(out)
    from egopose.viz import save_figure
    from egopose.viz.sample import dataset_sample_figure

    ds = _open_dataset(dataset, subset, window=mhi_window)
    if not -len(ds) <= frame_index < len(ds):
        raise BadArgument(
            f"--frame-index {frame_index} is out of range for {len(ds)} frames ({subset})"
        )
    fig = dataset_sample_figure(ds, frame_index)
    written = save_figure(fig, out)
    typer.echo(f"wrote {written}")


def _open_dataset(
    roots: list[Path],
    subset: str,
    *,
    fields: Sequence[str] | None = None,
    window: int | None = None,
) -> SyntheticDataset:
    from egopose.data import DatasetError, SyntheticDataset

    try:
        return SyntheticDataset(
            roots if len(roots) > 1 else roots[0], subset, fields=fields, window=window
        )
    except (DatasetError, ValueError) as exc:
        raise BadData(str(exc), hint="give --data a folder written by 'egopose synth'") from exc


@show_app.command("stats")
def show_stats(
    dataset: Data,
    out: Path | None = typer.Option(
        None, "--out", help="Folder for stats.json and stats.png (default: the dataset folder)."
    ),
    subset: Subset = "all",
) -> None:
    """Frames, sequences, keypoint and part visibility, and the g distribution (PNG + JSON)."""
    if out is not None:
        check_output_dir(out)
    from egopose.atomic import write_json_atomic
    from egopose.data import dataset_statistics
    from egopose.viz import save_figure
    from egopose.viz.sample import G_SEATED_MAX, G_STANDING_MIN, stats_figure

    ds = _open_dataset(dataset, subset, fields=("mask", "labels"))
    stats = dataset_statistics(ds, g_standing_min=G_STANDING_MIN, g_lowered_max=G_SEATED_MAX)
    folder = dataset[0] if out is None else out
    write_json_atomic(folder / "stats.json", stats)
    png = save_figure(stats_figure(stats), folder / "stats.png")
    typer.echo(
        f"{stats['frames']} frames, {stats['sequences']} sequences; any body part visible in "
        f"{stats['any_part_visible']:.3f} of frames, any keypoint in "
        f"{stats['any_keypoint_visible']:.3f}; "
        f"standing {stats['g_standing_fraction']:.3f}, lowered {stats['g_lowered_fraction']:.3f}"
    )
    typer.echo(f"wrote {folder / 'stats.json'} and {png}")


@show_app.command("mask")
def show_mask(
    source: Path = typer.Argument(
        ..., metavar="IMAGE_OR_VIDEO", help="An image file (.png, .jpg, ...) or a video."
    ),
    camera: Path = typer.Option(
        ..., "--camera", help="Camera JSON: lens, optional R_train_cam (docs/camera.md)."
    ),
    run: str = typer.Option(
        "pretrained",
        "--run",
        help="The model: " + RUN_HELP + " (a shape run, or a run that records its shape run).",
    ),
    out: Path = typer.Option(..., "--out", help="PNG to write (atomically)."),
    frame_index: int = typer.Option(
        0, "--frame-index", help="Which frame of a video (0-based; an image has only 0)."
    ),
    save_mask: Path | None = typer.Option(
        None,
        "--save-mask",
        help="Also write the mask as a PNG (0/255) in the training camera's pixels, at the "
        "shape net's image size (config.json: model.image_size).",
    ),
    camera_tilt_deg: CameraTiltDeg = None,
) -> None:
    """Draw what the shape net sees of the wearer in your own frame (remapped as infer does)."""
    check_output_file(out)
    if save_mask is not None:
        check_output_file(save_mask, option="--save-mask")
    if not source.is_file():
        raise BadArgument(f"IMAGE_OR_VIDEO {source}: no such file")
    run_dir = run_folder(run)
    from egopose.commands.user_camera import read_user_camera
    from egopose.device import read_frame
    from egopose.device.mount import tilt_deg
    from egopose.device.video import IMAGE_SUFFIXES
    from egopose.runs import load_run_shape_net
    from egopose.runtime.frame_mask import frame_mask
    from egopose.viz import save_figure
    from egopose.viz.io import save_png
    from egopose.viz.mask_view import mask_view_figure

    cam = read_user_camera(camera, camera_tilt_deg)
    frame = read_frame(source, frame_index)
    shape = load_run_shape_net(run_dir)  # a run's errors name its files
    try:
        got = frame_mask(frame, cam.lens, shape, R_train_cam=cam.R_train_cam)
    except ValueError as exc:
        raise BadData(f"{exc} ({source.name})", file=camera) from exc
    target = got.remap.target
    n = int(got.mask.shape[0])
    tilt = tilt_deg(got.remap.R_train_cam)
    where = "" if source.suffix.lower() in IMAGE_SUFFIXES else f", frame {frame_index}"
    fig = mask_view_figure(
        got.frame,
        got.remapped,
        got.mask,
        circle=(target.cx, target.cy, target.fx * target.theta_d_max),
        left_title=f"{source.name}{where} ({cam.lens.width}x{cam.lens.height})",
        right_title=f"training camera {target.width}x{target.height}"
        + (f", tilt {tilt:.1f} deg" if tilt > 1e-9 else "")
        + f": predicted mask ({n}x{n})",
        title=f"What the shape net sees ({got.shape_run.name}); lens coverage "
        f"{got.remap.coverage:.3f}",
    )
    written = [save_figure(fig, out)]
    if save_mask is not None:
        written.append(save_png(np.where(got.mask, 255, 0).astype(np.uint8), save_mask))
    typer.echo(
        f"mask: {int(got.mask.sum())} of {n * n} pixels ({got.mask.mean():.3f}); "
        f"remap coverage {got.remap.coverage:.3f}"
    )
    typer.echo("wrote " + ", ".join(str(p) for p in written))
