"""A fisheye video the project renders itself, with its trajectory and ground truth.

What a user's device gives (a fisheye video, a camera calibration, a camera trajectory), made by
the synthetic engine so that every number is known: one sequence (procedural motion, or a BVH
file) goes through :func:`egopose.synthesis.sequence.synthesize_sequence` (the wearer's body
rendered in the fisheye view, shaded, composited on backgrounds, augmented), with a lens of its
own (``image_size``, ``fov_deg``: a different lens from the 256-px 180° training camera, so
``egopose infer`` has to remap). Written to ``out_dir``:

* ``video.<ext>``: the composites (``.mkv`` FFV1 lossless by default; ``.mp4``/``.avi`` lossy);
* ``camera.json``: the lens (:meth:`FisheyeCamera.to_dict`);
* ``trajectory.txt``: TUM ``t tx ty tz qx qy qz qw`` of ``T_world_cam`` (our world: +y up,
  floor at 0, metres, the wearer normalised to 1.70 m), at ``trajectory_hz`` (slerp between the
  frames), with times ``time_offset_s + k / fps`` (a device clock that does not start at 0);
* ``ground_truth.npz``: per video frame ``timestamps_s`` (trajectory clock),
  ``keypoints_body_m``, ``keypoints_world_m``, ``f_body``, ``u_body``, ``Ts_world_cam``,
  ``Ts_world_body``, ``visible``, and ``mask_bits``: the wearer's rendered foreground in the
  video's pixels, ``(N, ceil(H·W/8))`` uint8, one frame per row as ``numpy.packbits`` of the
  row-major ``(H, W)`` mask (:func:`egopose.synthesis.storage.unpack_masks`), for scoring a
  shape net through this lens (``benchmarks/video_iou.py``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egopose.atomic import atomic_open, write_json_atomic
from egopose.geometry import transform_points
from egopose.synthesis import storage
from egopose.synthesis.backend import default_backend
from egopose.synthesis.config import SynthConfig
from egopose.synthesis.sequence import synthesize_sequence
from egopose.synthesis.sources import SourceSpec, discover_sources

__all__ = ["SelfVideo", "render_self_video", "write_tum"]


@dataclass(frozen=True)
class SelfVideo:
    """Paths of a rendered video bundle and what it holds."""

    video: Path
    camera: Path
    trajectory: Path
    ground_truth: Path
    frames: int
    fps: float
    time_offset_s: float


def write_tum(path: Path, times_s: np.ndarray, Ts_world_cam: np.ndarray) -> None:
    """A TUM trajectory file (``t tx ty tz qx qy qz qw``, scalar-last quaternion), atomically."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(Ts_world_cam, np.float64)[:, :3, :3]).as_quat()
    p = np.asarray(Ts_world_cam, np.float64)[:, :3, 3]
    with atomic_open(path) as fh:
        fh.write("# timestamp tx ty tz qx qy qz qw  (T_world_cam, OpenCV camera, +y up)\n")
        for t, pp, qq in zip(times_s, p, q, strict=True):
            fh.write(f"{t:.6f} " + " ".join(f"{v:.9f}" for v in (*pp, *qq)) + "\n")


def render_self_video(
    out_dir: str | Path,
    *,
    source: str = "procedural",
    seed: int = 2026,
    index: int = 0,
    max_frames: int | None = 300,
    image_size: int = 384,
    fov_deg: float = 200.0,
    fps: float = 30.0,
    trajectory_hz: float = 90.0,
    time_offset_s: float = 1000.0,
    video_name: str = "video.mkv",
) -> SelfVideo:
    """Render one sequence into a video bundle (module docstring).

    Args:
        out_dir: folder to write (created).
        source: ``"procedural"`` (motion ``index`` of the procedural generator under ``seed``)
            or a BVH or AMC file (an AMC on the single .asf beside it).
        seed: global seed of the synthetic engine (motion, body shape, appearance, backgrounds).
        index: which procedural sequence.
        max_frames: keep at most this many frames (``None``: all).
        image_size: the video's square size in pixels.
        fov_deg: its lens' field of view (equidistant).
        fps: video frame rate (and the rate the motion is sampled at).
        trajectory_hz: rate of the trajectory file (a multiple of ``fps`` keeps every video
            frame's pose exactly on a sample).
        time_offset_s: trajectory time of the first video frame.
        video_name: ``video.mkv`` (lossless), ``video.mp4`` or ``video.avi``.
    """
    from egopose.device.video import VideoWriter

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = SynthConfig(
        fps=fps, image_size=image_size, fov_deg=fov_deg, seed=seed, max_frames_per_sequence=None
    )
    if source == "procedural":
        seqs, _ = discover_sources([SourceSpec("procedural", count=index + 1)], seed=seed, fps=fps)
        src = seqs[index]
    else:
        path = Path(source).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"{source}: not a BVH or AMC file")
        kind = "amc" if path.suffix.lower() == ".amc" else "bvh"
        seqs, skipped = discover_sources([SourceSpec(kind, path=path.parent)], seed=seed, fps=fps)
        match = [s for s in seqs if Path(s.source) == path]
        if not match:
            reason = next((s.reason for s in skipped if Path(s.source) == path), "not found")
            raise ValueError(f"{source}: cannot be used ({reason})")
        src = match[0]
    if max_frames is not None:
        config = dataclasses.replace(config, max_frames_per_sequence=int(max_frames))
    arrays, _meta = synthesize_sequence(src, config, default_backend())
    n = int(arrays["keypoints_body_m"].shape[0])
    camera = config.camera()

    video_path = out / video_name
    offsets = arrays["rgb_offsets"]
    with VideoWriter(video_path, fps, (image_size, image_size)) as writer:
        for k in range(n):
            jpeg = arrays["rgb_jpeg"][offsets[k] : offsets[k + 1]]
            writer.write(storage.decode_jpeg(np.asarray(jpeg, np.uint8)))
    write_json_atomic(out / "camera.json", camera.to_dict())

    times = time_offset_s + np.arange(n) / fps
    Ts = np.asarray(arrays["Ts_world_cam"], np.float64)
    traj_path = out / "trajectory.txt"
    ratio = max(1, int(round(trajectory_hz / fps)))
    if ratio > 1 and n > 1:
        from egopose.device.trajectory import Trajectory

        fine = time_offset_s + np.arange((n - 1) * ratio + 1) / (fps * ratio)
        fine = np.minimum(fine, times[-1])
        dense = Trajectory(times, Ts).interpolate(fine)
        write_tum(traj_path, dense.timestamps_s, dense.Ts_world_cam)
    else:
        write_tum(traj_path, times, Ts)

    Ts_body = np.asarray(arrays["Ts_world_body"], np.float64)
    kp_body = np.asarray(arrays["keypoints_body_m"], np.float64)
    gt: dict[str, Any] = {
        "timestamps_s": times,
        "keypoints_body_m": kp_body,
        "keypoints_world_m": transform_points(Ts_body[:, None], kp_body),
        "f_body": np.asarray(arrays["f_body"], np.float64),
        "u_body": np.asarray(arrays["u_body"], np.float64),
        "Ts_world_cam": Ts,
        "Ts_world_body": Ts_body,
        "visible": np.asarray(arrays["visible"], bool),
        "mask_bits": np.asarray(arrays["mask_bits"], np.uint8),
    }
    gt_path = out / "ground_truth.npz"
    with atomic_open(gt_path, "wb") as fh:
        np.savez(fh, **gt)
    return SelfVideo(video_path, out / "camera.json", traj_path, gt_path, n, fps, time_offset_s)
