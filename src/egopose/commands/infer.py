"""``egopose infer``: poses from a fisheye video and its camera trajectory; ``egopose
render-video``: a self-rendered video bundle to try it on (docs/runtime.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from egopose.commands.options import TimestampRegex, TimestampUnit, UpAxis

__all__ = ["infer", "register", "render_video"]


def register(app: typer.Typer) -> None:
    app.command("infer")(infer)
    app.command("render-video")(render_video)


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=1)


def infer(
    video: Path = typer.Option(..., "--video", help="The fisheye video (any FFmpeg format)."),
    trajectory: Path = typer.Option(..., "--trajectory", help="Camera trajectory file."),
    camera: Path = typer.Option(..., "--camera", help="Camera intrinsics JSON (docs/runtime.md)."),
    run: Path = typer.Option(..., "--run", help="Trained stage-2 (or stage-1) run folder."),
    out: Path = typer.Option(..., "--out", help="Output folder."),
    format: str = typer.Option("tum", "--format", help="tum, aria, colmap or euroc."),
    calibration: Path | None = typer.Option(
        None, "--calibration", help="egopose calibrate output (needed unless metric and +y up)."
    ),
    time_offset: float = typer.Option(
        0.0, "--time-offset", help="Trajectory time (s) of video time 0."
    ),
    metric: bool = typer.Option(
        False, "--metric/--not-metric", help="tum: the positions are metres (VIO, RGB-D)."
    ),
    up_axis: UpAxis = None,
    timestamp_unit: TimestampUnit = None,
    timestamp_regex: TimestampRegex = None,
    traj_fps: float | None = typer.Option(
        None, "--trajectory-fps", help="colmap: times from the image order at this rate."
    ),
    device_cam: Path | None = typer.Option(
        None, "--device-cam", help="JSON 4x4 T_device_cam: the camera in the trajectory's frame."
    ),
    backend: str = typer.Option("torch", "--backend", help="torch or onnx."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    max_frames: int | None = typer.Option(None, "--max-frames", help="Stop after N frames."),
    overlay: bool = typer.Option(True, "--overlay/--no-overlay", help="Write overlay.mp4."),
    rerun: Path | None = typer.Option(
        None, "--rerun", help="Also write a Rerun recording (.rrd; needs egopose[viz])."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Estimate the wearer's body and head pose in every frame of a fisheye video."""
    import json

    import numpy as np

    from egopose.commands.calibrate import reader_kwargs
    from egopose.runtime import FORMATS, TrajectoryError, read_trajectory
    from egopose.runtime.calibration import Calibration
    from egopose.runtime.infer import InferConfig, InferError, infer_video
    from egopose.runtime.video import CameraFileError, VideoError, read_camera_json
    from egopose.training.checkpoint import CheckpointError

    if format not in FORMATS:
        _fail(f"--format must be one of {', '.join(FORMATS)}, got {format!r}")
    if backend not in ("torch", "onnx"):
        _fail(f"--backend must be torch or onnx, got {backend!r}")
    if max_frames is not None and max_frames < 1:
        _fail(f"--max-frames must be >= 1, got {max_frames}")
    for path, opt in ((video, "--video"), (trajectory, "--trajectory"), (camera, "--camera")):
        if not path.is_file():
            _fail(f"{opt} {path}: no such file")
    if not run.is_dir():
        _fail(f"--run {run}: not a run folder")
    kwargs = reader_kwargs(format, up_axis, timestamp_unit, timestamp_regex, traj_fps)
    if metric:
        if format != "tum":
            _fail("--metric applies to tum (aria and euroc are metric; colmap is not)")
        kwargs["metric"] = True
    try:
        if device_cam is not None:
            T = np.asarray(json.loads(device_cam.read_text(encoding="utf-8")), dtype=np.float64)
            if T.shape != (4, 4):
                _fail(f"--device-cam {device_cam}: want a 4x4 matrix, got shape {T.shape}")
            kwargs["T_device_cam"] = T
        cam = read_camera_json(camera)
        traj = read_trajectory(trajectory, format, **kwargs)
        cal = None
        if calibration is not None:
            try:
                cal = Calibration.from_json(calibration.read_text(encoding="utf-8"))
            except (KeyError, TypeError, ValueError) as exc:
                _fail(f"--calibration {calibration}: not an egopose calibrate file ({exc})")
        summary = infer_video(
            video,
            traj,
            cam,
            run,
            out,
            calibration=cal,
            config=InferConfig(
                time_offset_s=time_offset,
                backend=backend,
                device=device,
                max_frames=max_frames,
                overlay=overlay,
                rerun_path=None if rerun is None else str(rerun),
            ),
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
        _fail(str(exc))
        return
    counts = ", ".join(f"{k} {v}" for k, v in summary["status_counts"].items() if v)
    lat = summary["latency_ms"]
    typer.echo(
        f"{summary['ticks']} frames at {summary['fps']:g} fps ({counts}); "
        f"median {lat['median']:.1f} ms/frame ({backend}, {device}); remap coverage "
        f"{summary['remap']['coverage']:.3f}"
    )
    typer.echo(f"wrote {out}: " + ", ".join(summary["outputs"]))


def render_video(
    out: Path = typer.Option(..., "--out", help="Output folder."),
    source: str = typer.Option("procedural", "--source", help="procedural or a BVH file."),
    seed: int = typer.Option(2026, "--seed", help="Seed of the synthetic engine."),
    index: int = typer.Option(0, "--index", help="Which procedural sequence."),
    frames: int = typer.Option(300, "--frames", help="At most N frames."),
    size: int = typer.Option(384, "--size", help="Video size in pixels (square)."),
    fov: float = typer.Option(200.0, "--fov", help="Lens field of view (deg, equidistant)."),
    time_offset: float = typer.Option(1000.0, "--time-offset", help="Trajectory time of frame 0."),
    name: str = typer.Option("video.mkv", "--name", help="video.mkv (lossless), .mp4 or .avi."),
) -> None:
    """Render a fisheye video of the wearer with its camera JSON, TUM trajectory and truth."""
    from egopose.synthesis.video import render_self_video

    try:
        v = render_self_video(
            out,
            source=source,
            seed=seed,
            index=index,
            max_frames=frames,
            image_size=size,
            fov_deg=fov,
            time_offset_s=time_offset,
            video_name=name,
        )
    except (FileNotFoundError, ValueError) as exc:
        _fail(str(exc))
        return
    typer.echo(
        f"wrote {v.frames} frames: {v.video}, {v.camera}, {v.trajectory}, {v.ground_truth}\n"
        f"try: egopose infer --video {v.video} --trajectory {v.trajectory} --metric --up-axis y "
        f"--camera {v.camera} --time-offset {v.time_offset_s:g} --run RUN --out OUT"
    )
