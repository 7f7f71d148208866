"""``egopose calibrate``: up, scale, height and floor of a device trajectory (docs/trajectories.md).

``egopose calibrate --trajectory FILE --format tum|aria|colmap|euroc --segment START END
[--out FILE.json] [--height-m H] [--metric] [--up-method fused|camera|squat] [--up-axis z]
[--timestamp-unit s|ms|us|ns] [--timestamp-regex RE | --trajectory-fps FPS] [--floor-only]
[--camera CAM.json] [--camera-tilt-deg PITCH]`` reads the trajectory, turns a tilted camera's
into the training camera's (the camera file's ``R_train_cam`` or ``--camera-tilt-deg``, as
``egopose infer`` does: the camera's image-up is an up cue, docs/camera.md "Mounted cameras"),
calibrates it from the stand-then-squat segment ``[START, END]`` (seconds, in the trajectory's
clock) with :func:`egopose.device.calibrate_squat`, prints the result and, with
``--out``, saves it as JSON (:meth:`egopose.device.Calibration.to_json`). ``--floor-only``
(metric, gravity-aligned trajectories such as Aria MPS or EuRoC) only finds the floor from a
standing segment with :func:`egopose.device.floor_from_standing`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import typer

from egopose.commands.errors import BadArgument, BadData
from egopose.commands.options import (
    CameraTiltDeg,
    TimestampRegex,
    TimestampUnit,
    TrajectoryFps,
    UpAxis,
)
from egopose.commands.outputs import check_output_file
from egopose.device.readers import TrajectoryFormat


def register(app: typer.Typer) -> None:
    """Mount ``calibrate`` on the root CLI."""
    app.command("calibrate")(calibrate)


def calibrate(
    trajectory: Path = typer.Option(..., "--trajectory", help="Camera trajectory file."),
    format: TrajectoryFormat = typer.Option(..., "--format", help="The trajectory's format."),
    segment: tuple[float, float] = typer.Option(
        ..., "--segment", help="START END (s) of the stand-then-squat segment."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write the calibration as JSON here."),
    height_m: float | None = typer.Option(
        None, "--height-m", help="The wearer's height if known (sets the metric scale)."
    ),
    metric: bool | None = typer.Option(
        None, "--metric/--not-metric", help="Override whether the trajectory is in metres."
    ),
    up_method: Literal["fused", "camera", "squat"] = typer.Option(
        "fused", "--up-method", help="Which cue gives up (docs/trajectories.md)."
    ),
    up_axis: UpAxis = None,
    timestamp_unit: TimestampUnit = None,
    timestamp_regex: TimestampRegex = None,
    trajectory_fps: TrajectoryFps = None,
    floor_only: bool = typer.Option(
        False, "--floor-only", help="Metric +y-up trajectory: only find the floor (standing)."
    ),
    camera: Path | None = typer.Option(
        None, "--camera", help="Camera JSON whose R_train_cam (a tilted mount) to undo first."
    ),
    camera_tilt_deg: CameraTiltDeg = None,
) -> None:
    """Calibrate a trajectory from a stand-then-squat segment; print (and save) the result."""
    if out is not None:
        check_output_file(out)
    import numpy as np

    from egopose.commands.user_camera import user_mount
    from egopose.device import (
        CalibrationError,
        CameraFileError,
        TrajectoryError,
        calibrate_squat,
        floor_from_standing,
        read_trajectory,
        training_camera_trajectory,
    )

    if not trajectory.is_file():
        raise BadArgument(f"--trajectory {trajectory}: no such file")
    start_s, end_s = segment
    if not end_s > start_s:
        raise BadArgument(f"--segment END must be after START, got {start_s} {end_s}")
    kwargs = reader_kwargs(format, up_axis, timestamp_unit, timestamp_regex, trajectory_fps)
    try:
        R_train_cam = user_mount(camera, camera_tilt_deg)
        traj = training_camera_trajectory(
            read_trajectory(trajectory, format, **kwargs), R_train_cam
        )
        if floor_only:
            cal = floor_from_standing(
                traj, start_s, end_s, **({"height_m": height_m} if height_m else {})
            )
        else:
            cal = calibrate_squat(
                traj,
                start_s,
                end_s,
                height_m=height_m,
                metric=metric,
                up_method=up_method,
            )
    except CameraFileError as exc:
        raise BadData(str(exc)) from exc
    except (TrajectoryError, CalibrationError, ValueError) as exc:
        raise BadData(str(exc), hint=_hint(exc)) from exc
    fmt = np.array2string
    typer.echo(f"trajectory: {traj.source}, {traj.num_frames} frames")
    typer.echo(f"segment_s: {cal.segment_s[0]:g} .. {cal.segment_s[1]:g}")
    typer.echo(f"up_world: {fmt(cal.up_world, precision=6)}")
    typer.echo(f"scale_m_per_unit: {cal.scale:.6g}")
    typer.echo(f"height_m: {cal.height_m:.4f} ({cal.height_source})")
    typer.echo(f"height_traj: {cal.height_traj:.6g}")
    typer.echo(f"standing_cam_height_m: {cal.standing_cam_height_m:.4f}")
    typer.echo(f"floor_point_world: {fmt(cal.floor_point_world, precision=6)}")
    if out is not None:
        from egopose.atomic import atomic_open

        with atomic_open(out) as fh:
            fh.write(cal.to_json() + "\n")
        typer.echo(f"wrote {out}")


def reader_kwargs(
    format: str,
    up_axis: str | None,
    timestamp_unit: str | None,
    timestamp_regex: str | None,
    fps: float | None,
) -> dict[str, object]:
    """The trajectory reader's options from the command line (shared with ``egopose infer``);
    a wrong combination is a :class:`BadArgument` naming the option."""
    kwargs: dict[str, object] = {}
    if up_axis is not None:
        if format == "aria":
            raise BadArgument("--up-axis does not apply to aria (its world is gravity-aligned)")
        kwargs["up_axis"] = up_axis
    if timestamp_unit is not None:
        if format not in ("tum", "colmap"):
            raise BadArgument("--timestamp-unit applies to tum and colmap only")
        kwargs["timestamp_unit"] = timestamp_unit
    if format == "colmap":
        if (timestamp_regex is None) == (fps is None):
            raise BadArgument("colmap needs exactly one of --timestamp-regex and --trajectory-fps")
        kwargs["timestamp_regex"] = timestamp_regex
        kwargs["fps"] = fps
    elif timestamp_regex is not None or fps is not None:
        raise BadArgument("--timestamp-regex and --trajectory-fps apply to colmap only")
    return kwargs


def _hint(exc: Exception) -> str:
    from egopose.device import CalibrationError

    if isinstance(exc, CalibrationError):
        return "--segment must hold standing still, then a full squat; docs/trajectories.md"
    return "check --format and its options; docs/trajectories.md"
