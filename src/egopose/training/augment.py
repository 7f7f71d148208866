"""Left/right mirroring of a training frame, derived once and applied consistently to every field.

Geometry conventions: docs/conventions.md (body-local frame faces +z with +x the wearer's left;
OpenCV camera frame ``z_cam = f``, ``y_cam = -u``, ``x_cam = f × u``; pixel centres at integers).

The mirror. Reflect the whole scene (body and camera) in the body's sagittal plane,
``M = diag(-1, 1, 1)`` in the body-local frame. A reflected frame is left-handed, so the mirrored
*camera* is not ``M R_body_cam`` but the right-handed frame the head vectors define after the
mirror: with ``f' = M f`` and ``u' = M u``, ``x_cam' = f' × u' = det(M) M (f × u) = -M x_cam``, so

    R_body_cam' = M R_body_cam S,   S = diag(-1, 1, 1) (in camera axes),

and a point seen at ``p_cam`` is seen at ``S p_cam`` after the mirror: the camera image is flipped
horizontally about the principal point (``u' = 2 c_x - u``, ``v' = v``). The same holds in the
world for any vertical mirror plane (``T_world_cam' = M_w T_world_cam S``), so the motion history
image (docs/conventions.md) changes as follows. The relative motion
``T_{t-1,t}' = inv(T'_{t-1}) T'_t = S T_{t-1,t} S`` (``M_w² = I``) gives

* ``R' - I = S (R - I) S``: entry ``(i, j)`` times ``s_i s_j`` with ``s = (-1, 1, 1)``, i.e. the
  row-major sign pattern ``[+ - -; - + +; - + +]`` on rows 0-8;
* ``d̂' = S d̂``: rows 9-11 times ``(-1, +1, +1)``;
* the height row (world ``y``) is unchanged;
* the attitude rows (gravity in the camera frame, :mod:`egopose.features.attitude`), when the
  window has them: ``ĝ' = S R_world_camᵀ M_w g = S ĝ`` (a vertical mirror keeps gravity), rows
  13-15 times ``(-1, +1, +1)``.

Keypoints swap their ``left_``/``right_`` names and negate ``x`` (both in the body-local frame and
in the camera frame, since ``S`` and ``M`` both negate the first axis); ``f`` and ``u`` negate
``x``; part labels swap their ``left_``/``right_`` names; per-keypoint flags follow their names.
``tests/training/test_augment.py`` checks the motion history pattern against mirroring a camera
trajectory and recomputing the image with :func:`egopose.features.motion_history_image`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from egopose.features.attitude import ATTITUDE_ROWS
from egopose.features.motion_history import HEIGHT_ROW, NUM_MHI_ROWS, ROTATION_ROWS
from egopose.skeleton.keypoints import KEYPOINTS

__all__ = [
    "CAMERA_MIRROR",
    "MHI_MIRROR_SIGNS",
    "MIRRORED_KEYPOINT_ORDER",
    "mirror_flags",
    "mirror_image",
    "mirror_keypoints",
    "mirror_label_map",
    "mirror_labels",
    "mirror_mhi",
    "mirror_name",
    "mirror_trajectory",
    "mirror_uv",
    "mirror_vectors",
]


def mirror_name(name: str) -> str:
    """``left_x`` ↔ ``right_x``; other names map to themselves."""
    if name.startswith("left_"):
        return "right_" + name[len("left_") :]
    if name.startswith("right_"):
        return "left_" + name[len("right_") :]
    return name


MIRRORED_KEYPOINT_ORDER: tuple[int, ...] = tuple(KEYPOINTS.index(mirror_name(k)) for k in KEYPOINTS)
"""Keypoint ``k`` of a mirrored frame is keypoint ``MIRRORED_KEYPOINT_ORDER[k]`` of the original."""

CAMERA_MIRROR = np.diag([-1.0, 1.0, 1.0])
"""``S``: the mirror in camera axes (and, being the same matrix, ``M`` in body axes)."""


def _mhi_signs() -> np.ndarray:
    s = np.diag(CAMERA_MIRROR)
    signs = np.ones(ATTITUDE_ROWS.stop)
    signs[ROTATION_ROWS] = np.outer(s, s).reshape(9)  # S (R - I) S, row-major
    signs[9:12] = s  # S d̂
    signs[HEIGHT_ROW] = 1.0
    signs[ATTITUDE_ROWS] = s  # S ĝ
    return signs


MHI_MIRROR_SIGNS: np.ndarray = _mhi_signs()
"""Per-row factors of the motion history image (and its attitude rows) under the mirror (see
the module docstring); a 13-row window takes the first 13."""
MHI_MIRROR_SIGNS.setflags(write=False)


def mirror_keypoints(keypoints: np.ndarray) -> np.ndarray:
    """``(..., 17, 3)`` keypoints (body-local or camera frame) of the mirrored frame."""
    kp = np.asarray(keypoints)
    if kp.shape[-2:] != (len(KEYPOINTS), 3):
        raise ValueError(f"keypoints have shape {kp.shape}, want (..., {len(KEYPOINTS)}, 3)")
    out = kp[..., MIRRORED_KEYPOINT_ORDER, :].copy()
    out[..., 0] *= -1
    return out


def mirror_vectors(v: np.ndarray) -> np.ndarray:
    """``(..., 3)`` direction vectors (``f``, ``u``, in the body-local frame): ``x`` negated."""
    out = np.array(v, copy=True)
    if out.shape[-1] != 3:
        raise ValueError(f"vectors have shape {out.shape}, want (..., 3)")
    out[..., 0] *= -1
    return out


def mirror_mhi(mhi: np.ndarray) -> np.ndarray:
    """``(..., 13, T)`` motion history (or ``(..., 16, T)`` with the attitude rows) of the
    mirrored trajectory (row signs :data:`MHI_MIRROR_SIGNS`)."""
    m = np.asarray(mhi)
    rows = (NUM_MHI_ROWS, ATTITUDE_ROWS.stop)
    if m.ndim < 2 or m.shape[-2] not in rows:
        raise ValueError(f"motion history has shape {m.shape}, want (..., 13 or 16, T)")
    return m * MHI_MIRROR_SIGNS[: m.shape[-2]].astype(m.dtype)[:, None]


def _check_centred(cx: float, width: int) -> None:
    if abs(cx - (width - 1) / 2.0) > 1e-6:
        raise ValueError(
            f"mirroring flips the image about the principal point; cx={cx} is not the image "
            f"centre {(width - 1) / 2.0} of a {width}-pixel-wide image"
        )


def mirror_image(image: np.ndarray, cx: float, *, channels_last: bool) -> np.ndarray:
    """Flip an image about the principal point's column (``u' = 2 c_x - u``).

    Args:
        image: ``(..., H, W)`` (``channels_last=False``) or ``(..., H, W, C)``.
        cx: the camera's principal point column; must be the image centre ``(W - 1) / 2`` so that
            the flip is an exact pixel permutation.
        channels_last: whether the last axis holds channels.
    """
    axis = -2 if channels_last else -1
    img = np.asarray(image)
    _check_centred(cx, img.shape[axis])
    return np.ascontiguousarray(np.flip(img, axis=axis))


def mirror_uv(uv: np.ndarray, cx: float, *, swap: bool = True) -> np.ndarray:
    """``(..., K, 2)`` keypoint pixels of the mirrored frame: ``u' = 2 c_x - u``, and the rows
    reordered by :data:`MIRRORED_KEYPOINT_ORDER` (``swap=True``, K = 17) or, for the
    ``(..., 2, 2)`` left/right hand pixels, swapped (``swap=True``, K = 2)."""
    out: np.ndarray = np.array(
        uv, dtype=np.float64 if np.asarray(uv).dtype == np.float64 else np.float32
    )
    out[..., 0] = 2.0 * cx - out[..., 0]
    if swap:
        out = mirror_flags(out, axis=-2)
    return out


def mirror_flags(flags: np.ndarray, axis: int = -1) -> np.ndarray:
    """Per-keypoint (size 17) or per-hand (size 2, left/right) values along ``axis``, reordered
    for the mirrored frame."""
    a = np.asarray(flags)
    n = a.shape[axis]
    if n == len(KEYPOINTS):
        return np.take(a, MIRRORED_KEYPOINT_ORDER, axis=axis)
    if n == 2:
        return np.flip(a, axis=axis).copy()
    raise ValueError(f"axis {axis} has size {n}; want {len(KEYPOINTS)} keypoints or 2 hands")


def mirror_label_map(part_names: Sequence[str]) -> np.ndarray:
    """``(L,)`` lookup table: label ``i`` becomes ``table[i]`` in the mirrored image."""
    names = list(part_names)
    return np.array([names.index(mirror_name(n)) for n in names], dtype=np.int64)


def mirror_labels(labels: np.ndarray, part_names: Sequence[str], cx: float) -> np.ndarray:
    """``(..., H, W)`` part labels of the mirrored frame (flipped, left/right parts swapped)."""
    table = mirror_label_map(part_names).astype(np.asarray(labels).dtype)
    return table[mirror_image(labels, cx, channels_last=False)]


def mirror_trajectory(Ts_world_cam: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` camera poses of the scene mirrored in the world plane ``x = 0``:
    ``T' = M_w T S`` (rotation ``M_w R S``, translation ``M_w t``), right-handed again."""
    Ts = np.asarray(Ts_world_cam, dtype=np.float64)
    M = np.diag([-1.0, 1.0, 1.0, 1.0])
    S = np.eye(4)
    S[:3, :3] = CAMERA_MIRROR
    return M @ Ts @ S
