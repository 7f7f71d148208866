"""The motion history image (paper 3.2.1): a pure function of the camera's poses.

Design. One column per frame, 13 rows (docs/conventions.md, "Motion history image"):

* rows 0-8, ``vec(R_t - I)`` row-major, with ``R_t = R_cam(t-1)_cam(t)`` the rotation of frame
  ``t`` seen from frame ``t-1``;
* rows 9-11, ``a * d̂_t``: the camera's displacement from ``t-1`` to ``t`` expressed in the camera
  frame at ``t-1`` (OpenCV axes: +z forward, +y down, +x right), divided by the wearer's height;
* row 12, ``c * (g_t - m)``: ``g_t`` is the camera's height above the floor (world ``y``; the floor
  is ``y = 0``) divided by the standing camera height, so ``g = 1`` standing.

``R_t`` and ``d_t`` come from :func:`egopose.geometry.relative_transforms`
(``T_{t-1,t} = inv(T_world_cam(t-1)) @ T_world_cam(t)``); frame 0 has ``R = I``, ``d = 0``. Only
frame-to-frame motion and the height above the floor enter, so the image does not change when the
whole trajectory is rotated about the vertical or moved horizontally. The paper's constants are
``a = 15``, ``m = 0.5``, ``c = 0.3``.

The paper's NoHeight ablation (``include_height=False``) keeps all 13 rows and sets the height row
to zero: the motion feature net then has one input shape for every variant and the ablation removes
only the information.

Windows. The network sees ``window`` columns ending at the current frame ``t`` (oldest first,
newest last), so a window never looks into the future. The default window is 30 frames, one
second at 30 fps: that covers about one gait cycle (a stride takes ~1.0-1.2 s) and the whole of a
sit-down or stand-up, while keeping the feature short enough for low latency.

**Before the start** (the one rule, here, for training, evaluation and streaming; docs/
conventions.md, "Windows before the start"): the wearer stood still at the first frame's pose.
The window of frame ``t < window - 1`` starts before the clip; its ``window - 1 - t`` padding
columns have zero rotation and translation rows and the first column's height row, i.e. they are
column 0 repeated (column 0 is itself a standing-still column: there is no motion into the first
frame). :func:`mhi_windows` pads the columns so; :func:`window_frame_indices` is the same rule for
windows of frames (the first frame repeated: the baselines' pose windows and clips, the
``stage1_rnn`` training clips of a sequence shorter than a clip); :func:`padded_window_frames`
counts such frames (the synth report). A clip shorter than the window (HDM05 has 14-frame clips at
30 fps) is used whole, every frame with a padded window; no clip is dropped for being short. The
streaming estimator starts a stream (and restarts it after a reset) the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Int
from numpy.lib.stride_tricks import sliding_window_view

from egopose.geometry import relative_transforms

__all__ = [
    "HEIGHT_ROW",
    "MHI_ROW_LABELS",
    "NUM_MHI_ROWS",
    "ROTATION_ROWS",
    "TRANSLATION_ROWS",
    "MotionHistoryConfig",
    "mhi_windows",
    "motion_history_image",
    "motion_history_windows",
    "padded_window_frames",
    "window_frame_indices",
]

NUM_MHI_ROWS = 13
ROTATION_ROWS = slice(0, 9)
TRANSLATION_ROWS = slice(9, 12)
HEIGHT_ROW = 12
MHI_ROW_LABELS: tuple[str, ...] = (
    *(f"R−I[{i}{j}]" for i in range(3) for j in range(3)),
    "a·d̂x",
    "a·d̂y",
    "a·d̂z",
    "c(g−m)",
)


@dataclass(frozen=True)
class MotionHistoryConfig:
    """How the motion history image is built and windowed.

    Attributes:
        window: columns per window (frames), ending at the current frame. Default 30 = 1 s at
            30 fps (see the module docstring).
        fps: the frame rate the camera poses must have; ``d̂`` is a per-frame displacement, so the
            image's scale depends on it.
        a: translation scale (paper: 15).
        m: height offset (paper: 0.5).
        c: height scale (paper: 0.3).
        include_height: False is the paper's NoHeight variant (the height row is zero).
    """

    window: int = 30
    fps: float = 30.0
    a: float = 15.0
    m: float = 0.5
    c: float = 0.3
    include_height: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.window, int) and self.window >= 1):
            raise ValueError(f"MotionHistoryConfig.window must be an int >= 1, got {self.window!r}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"MotionHistoryConfig.fps must be positive, got {self.fps}")
        for name in ("a", "c"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MotionHistoryConfig.{name} must be positive, got {value}")
        if not math.isfinite(self.m):
            raise ValueError(f"MotionHistoryConfig.m must be finite, got {self.m}")

    @property
    def window_s(self) -> float:
        return self.window / self.fps


def motion_history_image(
    Ts_world_cam: Float[np.ndarray, "n 4 4"],
    height_m: float,
    standing_cam_height_m: float,
    *,
    a: float = 15.0,
    m: float = 0.5,
    c: float = 0.3,
    include_height: bool = True,
) -> Float[np.ndarray, "13 n"]:
    """Motion history columns of a camera trajectory.

    Args:
        Ts_world_cam: ``(N, 4, 4)`` camera poses (world +y up, floor at ``y = 0``).
        height_m: the wearer's standing height (normalises the displacement).
        standing_cam_height_m: the camera's height when the wearer stands (normalises the height).
        a, m, c: the paper's scales (15, 0.5, 0.3).
        include_height: False zeroes the height row (NoHeight variant; still 13 rows).

    Returns:
        ``(13, N)`` float64 columns, oldest first.

    Example:
        A camera standing still at its standing height gives zero rows 0-11 and
        ``c * (1 - m) = 0.15`` in row 12.
    """
    Ts = np.asarray(Ts_world_cam, dtype=np.float64)
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4) or Ts.shape[0] < 1:
        raise ValueError(f"Ts_world_cam has shape {Ts.shape}, want (N, 4, 4) with N >= 1")
    if not (math.isfinite(height_m) and height_m > 0):
        raise ValueError(f"height_m must be positive, got {height_m}")
    if not (math.isfinite(standing_cam_height_m) and standing_cam_height_m > 0):
        raise ValueError(f"standing_cam_height_m must be positive, got {standing_cam_height_m}")
    N = Ts.shape[0]
    rel = relative_transforms(Ts)
    out = np.empty((NUM_MHI_ROWS, N))
    out[ROTATION_ROWS] = (rel[:, :3, :3] - np.eye(3)).reshape(N, 9).T
    out[TRANSLATION_ROWS] = a * (rel[:, :3, 3] / height_m).T
    if include_height:
        g = Ts[:, 1, 3] / standing_cam_height_m
        out[HEIGHT_ROW] = c * (g - m)
    else:
        out[HEIGHT_ROW] = 0.0
    return out


def mhi_windows(columns: Float[np.ndarray, "13 n"], window: int) -> Float[np.ndarray, "n 13 w"]:
    """Causal windows over motion history columns.

    Args:
        columns: ``(13, N)`` from :func:`motion_history_image`.
        window: columns per window (>= 1).

    Returns:
        ``(N, 13, window)``: entry ``t`` holds columns ``t - window + 1 .. t`` (the last column is
        frame ``t``). Columns before frame 0 are "standing still at the first frame's height":
        zero rows 0-11 and row 12 copied from column 0.
    """
    columns = np.asarray(columns, dtype=np.float64)
    if columns.ndim != 2 or columns.shape[0] != NUM_MHI_ROWS or columns.shape[1] < 1:
        raise ValueError(f"columns has shape {columns.shape}, want ({NUM_MHI_ROWS}, N) with N >= 1")
    if not (isinstance(window, int | np.integer) and window >= 1):
        raise ValueError(f"window must be an int >= 1, got {window!r}")
    pad = np.zeros((NUM_MHI_ROWS, window - 1))
    pad[HEIGHT_ROW] = columns[HEIGHT_ROW, 0]
    padded = np.concatenate([pad, columns], axis=1)
    windows = sliding_window_view(padded, window, axis=1)  # (13, N, window)
    out = np.ascontiguousarray(np.moveaxis(windows, 1, 0))
    assert out.shape == (columns.shape[1], NUM_MHI_ROWS, window)
    return out


def window_frame_indices(
    frames: Int[np.ndarray, " n"], first_frame: Int[np.ndarray, " n"], length: int
) -> Int[np.ndarray, "n length"]:
    """Indices of the ``length`` frames ending at each of ``frames`` (oldest first), clamped to
    the sequence's first frame ``first_frame``: that frame repeats before the start (the wearer
    stood still, the rule of :func:`mhi_windows`).

    Example:
        >>> window_frame_indices(np.array([5, 1]), np.array([3, 0]), 4).tolist()
        [[3, 3, 4, 5], [0, 0, 0, 1]]
    """
    if length < 1:
        raise ValueError(f"window length must be >= 1, got {length}")
    frames = np.asarray(frames, dtype=np.int64)
    offsets = np.arange(-length + 1, 1, dtype=np.int64)
    return np.maximum(frames[:, None] + offsets[None, :], np.asarray(first_frame)[:, None])


def padded_window_frames(num_frames: int, window: int) -> int:
    """How many frames of a ``num_frames``-frame sequence have a ``window`` that starts before
    the sequence (frames ``t < window - 1``, padded by :func:`mhi_windows`).

    Example:
        >>> padded_window_frames(14, 30), padded_window_frames(100, 30)
        (14, 29)
    """
    if num_frames < 0 or window < 1:
        raise ValueError(f"want num_frames >= 0 and window >= 1, got {num_frames}, {window}")
    return min(int(num_frames), int(window) - 1)


def motion_history_windows(
    Ts_world_cam: Float[np.ndarray, "n 4 4"],
    height_m: float,
    standing_cam_height_m: float,
    config: MotionHistoryConfig | None = None,
    *,
    fps: float | None = None,
) -> Float[np.ndarray, "n 13 w"]:
    """:func:`motion_history_image` then :func:`mhi_windows`, with the settings of ``config``.

    Args:
        Ts_world_cam: ``(N, 4, 4)`` camera poses.
        height_m: the wearer's standing height.
        standing_cam_height_m: the camera's standing height.
        config: defaults to :class:`MotionHistoryConfig()`.
        fps: the trajectory's frame rate; when given it must equal ``config.fps``.

    Returns:
        ``(N, 13, config.window)``.
    """
    config = MotionHistoryConfig() if config is None else config
    if fps is not None and not math.isclose(fps, config.fps, rel_tol=1e-6):
        raise ValueError(
            f"trajectory fps={fps} differs from MotionHistoryConfig.fps={config.fps}; "
            "resample the poses first"
        )
    columns = motion_history_image(
        Ts_world_cam,
        height_m,
        standing_cam_height_m,
        a=config.a,
        m=config.m,
        c=config.c,
        include_height=config.include_height,
    )
    return mhi_windows(columns, config.window)
