"""``egopose infer``: poses from a fisheye video and its camera trajectory; ``egopose
render-video``: a self-rendered video bundle to try it on (docs/runtime.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.errors import BadArgument, BadData, config_arguments
from egopose.commands.options import (
    Backend,
    CameraTiltDeg,
    Device,
    TimestampRegex,
    TimestampUnit,
    TrajectoryFps,
    UpAxis,
)
from egopose.commands.outputs import check_output_dir
from egopose.commands.run_arg import RUN_HELP, run_folder
from egopose.device.readers import TrajectoryFormat

__all__ = ["infer", "register", "render_video"]


def register(app: typer.Typer) -> None:
    app.command("infer")(infer)
    app.command("render-video")(render_video)


def infer(
    video: Path = typer.Option(..., "--video", help="The fisheye video (any FFmpeg format)."),
    trajectory: Path = typer.Option(..., "--trajectory", help="Camera trajectory file."),
    camera: Path = typer.Option(
        ..., "--camera", help="Camera JSON: lens, optional R_train_cam (docs/camera.md)."
    ),
    camera_tilt_deg: CameraTiltDeg = None,
    run: str = typer.Option(
        "pretrained", "--run", help="The model: " + RUN_HELP + " (stage 2 or stage 1)."
    ),
    out: Path = typer.Option(..., "--out", help="Output folder."),
    format: TrajectoryFormat = typer.Option("tum", "--format", help="The trajectory's format."),
    calibration: Path | None = typer.Option(
        None, "--calibration", help="egopose calibrate output (needed unless metric and +y up)."
    ),
    time_offset_s: float = typer.Option(
        0.0, "--time-offset-s", help="Trajectory time (s) of video time 0."
    ),
    metric: bool = typer.Option(
        False, "--metric/--not-metric", help="tum: the positions are metres (VIO, RGB-D)."
    ),
    up_axis: UpAxis = None,
    timestamp_unit: TimestampUnit = None,
    timestamp_regex: TimestampRegex = None,
    trajectory_fps: TrajectoryFps = None,
    device_cam: Path | None = typer.Option(
        None, "--device-cam", help="JSON 4x4 T_device_cam: the camera in the trajectory's frame."
    ),
    backend: Backend = typer.Option(
        "onnx", "--backend", help="Where the networks run (onnx: exported once, then cached)."
    ),
    device: Device = typer.Option("cpu", "--device", help="Torch device."),
    max_frames: int | None = typer.Option(None, "--max-frames", help="Stop after N frames."),
    max_trajectory_gap_s: float | None = typer.Option(
        None,
        "--max-trajectory-gap-s",
        help="Trajectory samples further apart are a hole, not interpolated (default: the "
        "motion window, 1 s).",
    ),
    overlay: bool = typer.Option(True, "--overlay/--no-overlay", help="Write overlay.mp4."),
    smooth: bool = typer.Option(
        True,
        "--smooth/--no-smooth",
        help="Smooth the estimates (One-Euro filter, one frame of lookahead).",
    ),
    smooth_latency_frames: int = typer.Option(
        1,
        "--smooth-latency-frames",
        min=0,
        max=1,
        help="1: the smoother's centred step (each pose final one frame later); 0: the One-Euro "
        "filter alone, no latency.",
    ),
    rerun: Path | None = typer.Option(
        None, "--rerun", help="Also write a Rerun recording (.rrd; needs egopose[viz])."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Estimate the wearer's body and head pose in every frame of a fisheye video."""
    check_output_dir(out)
    import json

    import numpy as np

    from egopose.commands.calibrate import reader_kwargs
    from egopose.commands.user_camera import read_user_camera
    from egopose.device import (
        Calibration,
        CameraFileError,
        TrajectoryError,
        VideoError,
        read_trajectory,
    )
    from egopose.runs import CheckpointError
    from egopose.runtime.infer import InferConfig, InferError, infer_video
    from egopose.runtime.smoothing import SmoothingConfig

    with config_arguments():
        config = InferConfig(
            time_offset_s=time_offset_s,
            backend=backend,
            device=device,
            max_frames=max_frames,
            max_trajectory_gap_s=max_trajectory_gap_s,
            overlay=overlay,
            rerun_path=None if rerun is None else str(rerun),
            smoothing=SmoothingConfig(latency_frames=smooth_latency_frames) if smooth else None,
        )
    for path, opt in ((video, "--video"), (trajectory, "--trajectory")):
        if not path.is_file():
            raise BadArgument(f"{opt} {path}: no such file")
    run_dir = run_folder(run)
    kwargs = reader_kwargs(format, up_axis, timestamp_unit, timestamp_regex, trajectory_fps)
    if metric:
        if format != "tum":
            raise BadArgument("--metric applies to tum (aria and euroc are metric; colmap is not)")
        kwargs["metric"] = True
    try:
        cam = read_user_camera(camera, camera_tilt_deg)
        if device_cam is not None:
            T = np.asarray(json.loads(device_cam.read_text(encoding="utf-8")), dtype=np.float64)
            if T.shape != (4, 4):
                raise BadData(f"want a 4x4 matrix T_device_cam, got shape {T.shape}",
                              file=device_cam)  # fmt: skip
            kwargs["T_device_cam"] = T
        traj = read_trajectory(trajectory, format, **kwargs)
        cal = None
        if calibration is not None:
            try:
                cal = Calibration.from_json(calibration.read_text(encoding="utf-8"))
            except (KeyError, TypeError, ValueError) as exc:
                raise BadData(
                    f"not an egopose calibrate file ({exc})",
                    file=calibration,
                    hint="write it with 'egopose calibrate --out'",
                ) from exc
        summary = infer_video(
            video,
            traj,
            cam.lens,
            run_dir,
            out,
            calibration=cal,
            R_train_cam=cam.R_train_cam,
            config=config,
            progress=progress,
        )
    except (
        CameraFileError,
        CheckpointError,
        InferError,
        TrajectoryError,
        VideoError,
        ValueError,
        RuntimeError,
    ) as exc:
        raise BadData(str(exc)) from exc
    counts = ", ".join(f"{k} {v}" for k, v in summary["status_counts"].items() if v)
    lat = summary["latency_ms"]
    sm = summary["stream_config"]["smoothing"]
    smoothing = (
        "off"
        if sm is None
        else "on (One-Euro " + ", ".join(f"{k}={v:g}" for k, v in sm.items()) + ")"
    )
    att = summary["attitude"]
    attitude = f"from {att['gravity_from']}" if att["used"] else f"off ({att['why']})"
    typer.echo(
        f"{summary['ticks']} frames at {summary['fps']:g} fps ({counts}); "
        f"median {lat['median']:.1f} ms/frame ({backend}, {device}); "
        f"{summary['frames_per_s']:g} frames/s of wall time (decode to overlay; set-up "
        f"{summary['wall_s']['setup']:.1f} s); remap coverage "
        f"{summary['remap']['coverage']:.3f}; smoothing {smoothing}; attitude {attitude}"
    )
    for line in summary["warnings"]:
        typer.echo(f"warning: {line}", err=True)
    typer.echo(f"wrote {out}: " + ", ".join(summary["outputs"]))


def render_video(
    out: Path = typer.Option(..., "--out", help="Output folder."),
    source: str = typer.Option(
        "procedural", "--source", help="procedural, or a BVH or AMC file (on the .asf beside it)."
    ),
    seed: int = typer.Option(2026, "--seed", help="Seed of the synthetic engine."),
    sequence_index: int = typer.Option(
        0, "--sequence-index", help="Which procedural sequence (the k-th of procedural:N)."
    ),
    max_frames: int = typer.Option(300, "--max-frames", help="At most N frames."),
    image_size: int = typer.Option(384, "--image-size", help="Video size in pixels (square)."),
    fov_deg: float = typer.Option(200.0, "--fov-deg", help="Lens field of view (equidistant)."),
    time_offset_s: float = typer.Option(
        1000.0, "--time-offset-s", help="Trajectory time (s) of frame 0."
    ),
    name: str = typer.Option("video.mkv", "--name", help="video.mkv (lossless), .mp4 or .avi."),
) -> None:
    """Render a fisheye video of the wearer with its camera JSON, TUM trajectory and truth."""
    check_output_dir(out)
    from egopose.synthesis.video import render_self_video

    try:
        v = render_self_video(
            out,
            source=source,
            seed=seed,
            index=sequence_index,
            max_frames=max_frames,
            image_size=image_size,
            fov_deg=fov_deg,
            time_offset_s=time_offset_s,
            video_name=name,
        )
    except FileNotFoundError as exc:
        raise BadArgument(f"--source {exc}") from exc
    except ValueError as exc:
        raise BadData(str(exc)) from exc
    typer.echo(
        f"wrote {v.frames} frames: {v.video}, {v.camera}, {v.trajectory}, {v.ground_truth}\n"
        f"try: egopose infer --video {v.video} --trajectory {v.trajectory} --metric --up-axis y "
        f"--camera {v.camera} --time-offset-s {v.time_offset_s:g} --out OUT"
    )
