"""The streaming estimator: one fisheye frame and one camera pose in, one ego pose out (with the
smoother's lookahead, the previous frame's).

Geometry conventions (world +y up, body-local frame facing +z, OpenCV camera frame
``z_cam = f``, ``y_cam = -u``, ``T_a_b`` naming): docs/conventions.md. Behaviour, tracking loss
and the latency table: docs/runtime.md.

Design
------
The contract is ``reset()`` + ``step(image, T_world_cam, timestamp_s) -> EgoPose | None`` over
bounded state: a ``deque`` of the last ``mhi_window + 1`` camera poses (one more than the window,
because a motion-history column is the motion *from* the previous frame), the last good timestamp
and, for the ``stage1_rnn`` variant, the GRU state. Every frame goes through the same pure
functions as the offline path (training and :mod:`egopose.evaluation`), those of
:mod:`egopose.runs.inputs`:

1. the image, ``uint8`` or float RGB in [0, 1] at the run's camera size, becomes ``(1, 3, H, W)``
   float32 in [0, 1] (``uint8 / 255``, :func:`~egopose.runs.inputs.rgb_to_tensor`, as the
   training pool) and is resized by :func:`~egopose.runs.inputs.resize_rgb` to the shape net's
   input;
2. shape net → mask (logit > 0) → :func:`egopose.models.mask_to_shape_input`;
3. :func:`egopose.features.motion_history_image` over the poses in the deque, windowed by
   :func:`egopose.features.mhi_windows` (whose padding is the offline "stood still at the first
   frame's height" rule, so the first frames of a stream match the first frames of a sequence);
   a run trained with ``ModelConfig.attitude`` also gets the head's attitude against gravity
   from the current pose (:func:`egopose.features.with_attitude`; the world must be
   gravity-aligned, +y up, as the height row already needs);
4. stage 1; 5. :func:`egopose.features.pose_volume.camera_pose_from_head` and
   :func:`~egopose.features.pose_volume.pose_volume` of the mask (the camera scaled to the mask's
   resolution, as in training); 6. stage 2 (stage-2 runs only); 7. with
   ``StreamConfig.smoothing`` set, the One-Euro smoother
   (:class:`~egopose.runtime.smoothing.PoseSmoother`) over the keypoints, the head vectors and
   the eye point, with the frame timestamps; it restarts with the motion window (``reset()``,
   tracking loss, a jump or a gap), so it never smooths across a discontinuity. With
   ``SmoothingConfig.latency_frames == 1`` (the default) the centred step of
   :mod:`egopose.runtime.smoothing` follows: each call returns the **previous** frame's pose
   (``None`` at a stream's first call), :meth:`StreamingEstimator.flush` the last one. Frames
   without an estimate keep their place, so the poses come out one per frame, in order.

**Global repositioning** (paper 4.2, :mod:`egopose.runtime.reposition`): the body pose is yawed
so that the predicted head heading matches the tracked camera's and shifted so that the predicted
eye point sits at the tracked camera position; pitch and roll of the tracked camera are not used
here (a run with the attitude input has already seen them in its motion window).
``in_view`` flags come from projecting the world keypoints into the tracked camera.

**Tracking loss and gaps** (documented in docs/runtime.md, tested). The motion history image is
a per-frame feature, so a pose the window cannot trust restarts it:

* ``T_world_cam`` is ``None``, non-finite or not rigid: the frame is ``"tracking_lost"``; no
  network runs, every output array is NaN, the window and the GRU state are cleared;
* the camera moved more than ``max_speed_m_s · dt`` or turned more than
  ``max_angular_speed_deg_s · dt`` since the last good frame (a relocalisation jump), or more
  than ``max_gap_periods`` frame periods passed: the window restarts at this frame
  (``"reset_jump"`` / ``"reset_gap"``) and the pose is estimated from it as from the first frame
  of a sequence;
* until the window holds ``warmup_frames`` poses since the last (re)start, estimates are
  computed but flagged ``"warming_up"``;
* :meth:`StreamingEstimator.skip` is a frame the caller has no usable input for (a hole in
  the trajectory, a missing video frame): no network runs, the outputs are NaN with the caller's
  status, and the next frame with a pose restarts the window as ``"reset_gap"`` whatever the
  time step (a hole is never bridged).

``valid`` is ``status == "ok"``. Wrong image size, dtype, channel count or value range and a
non-increasing timestamp raise ``ValueError`` naming the value: those are caller errors, not
tracking events. The estimator never resizes to another image size: the shape net and the pose
volume hold only for the camera the run was trained with.

Backends: ``"torch"`` runs the run's modules (``device="cpu"`` or ``"cuda"``); ``"onnx"`` runs
the graphs of :mod:`egopose.runtime.onnx_export` in onnxruntime. Both feed the same pure
functions between the networks.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

from egopose.features.motion_history import MotionHistoryConfig
from egopose.runs.inputs import (
    mask_camera,
    mask_from_logits,
    motion_window,
    resize_rgb,
    shape_input,
    stage1_camera,
    volume_input,
)
from egopose.runs.networks import RunNetworks
from egopose.runtime.backends import Networks, TorchNetworks, load_run_networks
from egopose.runtime.frame_input import head_rotation, image_to_tensor, is_rigid, rotation_angle_rad
from egopose.runtime.reposition import reposition_to_world
from egopose.runtime.smoothing import Lookahead, PoseSmoother
from egopose.runtime.stream_config import EgoPose, StreamConfig, lost_pose
from egopose.skeleton.keypoints import NUM_KEYPOINTS

__all__ = ["STAGES", "StreamingEstimator", "image_to_tensor"]

STAGES: tuple[str, ...] = (
    "image",
    "shape_net",
    "mhi",
    "stage1",
    "pose_volume",
    "stage2",
    "smooth",
    "reposition",
)
"""Timed parts of :meth:`StreamingEstimator.step` (``last_timings_s`` also has ``"total"``)."""


class StreamingEstimator:
    """``reset()`` + ``step(image, T_world_cam, timestamp_s)`` over bounded state.

    Build it with :meth:`from_run`. See the module docstring for what a step computes and how
    tracking loss and gaps are handled.

    Args:
        nets: the run's networks and camera (:func:`load_run_networks`).
        backend: the :class:`Networks` that runs them (torch or onnxruntime).
        config: stream settings.
    """

    def __init__(
        self, nets: RunNetworks, backend: Networks, config: StreamConfig | None = None
    ) -> None:
        self.nets = nets
        self.backend = backend
        self.config = StreamConfig() if config is None else config
        self.cfg1 = nets.cfg1
        self.camera = nets.camera
        self.has_stage2 = nets.stage2 is not None
        self.window = self.cfg1.mhi_window
        self.warmup_frames = (
            self.window if self.config.warmup_frames is None else self.config.warmup_frames
        )
        self.mhi_config = MotionHistoryConfig(window=self.window, fps=self.config.fps)
        self.image_px = None if nets.shape_net is None else nets.shape_net.cfg.image_size
        res = self.image_px if self.image_px is not None else self.camera.width
        self.mask_camera = mask_camera(self.camera, res)
        self.device = backend.device
        self.last_timings_s: dict[str, float] = {}
        self._poses: deque[np.ndarray] = deque(maxlen=self.window + 1)
        self._window_frames = 0
        self._hidden: Any = None
        self._last_t: float | None = None
        self._last_good_t: float | None = None
        self._gap_pending = False
        smoothing = self.config.smoothing
        self._smoother = None if smoothing is None else PoseSmoother(smoothing)
        self._lookahead = (
            Lookahead() if smoothing is not None and smoothing.latency_frames == 1 else None
        )

    @classmethod
    def from_run(
        cls,
        run_dir: Path | str,
        backend: str = "torch",
        *,
        device: str = "cpu",
        config: StreamConfig | None = None,
        onnx_dir: Path | str | None = None,
    ) -> StreamingEstimator:
        """The estimator of a run folder.

        Args:
            run_dir: a ``stage2`` run (the full model) or a ``stage1`` run (stage 1 alone).
            backend: ``"torch"`` or ``"onnx"`` (onnxruntime).
            device: ``"cpu"`` or ``"cuda"``.
            config: stream settings (default :class:`StreamConfig()`).
            onnx_dir: for ``"onnx"``, a folder written by ``egopose export-onnx`` for this run;
                ``None`` exports the run's networks to a temporary folder first.

        Raises:
            ValueError: unknown backend, or a run streaming cannot feed
                (:func:`load_run_networks`).
        """
        nets = load_run_networks(Path(run_dir))
        if backend == "torch":
            impl: Networks = TorchNetworks(nets, device)
        elif backend == "onnx":
            from egopose.runtime.onnx_export import OnnxNetworks

            impl = OnnxNetworks.for_run(nets, onnx_dir, device=device)
        else:
            raise ValueError(f"backend must be 'torch' or 'onnx', got {backend!r}")
        return cls(nets, impl, config)

    @classmethod
    def from_pretrained(
        cls,
        name: str = "pretrained",
        backend: str = "torch",
        *,
        device: str = "cpu",
        config: StreamConfig | None = None,
    ) -> StreamingEstimator:
        """The estimator of a model shipped in the package (docs/model_card.md).

        Args:
            name: ``"pretrained"`` (the default model) or another name of
                :func:`egopose.runs.pretrained.pretrained_names`.
            backend, device, config: as :meth:`from_run`.

        Raises:
            egopose.runs.pretrained.PretrainedError: unknown name, or a shipped file that is
                missing or whose sha256 is not the registry's.
        """
        from egopose.runs.pretrained import pretrained_run

        return cls.from_run(pretrained_run(name), backend, device=device, config=config)

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the motion window, the GRU state, the smoother and the timestamps (a new
        stream); a frame the smoother holds back is dropped (:meth:`flush` first to keep it)."""
        self._restart()
        self._last_t = None
        self._last_good_t = None
        if self._lookahead is not None:
            self._lookahead.reset()

    @property
    def latency_frames(self) -> int:
        """Frames between a frame's :meth:`step` and the call that returns its pose (0 or 1)."""
        return 0 if self._lookahead is None else 1

    def flush(self) -> EgoPose | None:
        """The pose the smoother holds back (``latency_frames == 1``), finished without its next
        frame; ``None`` when none is held. Call it when a stream ends."""
        if self._lookahead is None or not self._lookahead.holding:
            return None
        self.last_timings_s, t_start = {}, time.perf_counter()
        pose = self._released(self._lookahead.flush())
        self.last_timings_s["total"] = time.perf_counter() - t_start
        return pose

    def _restart(self) -> None:
        self._gap_pending = False
        self._poses.clear()
        self._window_frames = 0
        self._hidden = None
        if self._smoother is not None:
            self._smoother.reset()

    @property
    def window_frames(self) -> int:
        """Camera poses in the motion window since the last (re)start."""
        return self._window_frames

    # -- one frame ---------------------------------------------------------------------
    @contextmanager
    def _timed(self, name: str) -> Iterator[None]:
        sync = self.device.type == "cuda"
        if sync:
            torch.cuda.synchronize(self.device)
        t0 = time.perf_counter()
        yield
        if sync:
            torch.cuda.synchronize(self.device)
        self.last_timings_s[name] = self.last_timings_s.get(name, 0.0) + time.perf_counter() - t0

    def _check_timestamp(self, timestamp_s: float) -> float:
        t = float(timestamp_s)
        if not math.isfinite(t):
            raise ValueError(f"timestamp_s must be finite, got {timestamp_s!r}")
        if self._last_t is not None and t <= self._last_t:
            raise ValueError(
                f"timestamp_s={t} is not after the previous frame's {self._last_t}; "
                "call reset() to start a new stream"
            )
        return t

    def _classify(self, T: np.ndarray | None, t: float) -> str:
        """Update the window for this frame's pose; return its status."""
        if T is None or not is_rigid(T):
            self._restart()
            return "tracking_lost"
        status = ""
        if self._poses and self._last_good_t is not None:
            dt = t - self._last_good_t
            prev = self._poses[-1]
            # (a relative tolerance, so that exactly max_gap_periods periods is not a gap)
            gap = dt * self.config.fps > self.config.max_gap_periods * (1.0 + 1e-9)
            if gap or self._gap_pending:
                status = "reset_gap"
            else:
                moved = float(np.linalg.norm(T[:3, 3] - prev[:3, 3]))
                turned = math.degrees(rotation_angle_rad(prev[:3, :3], T[:3, :3]))
                if (
                    moved > self.config.max_speed_m_s * dt
                    or turned > self.config.max_angular_speed_deg_s * dt
                ):
                    status = "reset_jump"
            if status:
                self._restart()
        self._gap_pending = False
        self._poses.append(T)
        self._window_frames += 1
        self._last_good_t = t
        if status:
            return status
        return "ok" if self._window_frames >= self.warmup_frames else "warming_up"

    def current_mhi(self) -> Float[np.ndarray, "r w"]:
        """The motion history window of the poses held now (``(13, mhi_window)`` float64;
        ``(16, mhi_window)`` with the attitude rows for a run trained with them).

        The deque holds up to ``window + 1`` poses; when full, its first column (the motion
        *into* the oldest pose, unknown here) is dropped, so the columns equal the offline ones.
        """
        return motion_window(
            np.stack(self._poses),
            self.mhi_config,
            height_m=self.config.height_m,
            standing_cam_m=self.config.standing_cam_m,
            full=len(self._poses) == self._poses.maxlen,
            attitude=self.cfg1.has_attitude,
        )

    def step(self, image: Any, T_world_cam: Any, timestamp_s: float) -> EgoPose | None:
        """Estimate the pose at one frame.

        Args:
            image: ``(H, W, 3)`` RGB, ``uint8`` or float in [0, 1], at the run camera's size.
            T_world_cam: ``(4, 4)`` tracked camera pose (our world convention: +y up, floor at
                ``y = 0``, metres), or ``None`` when the tracker has no pose.
            timestamp_s: the frame time; must increase from frame to frame.

        Returns:
            The :class:`EgoPose` (``status`` says whether it is usable; module docstring) of
            this frame, or with :attr:`latency_frames` ``== 1`` of the previous one (``None``
            when there is none).

        Raises:
            ValueError: bad image (shape, dtype, range), a pose that is not 4×4, a timestamp
                that is not finite or does not increase.
        """
        self.last_timings_s = {}
        t_start = time.perf_counter()
        t = self._check_timestamp(timestamp_s)
        T = None
        if T_world_cam is not None:
            T = np.array(T_world_cam, dtype=np.float64)  # a copy: the smoother may hold it
            if T.shape != (4, 4):
                raise ValueError(f"T_world_cam must be (4, 4), got shape {T.shape}")
        with self._timed("image"):
            rgb = image_to_tensor(image, self.camera.height, self.camera.width)
        self._last_t = t
        status = self._classify(T, t)
        with torch.inference_mode():
            if status == "tracking_lost":
                pose = self._without_estimate(lost_pose(t))
            else:
                assert T is not None
                pose = self._estimate(rgb.to(self.device), T, t, status)
        self.last_timings_s["total"] = time.perf_counter() - t_start
        return pose

    def skip(self, timestamp_s: float, status: str = "trajectory_gap") -> EgoPose | None:
        """A frame without usable input (module docstring): the all-NaN pose with ``status``
        (returned as :meth:`step` returns poses: with one frame of latency, the previous
        frame's pose); the next frame with a pose restarts the window (``"reset_gap"``).

        Raises:
            ValueError: a timestamp that is not finite or does not increase, an unknown status.
        """
        self.last_timings_s, t_start = {}, time.perf_counter()
        t = self._check_timestamp(timestamp_s)
        pose = lost_pose(t, status)
        self._last_t = t
        self._gap_pending = True
        out = self._without_estimate(pose)
        self.last_timings_s["total"] = time.perf_counter() - t_start
        return out

    def _without_estimate(self, pose: EgoPose) -> EgoPose | None:
        """A frame with no estimate, in its place in the (delayed) output stream."""
        if self._lookahead is None:
            return pose
        return self._released(self._lookahead.push(pose, None, False))

    def _released(self, held: tuple[Any, np.ndarray | None] | None) -> EgoPose | None:
        """The pose of a frame the lookahead released: its context and smoothed vector
        (``None`` vector: the context is the frame's all-NaN pose)."""
        if held is None:
            return None
        context, vector = held
        if vector is None:
            return context
        t, T, status, window_frames, mask = context
        with self._timed("smooth"):
            f = vector[NUM_KEYPOINTS] / np.linalg.norm(vector[NUM_KEYPOINTS])
            u = vector[NUM_KEYPOINTS + 1] / np.linalg.norm(vector[NUM_KEYPOINTS + 1])
            R = head_rotation(f, u)
        return self._pose(
            t, vector[:NUM_KEYPOINTS], R, vector[NUM_KEYPOINTS + 2], T, status, window_frames, mask
        )

    def _estimate(self, rgb: Tensor, T: np.ndarray, t: float, status: str) -> EgoPose | None:
        cfg = self.cfg1
        mask = shape = None
        if self.image_px is not None:
            with self._timed("shape_net"):
                logits = self.backend.shape_logits(resize_rgb(rgb, self.image_px))
                mask = mask_from_logits(logits)
                shape = shape_input(cfg, mask)
        mhi = None
        if cfg.uses_motion:
            with self._timed("mhi"):
                window = self.current_mhi().astype(np.float32)
                mhi = torch.from_numpy(window)[None].to(self.device)
        with self._timed("stage1"):
            kp, f, u, mf, self._hidden = self.backend.stage1(mhi, shape, self._hidden)
        with self._timed("pose_volume"):
            R, p = stage1_camera(kp, f, u, self.nets.head_to_camera_m)
            if self.has_stage2:
                assert mask is not None
                volume = volume_input(mask, R, p, self.mask_camera, cfg)
        if self.has_stage2:
            with self._timed("stage2"):
                kp = self.backend.stage2(volume, mf, kp)
        kp_body = kp[0].double().cpu().numpy()
        R_np = R[0].double().cpu().numpy()
        p_np = p[0].double().cpu().numpy()
        mask_np = None if mask is None else mask[0].cpu().numpy()
        frames = self._window_frames
        if self._smoother is not None:
            with self._timed("smooth"):
                kp_body, f_s, u_s, eye = self._smoother(
                    t, kp_body, R_np[:, 2], -R_np[:, 1], p_np[None]
                )
                assert eye is not None
                if self._lookahead is None:
                    R_np, p_np = head_rotation(f_s, u_s), eye[0]
                else:
                    vector = np.concatenate([kp_body, f_s[None], u_s[None], eye])
                    # A frame continues the previous one's run unless the window restarted.
                    held = self._lookahead.push((t, T, status, frames, mask_np), vector, frames > 1)
            if self._lookahead is not None:
                return self._released(held)  # (its repositioning timed on its own)
        return self._pose(t, kp_body, R_np, p_np, T, status, frames, mask_np)

    def _pose(
        self,
        t: float,
        kp_body: np.ndarray,
        R_np: np.ndarray,
        p_np: np.ndarray,
        T: np.ndarray,
        status: str,
        window_frames: int,
        mask: np.ndarray | None,
    ) -> EgoPose:
        """The :class:`EgoPose` of body-frame keypoints and head (rotation ``R_np``, eye point
        ``p_np``), repositioned by the tracked camera pose ``T``."""
        with self._timed("reposition"):
            kp_world, T_world_body = reposition_to_world(kp_body, R_np, p_np, T)
            p_cam = (kp_world - T[:3, 3]) @ T[:3, :3]
            _, in_view = self.camera.project_no_grad(torch.from_numpy(p_cam))
        return EgoPose(
            timestamp_s=t,
            keypoints_body_m=kp_body,
            f_body=R_np[:, 2].copy(),
            u_body=-R_np[:, 1],
            keypoints_world_m=kp_world,
            T_world_body=T_world_body,
            in_view=in_view.numpy(),
            valid=status == "ok",
            status=status,
            window_frames=window_frames,
            mask=mask,
        )

    def run(
        self, images: Any, Ts_world_cam: Any, timestamps_s: Any, *, flush: bool = True
    ) -> list[EgoPose]:
        """:meth:`step` over a sequence (from the current state), then :meth:`flush` (``False``:
        keep the last frame held, for a stream fed in chunks); the poses in frame order."""
        frames = zip(images, Ts_world_cam, timestamps_s, strict=True)
        steps = [self.step(image, T, float(ts)) for image, T, ts in frames]
        return [p for p in (*steps, self.flush() if flush else None) if p is not None]
