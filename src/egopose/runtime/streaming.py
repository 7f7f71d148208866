"""The streaming estimator: one fisheye frame and one camera pose in, one ego pose out.

Geometry conventions (world +y up, body-local frame facing +z, OpenCV camera frame
``z_cam = f``, ``y_cam = -u``, ``T_a_b`` naming): docs/conventions.md. Behaviour, tracking loss
and the latency table: docs/runtime.md.

Design
------
The contract is ``reset()`` + ``step(image, T_world_cam, timestamp_s) -> EgoPose`` over bounded
state: a ``deque`` of the last ``mhi_window + 1`` camera poses (one more than the window, because
a motion-history column is the motion *from* the previous frame), the last good timestamp and,
for the ``stage1_rnn`` variant, the GRU state. Every frame goes through the same pure functions
as the offline path (training and :mod:`egopose.evaluation`):

1. the image, ``uint8`` or float RGB in [0, 1] at the run's camera size, becomes ``(1, 3, H, W)``
   float32 in [0, 1] (``uint8 / 255``, as :class:`egopose.training.data.FramePool`) and is resized
   by :func:`egopose.training.stages.resize_rgb` to the shape net's input;
2. shape net → mask (logit > 0) → :func:`egopose.models.mask_to_shape_input`;
3. :func:`egopose.features.motion_history_image` over the poses in the deque, windowed by
   :func:`egopose.features.mhi_windows` (whose padding is the offline "stood still at the first
   frame's height" rule, so the first frames of a stream match the first frames of a sequence);
4. stage 1; 5. :func:`egopose.features.pose_volume.camera_pose_from_head` and
   :func:`~egopose.features.pose_volume.pose_volume` of the mask (the camera scaled to the mask's
   resolution, as in training); 6. stage 2 (stage-2 runs only).

**Global repositioning** (paper 4.2, :func:`reposition_to_world`): the body pose is rotated about
the vertical by the yaw that takes the predicted head heading onto the tracked camera's heading,
and translated so that the predicted eye point (the camera origin that
``camera_pose_from_head`` places in the body frame) sits at the tracked camera position. Pitch and
roll of the tracked camera are not used, so the body keeps its own predicted lean. The heading of
a head frame is the horizontal direction of ``f - f_y u`` (:func:`head_heading`), which equals
that of ``f`` when the head only pitches and stays defined when ``f`` is vertical.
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
  computed but flagged ``"warming_up"``.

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
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

from egopose.camera import FisheyeCamera
from egopose.camera.rig import REFERENCE_HEIGHT_M, HeadRigConfig
from egopose.features import mhi_windows, motion_history_image
from egopose.features.motion_history import MotionHistoryConfig
from egopose.features.pose_volume import camera_pose_from_head, pose_volume
from egopose.geometry import yaw_matrix
from egopose.models import ModelConfig, ShapeNet, Stage2, mask_to_shape_input
from egopose.skeleton.keypoints import NUM_KEYPOINTS, keypoint_index
from egopose.training.stages import resize_rgb

__all__ = [
    "STAGES",
    "STATUSES",
    "EgoPose",
    "Networks",
    "RunNetworks",
    "StreamConfig",
    "StreamingEstimator",
    "TorchNetworks",
    "head_heading",
    "image_to_tensor",
    "load_run_networks",
    "reposition_to_world",
]

_HEAD = keypoint_index("head")
STAGES: tuple[str, ...] = (
    "image",
    "shape_net",
    "mhi",
    "stage1",
    "pose_volume",
    "stage2",
    "reposition",
)
"""Timed parts of :meth:`StreamingEstimator.step` (``last_timings_s`` also has ``"total"``)."""
STATUSES: tuple[str, ...] = ("ok", "warming_up", "reset_jump", "reset_gap", "tracking_lost")
"""Values of :attr:`EgoPose.status` (module docstring)."""
_RIGID_TOL = 1e-3  # |RᵀR - I| and |det R - 1| above this: not a rotation (a failed tracker)


# ------------------------------------------------------------------------------------------
# outputs and settings
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EgoPose:
    """The estimate for one frame (frames: docs/conventions.md).

    Attributes:
        timestamp_s: the frame's timestamp.
        keypoints_body_m: ``(17, 3)`` body keypoints in the body-local frame (``KEYPOINTS``
            order); NaN when tracking is lost.
        f_body: ``(3,)`` facing direction, body-local frame, unit length.
        u_body: ``(3,)`` head up direction, body-local frame, unit, orthogonal to ``f_body``.
        keypoints_world_m: ``(17, 3)`` keypoints in the world after global repositioning.
        T_world_body: ``(4, 4)`` the body-local frame placed in the world (a yaw and a shift).
        in_view: ``(17,)`` whether each world keypoint projects validly into the tracked camera.
        valid: ``status == "ok"``.
        status: one of :data:`STATUSES`.
        window_frames: camera poses in the motion window since the last (re)start.
        mask: ``(n, n)`` bool foreground predicted by the shape net (its input size), or
            ``None`` (no shape net, or tracking lost).
    """

    timestamp_s: float
    keypoints_body_m: np.ndarray
    f_body: np.ndarray
    u_body: np.ndarray
    keypoints_world_m: np.ndarray
    T_world_body: np.ndarray
    in_view: np.ndarray
    valid: bool
    status: str
    window_frames: int
    mask: np.ndarray | None = None


@dataclass(frozen=True)
class StreamConfig:
    """How the estimator treats its input stream (module docstring).

    Attributes:
        fps: the frame rate the motion history image is defined at (the training data's, 30).
        height_m: the wearer's standing height (normalises the displacement rows); the training
            data is height-normalised to 1.70 m.
        standing_cam_height_m: the camera's height above the floor when the wearer stands
            (normalises the height row); ``None``: ``height_m`` minus the default rig's
            ``eye_below_vertex_m`` scaled to ``height_m`` (1.585 m at 1.70 m).
        max_gap_periods: a timestamp step above this many frame periods restarts the window.
        max_speed_m_s: a camera displacement above ``max_speed_m_s · dt`` restarts the window
            (30 m/s is 1 m per frame at 30 fps, far beyond human motion).
        max_angular_speed_deg_s: likewise for the camera rotation (1800°/s = 60° per frame).
        warmup_frames: poses in the window before estimates are ``"ok"``; ``None``: the run's
            ``mhi_window`` (a full window).
    """

    fps: float = 30.0
    height_m: float = REFERENCE_HEIGHT_M
    standing_cam_height_m: float | None = None
    max_gap_periods: float = 2.0
    max_speed_m_s: float = 30.0
    max_angular_speed_deg_s: float = 1800.0
    warmup_frames: int | None = None

    def __post_init__(self) -> None:
        for name in ("fps", "height_m", "max_gap_periods", "max_speed_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"StreamConfig.{name} must be positive, got {value!r}")
        if not (math.isfinite(self.max_angular_speed_deg_s) and self.max_angular_speed_deg_s > 0):
            raise ValueError(
                "StreamConfig.max_angular_speed_deg_s must be positive, got "
                f"{self.max_angular_speed_deg_s!r}"
            )
        s = self.standing_cam_height_m
        if s is not None and not (math.isfinite(s) and 0 < s <= self.height_m):
            raise ValueError(
                f"StreamConfig.standing_cam_height_m must be in (0, height_m], got {s!r}"
            )
        w = self.warmup_frames
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1):
            raise ValueError(f"StreamConfig.warmup_frames must be an int >= 1, got {w!r}")

    @property
    def standing_cam_m(self) -> float:
        """The standing camera height used (see ``standing_cam_height_m``)."""
        if self.standing_cam_height_m is not None:
            return float(self.standing_cam_height_m)
        rig = HeadRigConfig()
        return float(self.height_m - rig.eye_below_vertex_m * self.height_m / REFERENCE_HEIGHT_M)


# ------------------------------------------------------------------------------------------
# pure helpers
# ------------------------------------------------------------------------------------------


def image_to_tensor(image: Any, height: int, width: int) -> Float[Tensor, "1 3 h w"]:
    """A ``(H, W, 3)`` RGB frame as ``(1, 3, H, W)`` float32 in [0, 1].

    ``uint8`` is divided by 255 (as the training pool does with its decoded JPEGs); float
    images must already be in [0, 1].

    Raises:
        ValueError: not an array of shape ``(height, width, 3)``, another dtype, non-finite or
            out-of-range float values (each named).
    """
    if not isinstance(image, np.ndarray | Tensor):
        raise ValueError(f"image must be a numpy array or tensor, got {type(image).__name__}")
    arr = image.detach().cpu().numpy() if isinstance(image, Tensor) else image
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(
            f"image must be (H, W, 3) RGB, channels last; got shape {tuple(arr.shape)}"
        )
    if arr.shape[:2] != (height, width):
        raise ValueError(
            f"image is {arr.shape[0]}x{arr.shape[1]} (HxW) but the run's camera is "
            f"{height}x{width}; remap the frame into the training camera first (the shape net "
            "and the pose volume hold only for that camera)"
        )
    if arr.dtype == np.uint8:
        t = torch.from_numpy(np.ascontiguousarray(arr)).permute(2, 0, 1)[None]
        return t.to(torch.float32).div_(255.0)
    if arr.dtype in (np.float32, np.float64, np.float16):
        t = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32)).permute(2, 0, 1)[None]
        lo, hi = float(t.min()), float(t.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("image has non-finite values")
        if lo < 0.0 or hi > 1.0:
            raise ValueError(
                f"float image values must be in [0, 1], got [{lo:.4g}, {hi:.4g}] "
                "(pass uint8 for 0-255 images)"
            )
        return t.contiguous()
    raise ValueError(f"image dtype must be uint8 or float in [0, 1], got {arr.dtype}")


def head_heading(f: np.ndarray, u: np.ndarray) -> float:
    """The yaw (rad, about +y, ``atan2(x, z)``) of a head frame's heading ``f - f_y u``.

    For a head that only pitches this is the yaw of ``f``'s horizontal part; it stays defined
    when ``f`` is vertical (looking straight down or up), where ``u`` carries the heading.
    Commutes with yaw: rotating ``f`` and ``u`` about +y by ``ψ`` adds ``ψ``.
    """
    f = np.asarray(f, np.float64)
    u = np.asarray(u, np.float64)
    h = f - f[1] * u
    return float(math.atan2(h[0], h[2]))


def reposition_to_world(
    keypoints_body_m: Float[np.ndarray, "k 3"],
    R_body_cam: Float[np.ndarray, "3 3"],
    p_body_cam: Float[np.ndarray, " 3"],
    T_world_cam: Float[np.ndarray, "4 4"],
) -> tuple[Float[np.ndarray, "k 3"], Float[np.ndarray, "4 4"]]:
    """Global repositioning (paper 4.2): yaw the body onto the camera heading, eye onto camera.

    Args:
        keypoints_body_m: keypoints in the body-local frame.
        R_body_cam: the predicted camera axes in the body frame (columns ``x, y = -u, z = f``).
        p_body_cam: the predicted eye point (camera origin) in the body frame.
        T_world_cam: the tracked camera pose.

    Returns:
        ``(keypoints_world_m, T_world_body)`` with ``T_world_body = [R_y(ψ) | t]``,
        ``ψ = heading(world camera) - heading(predicted camera)`` (:func:`head_heading`) and
        ``t = t_world_cam - R_y(ψ) p_body_cam``, so the eye point lands on the camera position.
    """
    R_body_cam = np.asarray(R_body_cam, np.float64)
    T = np.asarray(T_world_cam, np.float64)
    yaw_body = head_heading(R_body_cam[:, 2], -R_body_cam[:, 1])
    yaw_world = head_heading(T[:3, 2], -T[:3, 1])
    R_world_body = yaw_matrix(yaw_world - yaw_body)
    t = T[:3, 3] - R_world_body @ np.asarray(p_body_cam, np.float64)
    T_world_body = np.eye(4)
    T_world_body[:3, :3] = R_world_body
    T_world_body[:3, 3] = t
    kp = np.asarray(keypoints_body_m, np.float64) @ R_world_body.T + t
    return kp, T_world_body


def _rigid(T: np.ndarray) -> bool:
    if not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > _RIGID_TOL:
        return False
    return abs(np.linalg.det(R) - 1.0) <= _RIGID_TOL and np.allclose(T[3], (0, 0, 0, 1))


def _rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    c = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


# ------------------------------------------------------------------------------------------
# networks of a run
# ------------------------------------------------------------------------------------------


@dataclass(eq=False)
class RunNetworks:
    """The torch networks of a run folder and what the runtime needs around them.

    Attributes:
        run_dir: the run folder.
        stage: ``"stage1"`` or ``"stage2"``.
        cfg1: stage 1's model config (the shape net's is ``shape_net.cfg``).
        shape_net: the trained shape net, or ``None`` (``motion_only`` without a mask).
        stage1: :class:`egopose.models.Stage1` or :class:`~egopose.models.Stage1RNN`.
        stage2: :class:`egopose.models.Stage2` for a stage-2 run, else ``None``.
        camera: the training camera (the run's dataset camera).
        head_to_camera_m: the stage-1 run's head-to-camera offset.
        weights_sha256: ``{"shape_net" | "stage1" | "stage2": sha256}`` of the loaded weights.
    """

    run_dir: Path
    stage: str
    cfg1: ModelConfig
    shape_net: ShapeNet | None
    stage1: torch.nn.Module
    stage2: Stage2 | None
    camera: FisheyeCamera
    head_to_camera_m: tuple[float, float, float]
    weights_sha256: dict[str, str] = field(default_factory=dict)

    @property
    def is_rnn(self) -> bool:
        return self.cfg1.variant == "stage1_rnn"


def _check_upstream(ref: dict[str, Any] | None, stage: str, downstream: Path) -> Path:
    from egopose.training.checkpoint import CheckpointError, read_run_config

    if not ref:
        raise CheckpointError(f"{downstream / 'config.json'}: no upstream {stage} run recorded")
    path = Path(ref["path"])
    cfg = read_run_config(path, stage=stage)
    if cfg.get("weights_sha256") != ref.get("weights_sha256"):
        raise CheckpointError(
            f"{path}: its weights are not the ones {downstream} was trained on (sha256 differs)"
        )
    return path


def load_run_networks(run_dir: Path) -> RunNetworks:
    """Load a ``stage2`` run (full model) or a ``stage1`` run with its upstream runs.

    The loaders are the training code's (:func:`egopose.training.stages.load_shape_net`,
    :func:`~egopose.training.stages.load_stage1`); upstream runs are checked by the weights'
    sha256 recorded at training time.

    Raises:
        CheckpointError: not a run folder, missing or changed upstream runs.
        ValueError: a run the streaming path cannot feed: a shape run alone, the ``hand_map``
            variant (needs hand pixels), or a run that needs a mask but was trained on the
            rendered ones (``--gt-mask``: no shape net to predict it).
    """
    from egopose.training.checkpoint import load_run, load_state_dict_into, read_run_config
    from egopose.training.stages import load_shape_net, load_stage1

    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    stage = config.get("stage")
    if stage not in ("stage1", "stage2"):
        raise ValueError(f"{run_dir}: a {stage!r} run; streaming needs a stage1 or stage2 run")
    if stage == "stage2":
        stage1_dir = _check_upstream(
            config.get("upstream", {}).get("stage1_run"), "stage1", run_dir
        )
    else:
        stage1_dir = run_dir
    s1_config = read_run_config(stage1_dir, stage="stage1")
    cfg1 = ModelConfig.from_dict(s1_config["model"])
    if cfg1.variant == "hand_map":
        raise ValueError(
            f"{stage1_dir}: the hand_map variant needs hand pixels per frame; streaming from "
            "images is defined for the mask-based variants"
        )
    needs_mask = stage == "stage2" or cfg1.uses_shape
    shape_net = None
    sha: dict[str, str] = {}
    if needs_mask:
        shape_ref = (s1_config.get("upstream") or {}).get("shape_run")
        if shape_ref is None:
            raise ValueError(
                f"{stage1_dir}: trained on rendered masks (--gt-mask) without a shape net; "
                "streaming predicts the mask, so it needs a run trained with --shape-run"
            )
        shape_dir = _check_upstream(shape_ref, "shape", stage1_dir)
        shape_net, shape_cfg = load_shape_net(shape_dir)
        sha["shape_net"] = shape_cfg["weights_sha256"]
    stage1, _ = load_stage1(stage1_dir)
    sha["stage1"] = s1_config["weights_sha256"]
    stage2 = None
    if stage == "stage2":
        config, weights = load_run(run_dir, stage="stage2")
        stage2 = Stage2(ModelConfig.from_dict(config["model"]))
        load_state_dict_into(stage2, weights, source=run_dir / "model.safetensors")
        stage2.eval().requires_grad_(False)
        sha["stage2"] = config["weights_sha256"]
    camera = FisheyeCamera.from_dict(s1_config["dataset"]["camera"])
    offset = tuple(float(v) for v in s1_config["dataset"]["head_to_camera_m"])
    return RunNetworks(
        run_dir=run_dir,
        stage=stage,
        cfg1=cfg1,
        shape_net=shape_net,
        stage1=stage1,
        stage2=stage2,
        camera=camera,
        head_to_camera_m=offset,  # type: ignore[arg-type]
        weights_sha256=sha,
    )


class Networks(Protocol):
    """What the estimator calls per frame; tensors in, tensors out (CPU or the device).

    ``stage1`` takes ``(1, 13, W)`` windows and ``(1, C, S, S)`` shape input (either may be
    ``None`` where the variant lacks the branch) and the GRU state (``None`` = zeros; ignored
    by per-frame stage 1) and returns ``(keypoints (1, 17, 3), f (1, 3), u (1, 3),
    motion_feature (1, D) or None, state)``.
    """

    device: torch.device

    def shape_logits(self, rgb: Tensor) -> Tensor: ...

    def stage1(
        self, mhi: Tensor | None, shape_input: Tensor | None, hidden: Any
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Any]: ...

    def stage2(self, volume: Tensor, motion_feature: Tensor | None, kp1: Tensor) -> Tensor: ...


class TorchNetworks:
    """The run's torch modules as :class:`Networks` (eval mode, on ``device``)."""

    def __init__(self, nets: RunNetworks, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError("device 'cuda' requested but torch sees no CUDA GPU")
        self.shape_net = None if nets.shape_net is None else nets.shape_net.to(self.device)
        self.net1 = nets.stage1.to(self.device)
        self.net2 = None if nets.stage2 is None else nets.stage2.to(self.device)
        self.rnn = nets.is_rnn

    def shape_logits(self, rgb: Tensor) -> Tensor:
        assert self.shape_net is not None
        return self.shape_net(rgb)

    def stage1(
        self, mhi: Tensor | None, shape_input: Tensor | None, hidden: Any
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Any]:
        if self.rnn:
            assert mhi is not None and shape_input is not None
            out, hidden = self.net1.forward_with_state(mhi[:, None], shape_input[:, None], hidden)
            mf = out.motion_feature
            return out.keypoints[:, 0], out.f[:, 0], out.u[:, 0], mf[:, 0], hidden
        out = self.net1(mhi, shape_input)
        return out.keypoints, out.f, out.u, out.motion_feature, None

    def stage2(self, volume: Tensor, motion_feature: Tensor | None, kp1: Tensor) -> Tensor:
        assert self.net2 is not None
        return self.net2(volume, motion_feature, kp1)


# ------------------------------------------------------------------------------------------
# the estimator
# ------------------------------------------------------------------------------------------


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
        self.mask_camera = self.camera.scaled(res, res) if res != self.camera.width else self.camera
        self.device = backend.device
        self.last_timings_s: dict[str, float] = {}
        self._poses: deque[np.ndarray] = deque(maxlen=self.window + 1)
        self._window_frames = 0
        self._hidden: Any = None
        self._last_t: float | None = None
        self._last_good_t: float | None = None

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

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the motion window, the GRU state and the timestamps (a new stream)."""
        self._restart()
        self._last_t = None
        self._last_good_t = None

    def _restart(self) -> None:
        self._poses.clear()
        self._window_frames = 0
        self._hidden = None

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
        self.last_timings_s[name] = time.perf_counter() - t0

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
        if T is None or not _rigid(T):
            self._restart()
            return "tracking_lost"
        status = ""
        if self._poses and self._last_good_t is not None:
            dt = t - self._last_good_t
            prev = self._poses[-1]
            # (a relative tolerance, so that exactly max_gap_periods periods is not a gap)
            if dt * self.config.fps > self.config.max_gap_periods * (1.0 + 1e-9):
                status = "reset_gap"
            else:
                moved = float(np.linalg.norm(T[:3, 3] - prev[:3, 3]))
                turned = math.degrees(_rotation_angle_rad(prev[:3, :3], T[:3, :3]))
                if (
                    moved > self.config.max_speed_m_s * dt
                    or turned > self.config.max_angular_speed_deg_s * dt
                ):
                    status = "reset_jump"
            if status:
                self._restart()
        self._poses.append(T)
        self._window_frames += 1
        self._last_good_t = t
        if status:
            return status
        return "ok" if self._window_frames >= self.warmup_frames else "warming_up"

    def current_mhi(self) -> Float[np.ndarray, "13 w"]:
        """The motion history window of the poses held now (``(13, mhi_window)`` float64).

        The deque holds up to ``window + 1`` poses; when full, its first column (the motion
        *into* the oldest pose, unknown here) is dropped, so the columns equal the offline ones.
        """
        Ts = np.stack(self._poses)
        cols = motion_history_image(
            Ts,
            self.config.height_m,
            self.config.standing_cam_m,
            a=self.mhi_config.a,
            m=self.mhi_config.m,
            c=self.mhi_config.c,
        )
        if len(self._poses) == self._poses.maxlen:
            cols = cols[:, 1:]
        return mhi_windows(cols, self.window)[-1]

    def step(self, image: Any, T_world_cam: Any, timestamp_s: float) -> EgoPose:
        """Estimate the pose at one frame.

        Args:
            image: ``(H, W, 3)`` RGB, ``uint8`` or float in [0, 1], at the run camera's size.
            T_world_cam: ``(4, 4)`` tracked camera pose (our world convention: +y up, floor at
                ``y = 0``, metres), or ``None`` when the tracker has no pose.
            timestamp_s: the frame time; must increase from frame to frame.

        Returns:
            The :class:`EgoPose` (``status`` says whether it is usable; module docstring).

        Raises:
            ValueError: bad image (shape, dtype, range), a pose that is not 4×4, a timestamp
                that is not finite or does not increase.
        """
        self.last_timings_s = {}
        t_start = time.perf_counter()
        t = self._check_timestamp(timestamp_s)
        T = None
        if T_world_cam is not None:
            T = np.asarray(T_world_cam, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"T_world_cam must be (4, 4), got shape {T.shape}")
        with self._timed("image"):
            rgb = image_to_tensor(image, self.camera.height, self.camera.width)
        self._last_t = t
        status = self._classify(T, t)
        if status == "tracking_lost":
            self.last_timings_s["total"] = time.perf_counter() - t_start
            return _lost_pose(t)
        assert T is not None
        with torch.inference_mode():
            pose = self._estimate(rgb.to(self.device), T, t, status)
        self.last_timings_s["total"] = time.perf_counter() - t_start
        return pose

    def _estimate(self, rgb: Tensor, T: np.ndarray, t: float, status: str) -> EgoPose:
        cfg = self.cfg1
        mask = shape_input = None
        if self.image_px is not None:
            with self._timed("shape_net"):
                logits = self.backend.shape_logits(resize_rgb(rgb, self.image_px))
                mask = logits[:, 0] > 0.0
                if cfg.uses_shape:
                    shape_input = mask_to_shape_input(mask, cfg.mask_size)
        mhi = None
        if cfg.uses_motion:
            with self._timed("mhi"):
                window = self.current_mhi().astype(np.float32)
                mhi = torch.from_numpy(window)[None].to(self.device)
        with self._timed("stage1"):
            kp, f, u, mf, self._hidden = self.backend.stage1(mhi, shape_input, self._hidden)
        with self._timed("pose_volume"):
            R, p = camera_pose_from_head(kp[:, _HEAD], f, u, self.nets.head_to_camera_m)
            if self.has_stage2:
                assert mask is not None
                volume = pose_volume(
                    mask,
                    R,
                    p,
                    self.mask_camera,
                    size=cfg.volume_size,
                    extent_m=cfg.volume_extent_m,
                )
        if self.has_stage2:
            with self._timed("stage2"):
                kp = self.backend.stage2(volume[:, None], mf, kp)
        with self._timed("reposition"):
            kp_body = kp[0].double().cpu().numpy()
            R_np = R[0].double().cpu().numpy()
            p_np = p[0].double().cpu().numpy()
            kp_world, T_world_body = reposition_to_world(kp_body, R_np, p_np, T)
            p_cam = (kp_world - T[:3, 3]) @ T[:3, :3]
            _, in_view = self.camera.project(p_cam)
        return EgoPose(
            timestamp_s=t,
            keypoints_body_m=kp_body,
            f_body=R_np[:, 2].copy(),
            u_body=-R_np[:, 1],
            keypoints_world_m=kp_world,
            T_world_body=T_world_body,
            in_view=np.asarray(in_view, bool),
            valid=status == "ok",
            status=status,
            window_frames=self._window_frames,
            mask=None if mask is None else mask[0].cpu().numpy(),
        )

    def run(
        self,
        images: Any,
        Ts_world_cam: Any,
        timestamps_s: Any,
        *,
        on_pose: Callable[[EgoPose], None] | None = None,
    ) -> list[EgoPose]:
        """:meth:`step` over a sequence (from the current state); returns every pose."""
        out = []
        for image, T, ts in zip(images, Ts_world_cam, timestamps_s, strict=True):
            pose = self.step(image, T, float(ts))
            if on_pose is not None:
                on_pose(pose)
            out.append(pose)
        return out


def _lost_pose(t: float) -> EgoPose:
    nan3 = np.full(3, np.nan)
    nan_kp = np.full((NUM_KEYPOINTS, 3), np.nan)
    return EgoPose(
        timestamp_s=t,
        keypoints_body_m=nan_kp,
        f_body=nan3,
        u_body=nan3.copy(),
        keypoints_world_m=nan_kp.copy(),
        T_world_body=np.full((4, 4), np.nan),
        in_view=np.zeros(NUM_KEYPOINTS, bool),
        valid=False,
        status="tracking_lost",
        window_frames=0,
        mask=None,
    )
