"""From a fisheye video and a camera trajectory to ego poses (``egopose infer``, paper 4.2).

Geometry conventions: docs/conventions.md; the behaviour of each step: docs/runtime.md
("From a fisheye video to poses").

1. **World.** The trajectory is brought into our world (metres, +y up, floor at ``y = 0``) by a
   calibration (``egopose calibrate``: stand-then-squat for monocular SLAM, ``--floor-only`` for
   metric gravity-aligned VIO), whose height and standing camera height also set the motion
   history image's normalisation. Without one the trajectory must already be metric and
   gravity-aligned with the floor at ``y = 0`` (an error says so otherwise).
2. **Time.** Trajectory time = video time + ``time_offset_s``. The estimator runs at the rate the
   run was trained at (the motion history image is defined per 1/30 s): ticks every ``1/fps``
   from the first video frame inside the trajectory's span; each tick takes the video frame
   nearest to it (a one-frame look-ahead) and the trajectory pose *interpolated at the tick*
   (slerp + linear). A tick with no video frame within 0.75 of a tick period (dropped frames) is
   skipped, and the estimator's gap rule restarts its window after long gaps. Frames outside the
   trajectory's span are counted and left out; no overlap at all is an error naming both spans.
   **Faults are flagged per tick, never bridged** (docs/reliability.md, "The real-video path"):
   a tick strictly inside a *trajectory hole* (two samples more than ``max_trajectory_gap_s``
   apart; default the motion window, ``mhi_window / fps`` = 1 s) gets no pose and the status
   ``"trajectory_gap"``, and the estimator restarts its window after it (``"reset_gap"``); ticks
   the trajectory covers after the last decoded frame (a video that ends before the trajectory,
   or decodes fewer frames than its header says) get ``"video_missing"``. Each fault, a remap
   that covers less than half of the training camera's image circle, and
   frames left out are a line in the summary's ``warnings``; a remap covering nothing is an error
   (:mod:`egopose.runtime.video_faults`).
3. **Lens.** Each frame is remapped into the run's training camera (:class:`LensRemap`), through
   the camera's mounting rotation ``R_train_cam`` when it is tilted; the trajectory is turned
   into the training camera's by the same rotation (:mod:`egopose.device.mount`), so the motion
   history image, the repositioning and the outputs' ``T_world_cam`` are the training camera's.
4. **Estimate.** :class:`~egopose.runtime.streaming.StreamingEstimator` (torch or onnxruntime),
   global repositioning included.
5. **Outputs** (written atomically, in ``out_dir``): ``poses.jsonl`` (one object per tick, NaN as
   ``null``), ``poses.npz`` (the same as arrays), ``overlay.mp4`` (the remapped frame with the
   predicted mask and the projected skeleton, and a panel with the body-local skeleton),
   ``trajectory.png`` (the camera path with the world skeletons, the paper's Fig. 11),
   ``preview/`` (a few overlay frames as PNG) and ``summary.json`` (spans, counts per status,
   warnings, per-frame latency, the wall time of the set-up and of the frame loop and its frames
   per second).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from egopose.atomic import atomic_open, json_dumps, to_jsonable, write_json_atomic
from egopose.camera import CameraModel
from egopose.device import Calibration, LensRemap, Trajectory, VideoWriter, iter_video, video_info
from egopose.device.mount import training_camera_trajectory
from egopose.runtime.infer_outputs import keep_preview, pose_arrays, pose_row
from egopose.runtime.smoothing import SmoothingConfig
from egopose.runtime.stream_config import STATUSES, EgoPose, StreamConfig
from egopose.runtime.streaming import StreamingEstimator
from egopose.runtime.video_faults import coverage_warning, missing_ticks, stream_warnings

__all__ = ["InferConfig", "InferError", "infer_video", "schedule_ticks"]


class InferError(ValueError):
    """Inputs that do not fit together (no time overlap, wrong video size, unusable world)."""


@dataclass(frozen=True)
class InferConfig:
    """Settings of :func:`infer_video`.

    Attributes:
        time_offset_s: trajectory time of video time 0.
        fps: the estimator's rate (``None``: :class:`StreamConfig`'s 30 fps, the training data's).
        backend: ``"torch"`` or ``"onnx"``.
        device: ``"cpu"`` or ``"cuda"``.
        max_frames: stop after this many ticks (``None``: the whole overlap).
        overlay: write ``overlay.mp4``.
        preview_frames: overlay frames also saved as PNG (evenly spaced over the ticks).
        trajectory_every_s: spacing of the skeletons in ``trajectory.png``.
        rerun_path: also write a Rerun recording here (needs the ``viz`` extra,
            :mod:`egopose.viz.rerun_log`).
        max_trajectory_gap_s: trajectory samples further apart than this (seconds) are a hole,
            not interpolated across (module docstring, step 2); ``None``: the motion window's
            duration, ``mhi_window / fps`` (1 s for the default 30 frames at 30 fps).
        smoothing: the estimator's smoother (``StreamConfig.smoothing``: One-Euro and, by
            default, one frame of lookahead; on by default here, ``None``: the raw per-frame
            estimates).
    """

    time_offset_s: float = 0.0
    fps: float | None = None
    backend: Literal["torch", "onnx"] = "onnx"
    device: Literal["cpu", "cuda"] = "cpu"
    max_frames: int | None = None
    overlay: bool = True
    preview_frames: int = 6
    trajectory_every_s: float = 1.0
    rerun_path: str | None = None
    max_trajectory_gap_s: float | None = None
    smoothing: SmoothingConfig | None = SmoothingConfig()

    def __post_init__(self) -> None:
        if not math.isfinite(self.time_offset_s):
            raise ValueError(f"time_offset_s must be finite, got {self.time_offset_s}")
        if self.fps is not None and not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        if self.backend not in ("torch", "onnx"):
            raise ValueError(f"backend must be torch or onnx, got {self.backend!r}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"device must be cpu or cuda, got {self.device!r}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames must be >= 1, got {self.max_frames}")
        if self.preview_frames < 0:
            raise ValueError(f"preview_frames must be >= 0, got {self.preview_frames}")
        if not self.trajectory_every_s > 0:
            raise ValueError(f"trajectory_every_s must be positive, got {self.trajectory_every_s}")
        g = self.max_trajectory_gap_s
        if g is not None and not (math.isfinite(g) and g > 0):
            raise ValueError(f"max_trajectory_gap_s must be positive, got {g}")


def schedule_ticks(
    frames: Iterator[tuple[int, float, Any]],
    *,
    fps: float,
    start_s: float,
    end_s: float,
) -> Iterator[tuple[float, int, float, Any]]:
    """``(tick_s, frame_index, frame_time_s, frame)``: ticks every ``1/fps`` from the first
    frame time ``>= start_s`` up to ``min(end_s, last frame time)`` (all in the frames' clock),
    each with the nearest frame; ticks without a frame within ``0.75/fps`` are skipped (module
    docstring, step 2)."""
    period = 1.0 / fps
    tol = 0.75 * period
    prev: tuple[int, float, Any] | None = None
    tick: float | None = None
    k = 0
    for cur in frames:
        t = cur[1]
        if t < start_s - 1e-9:
            continue
        if tick is None:
            tick = t
            t0 = t
        # Emit every tick that lies before the current frame, with the nearer of prev/cur.
        while tick is not None and tick <= end_s + 1e-9 and tick < t:
            best = cur
            if prev is not None and abs(prev[1] - tick) <= abs(t - tick):
                best = prev
            if abs(best[1] - tick) <= tol:
                yield tick, best[0], best[1], best[2]
            k += 1
            tick = t0 + k * period
        prev = cur
        if tick is not None and tick > end_s + 1e-9:
            return
    # Ticks stop at the last frame's time: none is made up past the end of the video.
    if prev is not None and tick is not None and tick <= min(end_s, prev[1]) + 1e-9:
        yield tick, prev[0], prev[1], prev[2]


def _world_of(
    trajectory: Trajectory, calibration: Calibration | None
) -> tuple[Trajectory, StreamConfig]:
    if calibration is not None:
        return calibration.apply(trajectory), StreamConfig(
            height_m=float(calibration.height_m),
            standing_cam_height_m=float(calibration.standing_cam_height_m),
        )
    if not (trajectory.metric and trajectory.gravity_aligned):
        raise InferError(
            f"{trajectory.source}: the trajectory is not metric and gravity-aligned "
            f"(metric={trajectory.metric}, gravity_aligned={trajectory.gravity_aligned}); "
            "calibrate it first: egopose calibrate TRAJECTORY --segment START END --out CAL.json "
            "(stand, then squat), then pass --calibration CAL.json"
        )
    return trajectory, StreamConfig()


def attitude_note(
    used: bool, trajectory: Trajectory, calibration: Calibration | None
) -> dict[str, Any]:
    """The summary's ``attitude``: whether the run takes the head's attitude against gravity
    (:mod:`egopose.features.attitude`) and which gravity-aligned world it comes from."""
    if not used:
        return {"used": False, "why": "the run was trained without the attitude input"}
    world = (
        "the calibration's world (its up from the stand-then-squat or the floor)"
        if calibration is not None
        else f"the trajectory's own gravity-aligned world ({trajectory.source})"
    )
    return {"used": True, "gravity_from": world}


def infer_video(
    video: str | Path,
    trajectory: Trajectory,
    camera: CameraModel,
    run_dir: str | Path,
    out_dir: str | Path,
    *,
    calibration: Calibration | None = None,
    R_train_cam: np.ndarray | None = None,
    config: InferConfig = InferConfig(),
    progress: bool = True,
) -> dict[str, Any]:
    """Estimate the wearer's pose in every tick of ``video`` (module docstring).

    Args:
        video: the fisheye video file.
        trajectory: the camera trajectory (``T_world_cam`` of the video's camera).
        camera: the video camera's intrinsics (:func:`egopose.device.read_camera_json`).
        run_dir: a trained stage-2 (or stage-1) run.
        out_dir: where the outputs go (created).
        calibration: brings ``trajectory`` into our world (module docstring, step 1).
        R_train_cam: ``(3, 3)`` the camera's orientation in the training camera's frame (module
            docstring, step 3; ``None``: it looks where the training camera looks).
        config: the settings.
        progress: show a progress bar.

    Returns:
        The summary (also written as ``summary.json``).

    Raises:
        InferError: the video does not match ``camera``, the trajectory is not usable as a
            world, or video and trajectory do not overlap in time.
    """
    from tqdm import tqdm

    from egopose.viz.infer import overlay_frame, skeleton_uv, trajectory_figure
    from egopose.viz.io import save_figure

    t_setup = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    info = video_info(video)
    if (info["width"], info["height"]) != (camera.width, camera.height):
        raise InferError(
            f"{video} is {info['width']}x{info['height']} but the camera calibration is "
            f"{camera.width}x{camera.height}"
        )
    world, stream_cfg = _world_of(trajectory, calibration)
    stream_cfg = replace(stream_cfg, smoothing=config.smoothing)
    if config.fps is not None:
        stream_cfg = replace(stream_cfg, fps=float(config.fps))
    fps = stream_cfg.fps
    est = StreamingEstimator.from_run(
        run_dir, config.backend, device=config.device, config=stream_cfg
    )
    remap = LensRemap.between(camera, est.camera, R_train_cam)
    world = training_camera_trajectory(world, remap.R_train_cam)
    if remap.coverage <= 0.0:
        raise InferError(
            f"{video}: the camera's lens sees none of the training camera's image circle "
            "(check the camera JSON: its centre, focal length and fov_deg)"
        )
    warnings = [w for w in [coverage_warning(remap.coverage)] if w]
    max_gap_s = config.max_trajectory_gap_s or est.window / fps
    holes = world.holes(max_gap_s)
    warnings += list(trajectory.warnings)

    t_traj = world.timestamps_s
    start_v = float(t_traj[0]) - config.time_offset_s
    end_v = float(t_traj[-1]) - config.time_offset_s
    span_v = (0.0, info["frames"] / info["fps"]) if info["fps"] > 0 else (0.0, math.nan)
    total = info["frames"] if info["frames"] > 0 else None

    rows: list[dict[str, Any]] = []
    poses: list[EgoPose] = []
    ticks: list[tuple[float, int, float]] = []
    Ts_used: list[np.ndarray] = []
    decoded = [0, math.inf, -math.inf, 0]  # frames, first and last time, before the span

    def counted() -> Iterator[tuple[int, float, Any]]:
        for item in iter_video(video):
            decoded[0] += 1
            decoded[1] = min(decoded[1], item[1])
            decoded[2] = max(decoded[2], item[1])
            decoded[3] += int(item[1] < start_v - 1e-9)
            bar.update(1)
            yield item

    writer = None
    preview_dir = out / "preview"
    recording = None
    if config.rerun_path is not None:
        from egopose.viz.rerun_log import RerunRecording

        recording = RerunRecording(config.rerun_path)
    setup_s = time.perf_counter() - t_setup
    t_loop = time.perf_counter()
    try:
        with tqdm(total=total, unit="frame", desc="infer", disable=not progress) as bar:
            schedule = schedule_ticks(counted(), fps=fps, start_s=start_v, end_s=end_v)
            # The estimator may return a frame's pose one call later (its smoother's lookahead):
            # each tick waits in ``waiting`` until its pose comes out, in tick order.
            waiting: deque[tuple[float, int, float, np.ndarray, Any, float]] = deque()

            def emit(pose: EgoPose | None) -> None:
                nonlocal writer
                if pose is None:
                    return
                t, index, t_frame, T, image, latency_ms = waiting.popleft()
                if pose.timestamp_s != t:
                    raise RuntimeError(f"pose of t={pose.timestamp_s} for the tick at t={t}")
                poses.append(pose)
                rows.append(pose_row(len(rows), t, index, t_frame, pose, T, latency_ms))
                frame = None
                if config.overlay and image is not None:
                    uv, ok = skeleton_uv(pose.keypoints_world_m, T, est.camera)
                    frame = overlay_frame(
                        image,
                        mask=pose.mask,
                        uv=uv,
                        uv_valid=ok,
                        keypoints_body_m=pose.keypoints_body_m,
                        f_body=pose.f_body,
                        u_body=pose.u_body,
                        status=pose.status,
                        text=f"t={t:.2f}s frame {index}",
                    )
                    if writer is None:
                        h, w = frame.shape[:2]
                        writer = VideoWriter(out / "overlay.mp4", fps, (w, h))
                    writer.write(frame)
                    keep_preview(
                        rows, frame, preview_dir, config.preview_frames, config.max_frames,
                        total, fps, info,
                    )  # fmt: skip
                if recording is not None and image is not None:
                    if pose.status != "trajectory_gap":
                        recording.log_frame(
                            len(rows) - 1,
                            t,
                            T,
                            pose.keypoints_world_m,
                            pose.T_world_body[:3, :3] @ pose.f_body,
                            frame,
                        )

            for tick_v, index, t_frame, rgb in schedule:
                if config.max_frames is not None and len(ticks) >= config.max_frames:
                    break
                t = tick_v + config.time_offset_s
                image = remap(rgb)
                hole = bool(world.in_hole([t], max_gap_s)[0])
                if hole:
                    T = np.full((4, 4), np.nan)  # never interpolated across a hole
                else:
                    T = world.interpolate([min(max(t, t_traj[0]), t_traj[-1])]).Ts_world_cam[0]
                ticks.append((t, index, t_frame))
                Ts_used.append(T)
                pose = est.skip(t, "trajectory_gap") if hole else est.step(image, T, t)
                # (a skipped tick has no model time)
                latency_ms = math.nan if hole else 1000.0 * est.last_timings_s["total"]
                waiting.append((t, index, t_frame, T, image, latency_ms))
                emit(pose)
        if ticks and (config.max_frames is None or len(ticks) < config.max_frames):
            budget = None if config.max_frames is None else config.max_frames - len(ticks)
            last_v = ticks[-1][0] - config.time_offset_s
            for tick_v in missing_ticks(last_v, end_v, fps, budget):
                t = tick_v + config.time_offset_s
                T = np.full((4, 4), np.nan)
                ticks.append((t, -1, math.nan))
                Ts_used.append(T)
                waiting.append((t, -1, math.nan, T, None, math.nan))
                emit(est.skip(t, "video_missing"))
        emit(est.flush())
        if not ticks:
            raise InferError(
                f"{video} (frames at [{_fmt(decoded[1])}, {_fmt(decoded[2])}] s video time, "
                f"{decoded[0]} decoded) and the trajectory "
                f"[{float(t_traj[0])!r}, {float(t_traj[-1])!r}] s (= "
                f"[{start_v:.3f}, {end_v:.3f}] s video time with --time-offset "
                f"{config.time_offset_s:g}) do not overlap"
            )
        if writer is not None:
            writer.close()
            writer = None
        if recording is not None:
            recording.close()
    finally:
        if writer is not None:
            writer.abort()
    loop_s = time.perf_counter() - t_loop

    arrays = pose_arrays(poses, ticks, Ts_used)
    arrays["latency_ms"] = np.array([r["latency_ms"] for r in rows], np.float64)
    with atomic_open(out / "poses.jsonl") as fh:
        for row in rows:
            fh.write(json_dumps(row, ndigits=6) + "\n")
    with atomic_open(out / "poses.npz", "wb") as fh:
        # numpy's stub types ``allow_pickle: bool`` beside ``**kwds``; mypy checks the arrays
        # against it (the keyword is not passed: numpy < 2.1 would store it as an array).
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    fig = trajectory_figure(
        arrays["T_world_cam"][:, :3, 3],
        arrays["keypoints_world_m"],
        arrays["valid"],
        arrays["timestamps_s"],
        every_s=config.trajectory_every_s,
        title=f"Global trajectory: {Path(video).name}",
    )
    save_figure(fig, out / "trajectory.png")

    latency = arrays["latency_ms"][np.isfinite(arrays["latency_ms"])]
    counts = {s: int(np.sum(arrays["status"] == s)) for s in STATUSES}
    ends_after = bool(span_v[1] - 1.0 / max(info["fps"], 1e-9) > end_v + 1e-6)
    warnings += stream_warnings(
        counts, holes, max_gap_s, decoded, info, ends_after, config.time_offset_s
    )
    outputs = [p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()]
    summary = {
        "video": str(video),
        "video_info": info,
        "video_span_s": [span_v[0], span_v[1]],
        "decoded_frames": decoded[0],
        "trajectory": {
            "source": trajectory.source,
            "frames": trajectory.num_frames,
            "span_s": [float(t_traj[0]), float(t_traj[-1])],
            "calibrated": calibration is not None,
            "max_gap_s": max_gap_s,
            "holes_s": holes.tolist(),
        },
        "time_offset_s": config.time_offset_s,
        "fps": fps,
        "ticks": len(ticks),
        "video_frames_before_trajectory": decoded[3],
        "video_ends_after_trajectory": ends_after,
        "status_counts": counts,
        "warnings": warnings,
        "camera": camera.to_dict(),
        "training_camera": est.camera.to_dict(),
        "R_train_cam": remap.R_train_cam,
        "attitude": attitude_note(est.cfg1.has_attitude, trajectory, calibration),
        "remap": {"prescale": remap.prescale, "coverage": round(remap.coverage, 4)},
        "stream_config": asdict(stream_cfg),
        "run": str(Path(run_dir).resolve()),
        "backend": config.backend,
        "device": config.device,
        "latency_ms": {
            "median": float(np.median(latency)) if latency.size else None,
            "p99": float(np.percentile(latency, 99)) if latency.size else None,
        },
        # Wall time of the frame loop (decode, remap, estimator, overlay writing) and of the
        # set-up before it (loading the run; for onnx, its export when no folder is given).
        "wall_s": {"setup": round(setup_s, 3), "frames": round(loop_s, 3)},
        "frames_per_s": round(len(ticks) / loop_s, 2) if loop_s > 0 else None,
        "outputs": sorted({*outputs, "summary.json"}),
    }
    write_json_atomic(out / "summary.json", to_jsonable(summary, ndigits=6))
    return summary


def _fmt(x: float) -> str:
    return f"{x:.3f}" if math.isfinite(x) else "none"
