"""The training losses of the paper (3.4): L_d, L_o, L_s, L_c and their weighted sum.

Geometry conventions (body-local frame, OpenCV camera frame, pixel centres at integer
coordinates): docs/conventions.md.

Design
------
Every term is a pure torch function over a batch that returns one value per sample, ``(B,)``;
:func:`total_loss` weights them, averages over the batch and reports each term. Reductions
follow the paper's formulas literally, i.e. **sums**, not means, inside a sample:

* :func:`loss_data` ``L_d = |b - b_g|₁ + |h - h_g|₁``: the L1 norm (sum of absolute values) of
  the flattened 17x3 keypoint error (m) plus that of the 6-vector ``h = (f, u)``. A sum keeps the
  paper's balance with ``α = β = 0.01`` and ``γ = 0.001``: with mean errors of 5 cm per coordinate
  and 0.05 per head component, ``L_d ≈ 51·0.05 + 6·0.05 = 2.85`` while ``γ L_c ≤ 0.001·17·20``.
* :func:`loss_orthogonality` ``L_o = |f·u| + |‖f‖² - 1| + |‖u‖² - 1|``.
* :func:`loss_symmetry` ``L_s = Σ_{(i,j) ∈ P} |l_i - l_j|`` over
  :data:`~egopose.skeleton.keypoints.SYMMETRIC_BONE_PAIRS` (m).
* :func:`loss_consistency` ``L_c = Σ_k min(D(v_k, u_k), q)`` (the paper's
  ``min(D - q, 0) + q``): the predicted keypoints are projected into the camera that the predicted
  head pose defines (:func:`~egopose.features.pose_volume.camera_pose_from_head`), and ``D``, the
  distance (px) to the nearest foreground pixel of the mask, is read there bilinearly, so the
  term pulls keypoints onto the silhouette. A keypoint whose projection is **not valid** (outside
  the field of view or the image, e.g. the head, which is behind the camera, or the feet when
  looking up) contributes **0**: the mask says nothing about where it is, and a keypoint that
  leaves the view is not penalised for it. (Its gradient is 0 either way; 0 rather than ``q``
  makes ground truth score 0 whenever its visible keypoints lie on the mask.) Keypoints with
  ``D ≥ q`` contribute ``q`` and no gradient.

:func:`distance_transform` (exact Euclidean, ``cv2.distanceTransform`` with ``DIST_MASK_PRECISE``)
is computed on the target side and is not differentiable; a mask without foreground gives
``hypot(H, W)`` everywhere, beyond any truncation.

Stages: stage 1 trains body and head (``L_d`` with both parts, ``L_o``, ``L_s``, ``L_c``). Stage 2
fixes the head pose from stage 1 (paper: "the head vector related terms are removed"): ``L_d`` has
the body part only, ``L_o`` is dropped, and ``L_c`` uses stage 1's ``f``/``u`` (detached) with
stage 2's keypoints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float
from torch import Tensor

from egopose.camera.fisheye import FisheyeCamera
from egopose.features.pose_volume import HEAD_TO_CAMERA_M, camera_pose_from_head
from egopose.skeleton.keypoints import (
    HEAD,
    NUM_KEYPOINTS,
    bone_indices,
    symmetric_bone_index_pairs,
)

__all__ = [
    "LossWeights",
    "PoseOutput",
    "PosePrediction",
    "PoseTarget",
    "bone_lengths_m",
    "distance_transform",
    "loss_consistency",
    "loss_data",
    "loss_orthogonality",
    "loss_symmetry",
    "total_loss",
]

_BONES = torch.tensor(bone_indices(), dtype=torch.long)  # (num_bones, 2): parent, child
_SYMMETRIC = torch.tensor(symmetric_bone_index_pairs(), dtype=torch.long)  # (pairs, 2)
# Inside the square root of a bone length: keeps the gradient finite for a zero-length bone
# (1e-24 m², i.e. lengths are biased by < 1e-12 m).
_LENGTH_EPS_SQ = 1e-24


def _check_keypoints(name: str, kp: Tensor) -> None:
    if kp.ndim != 3 or kp.shape[1:] != (NUM_KEYPOINTS, 3):
        raise ValueError(f"{name} must have shape (B, {NUM_KEYPOINTS}, 3), got {tuple(kp.shape)}")


def _check_same(name: str, a: Tensor, ref_name: str, ref: Tensor) -> None:
    if a.shape != ref.shape:
        raise ValueError(f"{name} has shape {tuple(a.shape)} but {ref_name} has {tuple(ref.shape)}")


def _check_vectors(name: str, v: Tensor, batch: int) -> None:
    if v.shape != (batch, 3):
        raise ValueError(f"{name} must have shape ({batch}, 3), got {tuple(v.shape)}")


# --------------------------------------------------------------------------------------------
# the terms
# --------------------------------------------------------------------------------------------


def loss_data(
    kp_pred: Float[Tensor, "b 17 3"],
    kp_gt: Float[Tensor, "b 17 3"],
    f_pred: Float[Tensor, "b 3"] | None = None,
    u_pred: Float[Tensor, "b 3"] | None = None,
    f_gt: Float[Tensor, "b 3"] | None = None,
    u_gt: Float[Tensor, "b 3"] | None = None,
) -> Float[Tensor, " b"]:
    """``L_d = |b - b_g|₁ + |h - h_g|₁`` per sample (sums of absolute values, see module doc).

    Args:
        kp_pred: predicted keypoints in the body-local frame (m).
        kp_gt: ground-truth keypoints (m).
        f_pred, u_pred, f_gt, u_gt: head vectors; give all four for the head part, or none
            (body part only, as in stage 2).

    Returns:
        ``(B,)`` loss per sample.

    Example:
        >>> kp = torch.zeros(1, 17, 3)
        >>> loss_data(kp + 0.01, kp)  # 51 coordinates, 1 cm each
        tensor([0.5100])
    """
    _check_keypoints("kp_pred", kp_pred)
    _check_same("kp_gt", kp_gt, "kp_pred", kp_pred)
    body = (kp_pred - kp_gt).abs().flatten(1).sum(dim=1)
    head = {"f_pred": f_pred, "u_pred": u_pred, "f_gt": f_gt, "u_gt": u_gt}
    given = [name for name, v in head.items() if v is not None]
    if not given:
        return body
    if len(given) != 4:
        missing = sorted(set(head) - set(given))
        raise ValueError(
            f"loss_data needs all of f_pred, u_pred, f_gt, u_gt or none; missing {missing}"
        )
    batch = kp_pred.shape[0]
    for name, v in head.items():
        _check_vectors(name, v, batch)  # type: ignore[arg-type]
    assert f_pred is not None and u_pred is not None and f_gt is not None and u_gt is not None
    return body + (f_pred - f_gt).abs().sum(dim=1) + (u_pred - u_gt).abs().sum(dim=1)


def loss_orthogonality(f: Float[Tensor, "b 3"], u: Float[Tensor, "b 3"]) -> Float[Tensor, " b"]:
    """``L_o = |f·u| + |‖f‖² - 1| + |‖u‖² - 1|`` per sample (0 for orthonormal ``f``, ``u``).

    Example:
        >>> loss_orthogonality(torch.tensor([[2.0, 0, 0]]), torch.tensor([[1.0, 1, 0]]))
        tensor([6.])
    """
    if f.ndim != 2 or f.shape[-1] != 3:
        raise ValueError(f"f must have shape (B, 3), got {tuple(f.shape)}")
    _check_vectors("u", u, f.shape[0])
    dot = (f * u).sum(dim=1)
    return dot.abs() + ((f * f).sum(dim=1) - 1.0).abs() + ((u * u).sum(dim=1) - 1.0).abs()


def bone_lengths_m(kp: Float[Tensor, "b 17 3"]) -> Float[Tensor, "b n_bones"]:
    """Length of every bone of :data:`~egopose.skeleton.keypoints.BONES` (m), in that order."""
    _check_keypoints("kp", kp)
    bones = _BONES.to(kp.device)
    d = kp[:, bones[:, 1]] - kp[:, bones[:, 0]]
    return torch.sqrt((d * d).sum(dim=-1) + _LENGTH_EPS_SQ)


def loss_symmetry(kp: Float[Tensor, "b 17 3"]) -> Float[Tensor, " b"]:
    """``L_s = Σ |l_i - l_j|`` over the symmetric bone pairs (m) per sample.

    Example:
        >>> kp = torch.zeros(1, 17, 3)
        >>> kp[0, keypoint_index("left_wrist"), 0] = 0.30  # left forearm 30 cm, right 0
        >>> loss_symmetry(kp)
        tensor([0.3000])
    """
    lengths = bone_lengths_m(kp)
    pairs = _SYMMETRIC.to(kp.device)
    return (lengths[:, pairs[:, 0]] - lengths[:, pairs[:, 1]]).abs().sum(dim=1)


def distance_transform(
    mask: Bool[Tensor, "b h w"] | Float[Tensor, "b h w"] | np.ndarray,
) -> Float[Tensor, "b h w"]:
    """Euclidean distance (px) from every pixel centre to the nearest foreground pixel centre.

    Exact (``cv2.distanceTransform``, ``DIST_L2``, ``DIST_MASK_PRECISE``); 0 on the foreground.
    Not differentiable: it is computed from the target (or predicted, detached) mask.

    Args:
        mask: ``(B, H, W)`` foreground, bool or float (foreground where ``> 0.5``), torch or numpy.

    Returns:
        float32 ``(B, H, W)`` on the mask's device (CPU for numpy); an image without foreground is
        ``hypot(H, W)`` everywhere (farther than any pixel, so it truncates to ``q``).

    Example:
        >>> m = torch.zeros(1, 1, 5, dtype=torch.bool)
        >>> m[0, 0, 1] = True
        >>> distance_transform(m)
        tensor([[[1., 0., 1., 2., 3.]]])
    """
    device = mask.device if isinstance(mask, Tensor) else torch.device("cpu")
    arr = mask.detach().cpu().numpy() if isinstance(mask, Tensor) else np.asarray(mask)
    if arr.ndim != 3:
        raise ValueError(f"mask must have shape (B, H, W), got {arr.shape}")
    foreground = arr if arr.dtype == np.bool_ else arr > 0.5
    batch, height, width = foreground.shape
    out = np.empty((batch, height, width), dtype=np.float32)
    far = math.hypot(height, width)
    for b in range(batch):
        if not foreground[b].any():
            out[b] = far
            continue
        # cv2 measures the distance of non-zero pixels to the nearest zero pixel.
        background = np.ascontiguousarray(~foreground[b], dtype=np.uint8)
        out[b] = cv2.distanceTransform(background, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return torch.from_numpy(out).to(device)


def loss_consistency(
    kp_body: Float[Tensor, "b 17 3"],
    f_body: Float[Tensor, "b 3"],
    u_body: Float[Tensor, "b 3"],
    dist: Float[Tensor, "b h w"],
    camera: FisheyeCamera,
    *,
    head_to_camera_m: Sequence[float] | Tensor = HEAD_TO_CAMERA_M,
    truncation_px: float = 20.0,
) -> Float[Tensor, " b"]:
    """``L_c = Σ_k min(D(v_k, u_k), q)`` over validly projecting keypoints, per sample (px).

    The camera is :func:`camera_pose_from_head` of the predicted head keypoint and ``f``/``u``;
    keypoint ``k`` projects to ``(u_k, v_k) = camera.project(R_body_camᵀ (k - p_body_cam))``,
    and ``D`` is sampled bilinearly between pixel centres (``grid_sample`` with
    ``align_corners=True``: pixel ``(j, i)`` is grid point ``(2j/(W-1) - 1, 2i/(H-1) - 1)``),
    so ``L_c`` is differentiable in the keypoints and the head pose. Invalid projections
    contribute 0 (module docstring).

    Args:
        kp_body: predicted keypoints in the body-local frame (m).
        f_body, u_body: predicted head vectors in the body-local frame.
        dist: :func:`distance_transform` of the mask, ``(B, camera.height, camera.width)`` (px).
        camera: the fisheye the mask was seen with.
        head_to_camera_m: ``(lateral, up, forward)`` camera offset from the head keypoint (m).
        truncation_px: ``q`` (px, > 0).

    Returns:
        ``(B,)`` in ``[0, 17 q]``.
    """
    _check_keypoints("kp_body", kp_body)
    batch = kp_body.shape[0]
    _check_vectors("f_body", f_body, batch)
    _check_vectors("u_body", u_body, batch)
    if dist.ndim != 3 or dist.shape[0] != batch:
        raise ValueError(f"dist must have shape ({batch}, H, W), got {tuple(dist.shape)}")
    height, width = dist.shape[1:]
    if (height, width) != (camera.height, camera.width):
        raise ValueError(
            f"dist is {height}x{width} (HxW) but camera is {camera.height}x{camera.width}; "
            "compute the distance transform at the camera's resolution"
        )
    if not (math.isfinite(truncation_px) and truncation_px > 0):
        raise ValueError(f"truncation_px must be positive and finite, got {truncation_px!r}")
    R_body_cam, p_body_cam = camera_pose_from_head(
        kp_body[:, HEAD], f_body, u_body, head_to_camera_m
    )
    p_cam = (kp_body - p_body_cam[:, None, :]) @ R_body_cam  # row form of Rᵀ (k - p)
    uv, valid = camera.project(p_cam)
    assert isinstance(uv, Tensor) and isinstance(valid, Tensor)  # tensor in, tensor out
    uv = torch.where(valid[..., None], uv, torch.zeros_like(uv))  # keep the unused branch finite
    scale = uv.new_tensor([2.0 / max(width - 1, 1), 2.0 / max(height - 1, 1)])
    grid = (uv * scale - 1.0)[:, None]  # (B, 1, K, 2)
    sampled = F.grid_sample(
        dist.to(uv.dtype)[:, None],
        grid,
        mode="bilinear",
        padding_mode="border",
        align_corners=True,
    )[:, 0, 0]  # (B, K)
    per_keypoint = torch.where(valid, sampled.clamp(max=truncation_px), torch.zeros_like(sampled))
    return per_keypoint.sum(dim=1)


# --------------------------------------------------------------------------------------------
# the weighted sum
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LossWeights:
    """Weights of the regularisers relative to ``L_d`` (paper: α = β = 0.01, γ = 0.001, q = 20).

    Attributes:
        orthogonality: ``α``, weight of ``L_o``.
        symmetry: ``β``, weight of ``L_s``.
        consistency: ``γ``, weight of ``L_c`` (0 turns it off; it also needs a target mask).
        truncation_px: ``q`` of ``L_c`` (px, for the camera's resolution).
    """

    orthogonality: float = 0.01
    symmetry: float = 0.01
    consistency: float = 0.001
    truncation_px: float = 20.0

    def __post_init__(self) -> None:
        for name in ("orthogonality", "symmetry", "consistency"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"LossWeights.{name} must be finite and >= 0, got {value!r}")
        q = self.truncation_px
        if not (isinstance(q, int | float) and math.isfinite(q) and q > 0):
            raise ValueError(f"LossWeights.truncation_px must be finite and > 0, got {q!r}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LossWeights:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        if unknown := sorted(set(data) - set(cls.__dataclass_fields__)):
            raise ValueError(f"unknown LossWeights field(s): {unknown}")
        return cls(**{k: float(v) for k, v in data.items()})


@runtime_checkable
class PoseOutput(Protocol):
    """What :func:`total_loss` reads from a model output (``models.Stage1Output`` fits)."""

    @property
    def keypoints(self) -> Tensor: ...  # (B, 17, 3) body-local (m)
    @property
    def f(self) -> Tensor | None: ...  # (B, 3)
    @property
    def u(self) -> Tensor | None: ...  # (B, 3)


@dataclass(frozen=True, eq=False)
class PosePrediction:
    """A prediction to score: e.g. stage 2's keypoints with stage 1's head pose.

    Attributes:
        keypoints: ``(B, 17, 3)`` predicted keypoints in the body-local frame (m).
        f, u: ``(B, 3)`` predicted head vectors, or ``None`` (stage 2 without ``L_c``).
    """

    keypoints: Tensor
    f: Tensor | None = None
    u: Tensor | None = None


@dataclass(frozen=True, eq=False)
class PoseTarget:
    """The ground truth a batch is scored against.

    Attributes:
        keypoints_body_m: ``(B, 17, 3)`` keypoints in the body-local frame.
        f_body, u_body: ``(B, 3)`` head (camera) vectors in the body-local frame.
        dist_px: ``(B, H, W)`` :func:`distance_transform` of the mask ``L_c`` checks against, or
            ``None`` (no ``L_c``).
        camera: the fisheye at the mask's resolution (needed with ``dist_px``).
        head_to_camera_m: ``(lateral, up, forward)`` camera offset from the head keypoint (m), the
            dataset's mean (:func:`~egopose.features.pose_volume.head_to_camera_offsets_m`).
    """

    keypoints_body_m: Tensor
    f_body: Tensor
    u_body: Tensor
    dist_px: Tensor | None = None
    camera: FisheyeCamera | None = None
    head_to_camera_m: tuple[float, float, float] = HEAD_TO_CAMERA_M

    def __post_init__(self) -> None:
        _check_keypoints("PoseTarget.keypoints_body_m", self.keypoints_body_m)
        batch = self.keypoints_body_m.shape[0]
        _check_vectors("PoseTarget.f_body", self.f_body, batch)
        _check_vectors("PoseTarget.u_body", self.u_body, batch)
        if self.dist_px is not None and self.camera is None:
            raise ValueError("PoseTarget.dist_px is given but PoseTarget.camera is None")
        if len(self.head_to_camera_m) != 3:
            raise ValueError(
                f"PoseTarget.head_to_camera_m must hold 3 numbers, got {self.head_to_camera_m!r}"
            )

    @classmethod
    def from_batch(
        cls,
        batch: Any,
        camera: FisheyeCamera | None = None,
        *,
        mask: Tensor | None = None,
        head_to_camera_m: Sequence[float] = HEAD_TO_CAMERA_M,
        dtype: torch.dtype = torch.float32,
    ) -> PoseTarget:
        """From a :class:`~egopose.data.SampleBatch`.

        Args:
            batch: the batch (its ``keypoints_body_m``, ``f_body``, ``u_body`` and ``mask``).
            camera: the dataset's camera; ``None`` disables ``L_c``.
            mask: the mask for ``L_c`` (e.g. the shape net's prediction); default ``batch.mask``.
            head_to_camera_m: the dataset's mean camera offset.
            dtype: float dtype of the pose tensors.
        """
        mask = batch.mask if mask is None else mask
        dist = distance_transform(mask) if (camera is not None and mask is not None) else None
        return cls(
            keypoints_body_m=torch.as_tensor(batch.keypoints_body_m).to(dtype),
            f_body=torch.as_tensor(batch.f_body).to(dtype),
            u_body=torch.as_tensor(batch.u_body).to(dtype),
            dist_px=dist,
            camera=camera if dist is not None else None,
            head_to_camera_m=tuple(float(v) for v in head_to_camera_m),  # type: ignore[arg-type]
        )


def total_loss(
    pred: PoseOutput,
    target: PoseTarget,
    weights: LossWeights = LossWeights(),
    *,
    stage: int,
) -> tuple[Tensor, dict[str, float]]:
    """``L = L_d + α L_o + β L_s + γ L_c``, averaged over the batch.

    Stage 1: ``L_d`` over keypoints and head, all four terms (``pred.f``/``pred.u`` required).
    Stage 2: ``L_d`` over keypoints only, no ``L_o``; ``L_c`` uses ``pred.f``/``pred.u`` detached
    (the head is fixed from stage 1). ``L_c`` is computed when ``target.dist_px`` is given and
    ``weights.consistency > 0``.

    Returns:
        ``(loss, terms)``: the scalar loss (differentiable) and the batch means of the unweighted
        terms ``data`` (``data_body``, ``data_head``), ``orthogonality``, ``symmetry``,
        ``consistency`` (those computed) and ``total``, as floats.
    """
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage!r}")
    kp = pred.keypoints
    _check_keypoints("pred.keypoints", kp)
    _check_same("target.keypoints_body_m", target.keypoints_body_m, "pred.keypoints", kp)
    f, u = pred.f, pred.u
    if stage == 1 and (f is None or u is None):
        raise ValueError("stage 1 needs pred.f and pred.u (the head pose)")
    if stage == 2 and f is not None and u is not None:
        f, u = f.detach(), u.detach()

    gt = target.keypoints_body_m.to(kp)
    body = loss_data(kp, gt)
    terms: dict[str, Tensor] = {"data_body": body}
    if stage == 1:
        assert f is not None and u is not None
        data = loss_data(kp, gt, f, u, target.f_body.to(f), target.u_body.to(u))
        terms["data_head"] = (data - body).detach()
        terms["orthogonality"] = loss_orthogonality(f, u)
        loss = data + weights.orthogonality * terms["orthogonality"]
    else:
        data = body
        loss = data
    terms["data"] = data
    terms["symmetry"] = loss_symmetry(kp)
    loss = loss + weights.symmetry * terms["symmetry"]
    if target.dist_px is not None and weights.consistency > 0:
        if f is None or u is None:
            raise ValueError("L_c needs pred.f and pred.u (the head pose that defines the camera)")
        assert target.camera is not None
        terms["consistency"] = loss_consistency(
            kp,
            f,
            u,
            target.dist_px.to(kp.device),
            target.camera,
            head_to_camera_m=target.head_to_camera_m,
            truncation_px=weights.truncation_px,
        )
        loss = loss + weights.consistency * terms["consistency"]
    mean = loss.mean()
    report = {name: float(value.detach().mean()) for name, value in terms.items()}
    report["total"] = float(mean.detach())
    return mean, report
