"""The pose volume (paper 3.3) and the camera pose given by a head pose.

Geometry conventions (body-local frame, OpenCV camera frame ``z_cam = f``, ``y_cam = -u``,
``x_cam = f x u``, pixel centres at integer coordinates): docs/conventions.md.

Design
------
**Camera from head.** Stage 1 predicts the body keypoints and the head vectors ``f`` and ``u`` in
the body-local frame; stage 2 and the consistency loss need the camera that would see the body
from that head. :func:`camera_pose_from_head` builds it: the axes from ``f`` and ``u``
(``u`` re-orthogonalised against ``f``, Gram-Schmidt, so ``z_cam`` is exactly ``f``), the origin
at the head keypoint plus a fixed offset ``(lateral, up, forward)`` along ``(u x f, u, f)``
(``u x f`` is the wearer's left). :func:`head_to_camera_offsets_m` is its inverse on ground
truth: the offset per frame from a dataset's keypoints in both frames, which the training code
averages and stores in its run config.

:data:`HEAD_TO_CAMERA_M` is the default offset. The ``head`` keypoint is the skeleton's head
joint, the head's pivot, which ``egopose.skeleton.height.HEAD_TOP_RATIO`` puts
``0.09 H`` below the vertex for rigs without a trusted head-top joint (both shared BVH rigs); the
head rig (``egopose.camera.rig.HeadRigConfig``) puts the camera ``eye_below_vertex_m = 0.115`` m
below the vertex and ``eye_forward_m = 0.085`` m in front of the head's vertical axis, centred
between the eyes. At the 1.70 m reference height that gives
``(0, 0.09 * 1.70 - 0.115, 0.085) = (0, 0.038, 0.085)`` m. (The procedural motion source has its
own skeleton with the pivot at 0.88 H, so its offset is about ``(0, 0.09, 0.085)``; measure a
dataset's with :func:`head_to_camera_offsets_m` rather than trusting the default.)

**Pose volume.** :func:`pose_volume` back-projects a foreground mask into a cube of voxels in the
body-local frame: a voxel is 1 when its centre projects (``FisheyeCamera.project``) to a valid
pixel (inside the field of view and the image) whose nearest pixel is foreground, else 0. So
the volume is the silhouette's visual cone cut by the cube, and everything outside the field of
view (behind a 180° lens) is 0. The camera moves every frame, so there is no voxel-to-pixel table
to cache: each call projects ``B * size**3`` points (68,921 per frame at 41³) in one batched
torch expression (the voxel centres are made once per grid; the projection is
``FisheyeCamera.project_no_grad``, one ``atan2`` per voxel).

Voxel grid: ``size`` centres per axis at ``centre + (i - (size - 1)/2) * extent_m/(size - 1)``,
``i = 0..size-1``, i.e. evenly from ``centre - extent_m/2`` to ``centre + extent_m/2`` inclusive
(the paper's 2 m and 41 give a 5 cm grid whose middle voxel is the hip centre). The output axes
are ``(B, x, y, z)`` in body axes: ``volume[b, i, j, k]`` is the voxel at
``(x_i, y_j, z_k)``, with ``x`` the wearer's left, ``y`` up and ``z`` forward.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
from jaxtyping import Bool, Float
from torch import Tensor

from egopose.camera.fisheye import FisheyeCamera
from egopose.camera.rig import HeadRigConfig
from egopose.skeleton.height import HEAD_TOP_RATIO, REFERENCE_HEIGHT_M
from egopose.skeleton.keypoints import HEAD

__all__ = [
    "HEAD_TO_CAMERA_M",
    "camera_axes_from_head",
    "camera_pose_from_head",
    "head_to_camera_offsets_m",
    "pose_volume",
    "voxel_centres_body_m",
]

_DEFAULT_RIG = HeadRigConfig()

HEAD_TO_CAMERA_M: tuple[float, float, float] = (
    _DEFAULT_RIG.eye_lateral_m,
    round(HEAD_TOP_RATIO * REFERENCE_HEIGHT_M - _DEFAULT_RIG.eye_below_vertex_m, 6),
    _DEFAULT_RIG.eye_forward_m,
)
"""Default camera origin relative to the head keypoint, ``(lateral, up, forward)`` in metres
along ``(u x f, u, f)``: ``(0, 0.038, 0.085)`` (derivation in the module docstring)."""

# Guards the normalisations of f and of u's component orthogonal to f against division by zero;
# far below any real vector length, so it does not bias values.
_EPS = 1e-12


def _unit(v: Tensor) -> Tensor:
    return v / torch.sqrt((v * v).sum(dim=-1, keepdim=True) + _EPS * _EPS)


def _check_vectors(name: str, v: Tensor, batch: int | None = None) -> None:
    if v.ndim != 2 or v.shape[-1] != 3 or (batch is not None and v.shape[0] != batch):
        want = "(B, 3)" if batch is None else f"({batch}, 3)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(v.shape)}")


def camera_axes_from_head(
    f: Float[Tensor, "*b 3"], u: Float[Tensor, "*b 3"]
) -> Float[Tensor, "*b 3 3"]:
    """The camera's axes as the columns of a rotation, from head vectors in any frame:
    ``z_cam = f/‖f‖``, ``y_cam = −u⊥/‖u⊥‖`` with ``u⊥ = u − (u·z_cam) z_cam`` (Gram–Schmidt,
    ``f`` kept), ``x_cam = y_cam × z_cam``. Differentiable; ``f`` and ``u`` need not be unit or
    orthogonal, only not parallel. The one place this frame is built (stage 2's pose volume and
    stage 1's attitude snap use it)."""
    z = _unit(f)
    y = -_unit(u - (u * z).sum(dim=-1, keepdim=True) * z)
    return torch.stack([torch.linalg.cross(y, z, dim=-1), y, z], dim=-1)


def camera_pose_from_head(
    head_kp_body: Float[Tensor, "b 3"],
    f_body: Float[Tensor, "b 3"],
    u_body: Float[Tensor, "b 3"],
    head_to_camera_m: Sequence[float] | Tensor = HEAD_TO_CAMERA_M,
) -> tuple[Float[Tensor, "b 3 3"], Float[Tensor, "b 3"]]:
    """The camera frame in the body-local frame given by a (predicted) head pose.

    ``z_cam = f/‖f‖``; ``y_cam = -u⊥/‖u⊥‖`` with ``u⊥ = u - (u·z_cam) z_cam``;
    ``x_cam = y_cam x z_cam``; origin ``head + lateral·(u⊥ x f) + up·u⊥ + forward·f``
    (unit vectors). Differentiable in all inputs; ``f`` and ``u`` need not be unit or orthogonal.

    Args:
        head_kp_body: the head keypoint in the body-local frame (m).
        f_body: facing vector in the body-local frame.
        u_body: head up vector in the body-local frame.
        head_to_camera_m: ``(lateral, up, forward)`` offset (m), shape ``(3,)`` or ``(B, 3)``;
            ``lateral`` is towards the wearer's left.

    Returns:
        ``(R_body_cam, p_body_cam)``: the rotation whose columns are the camera axes in the body
        frame, and the camera origin in the body frame, so ``p_cam = R_body_camᵀ (p_body - p)``.

    Example:
        >>> R, p = camera_pose_from_head(
        ...     torch.zeros(1, 3), torch.tensor([[0.0, 0, 1]]), torch.tensor([[0.0, 1, 0]])
        ... )
        >>> R[0].diagonal().tolist(), [round(v, 3) for v in p[0].tolist()]
        ([-1.0, -1.0, 1.0], [0.0, 0.038, 0.085])
    """
    _check_vectors("head_kp_body", head_kp_body)
    batch = head_kp_body.shape[0]
    _check_vectors("f_body", f_body, batch)
    _check_vectors("u_body", u_body, batch)
    offset = torch.as_tensor(head_to_camera_m, dtype=head_kp_body.dtype, device=head_kp_body.device)
    if offset.shape not in ((3,), (batch, 3)):
        raise ValueError(
            f"head_to_camera_m must have shape (3,) or ({batch}, 3), got {tuple(offset.shape)}"
        )
    R_body_cam = camera_axes_from_head(f_body, u_body)
    f, u = R_body_cam[..., 2], -R_body_cam[..., 1]
    left = -R_body_cam[..., 0]  # u x f
    offset = offset.expand(batch, 3)
    p_body_cam = head_kp_body + offset[:, 0:1] * left + offset[:, 1:2] * u + offset[:, 2:3] * f
    return R_body_cam, p_body_cam


def head_to_camera_offsets_m(
    keypoints_body_m: Float[Tensor, "b 17 3"],
    keypoints_cam_m: Float[Tensor, "b 17 3"],
    f_body: Float[Tensor, "b 3"],
    u_body: Float[Tensor, "b 3"],
) -> Float[Tensor, "b 3"]:
    """The ``(lateral, up, forward)`` camera offset of ground-truth frames (inverse of
    :func:`camera_pose_from_head`).

    The camera origin in the body frame is ``p = k_body - R_body_cam k_cam`` for every keypoint
    ``k`` (averaged over the 17 to damp float32 storage round-off); its offset from the head
    keypoint is then expressed along ``(u x f, u, f)``.

    Args:
        keypoints_body_m: keypoints in the body-local frame (a dataset's ``keypoints_body_m``).
        keypoints_cam_m: the same keypoints in the camera frame (``keypoints_cam_m``).
        f_body: the camera's forward axis in the body frame (``f_body``).
        u_body: the camera's up axis in the body frame (``u_body``).

    Returns:
        Per-frame offsets (m); their mean over a dataset is the ``head_to_camera_m`` to train with.
    """
    for name, kp in (("keypoints_body_m", keypoints_body_m), ("keypoints_cam_m", keypoints_cam_m)):
        if kp.ndim != 3 or kp.shape[-1] != 3 or kp.shape[0] != keypoints_body_m.shape[0]:
            raise ValueError(f"{name} must have shape (B, K, 3), got {tuple(kp.shape)}")
    if keypoints_cam_m.shape != keypoints_body_m.shape:
        raise ValueError(
            f"keypoints_cam_m has shape {tuple(keypoints_cam_m.shape)}, keypoints_body_m "
            f"{tuple(keypoints_body_m.shape)}; they must match"
        )
    zero = torch.zeros(3, dtype=keypoints_body_m.dtype, device=keypoints_body_m.device)
    R_body_cam, _ = camera_pose_from_head(keypoints_body_m[:, HEAD], f_body, u_body, zero)
    p_body_cam = (keypoints_body_m - keypoints_cam_m @ R_body_cam.transpose(-1, -2)).mean(dim=1)
    d = p_body_cam - keypoints_body_m[:, HEAD]
    # Columns of R_body_cam are (x_cam, -u, f) and u x f = -x_cam.
    return torch.stack(
        [
            -(d * R_body_cam[..., 0]).sum(-1),
            -(d * R_body_cam[..., 1]).sum(-1),
            (d * R_body_cam[..., 2]).sum(-1),
        ],
        dim=-1,
    )


def voxel_centres_body_m(
    size: int = 41,
    extent_m: float = 2.0,
    centre_body_m: Sequence[float] = (0.0, 0.0, 0.0),
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Float[Tensor, "size size size 3"]:
    """Voxel centres ``(size, size, size, 3)`` in the body-local frame, axes ``(x, y, z)``.

    ``[i, j, k] = centre + (i, j, k) * extent_m/(size - 1) - extent_m/2`` (see the module
    docstring); ``size = 1`` gives the centre alone.
    """
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"size must be a positive integer, got {size!r}")
    if not (extent_m > 0 and torch.isfinite(torch.tensor(float(extent_m)))):
        raise ValueError(f"extent_m must be positive and finite, got {extent_m!r}")
    centre = torch.as_tensor(centre_body_m, dtype=dtype, device=device)
    if centre.shape != (3,):
        raise ValueError(f"centre_body_m must hold 3 numbers, got {centre_body_m!r}")
    if size == 1:
        axis = torch.zeros(1, dtype=dtype, device=device)
    else:
        axis = torch.linspace(-extent_m / 2.0, extent_m / 2.0, size, dtype=dtype, device=device)
    grid = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1)
    return grid + centre


@functools.lru_cache(maxsize=8)
def _voxels(
    size: int, extent_m: float, centre: tuple[float, ...], dtype: torch.dtype, device: torch.device
) -> Tensor:
    """:func:`voxel_centres_body_m` flattened to ``(1, size³, 3)``, made once per grid (read
    only: every caller only reads it)."""
    return voxel_centres_body_m(size, extent_m, centre, dtype=dtype, device=device).reshape(
        1, -1, 3
    )


def pose_volume(
    mask: Bool[Tensor, "b h w"] | Float[Tensor, "b h w"],
    R_body_cam: Float[Tensor, "b 3 3"],
    p_body_cam: Float[Tensor, "b 3"],
    camera: FisheyeCamera,
    *,
    size: int = 41,
    extent_m: float = 2.0,
    centre_body_m: Sequence[float] = (0.0, 0.0, 0.0),
) -> Float[Tensor, "b size size size"]:
    """Back-project a foreground mask into a voxel cube in the body-local frame (paper 3.3).

    Args:
        mask: foreground per pixel, bool or float (foreground where ``> 0.5``), ``(B, H, W)``
            with ``(H, W) = (camera.height, camera.width)``.
        R_body_cam: camera axes in the body frame (from :func:`camera_pose_from_head`).
        p_body_cam: camera origin in the body frame (m).
        camera: the fisheye the mask was seen with.
        size: voxels per axis.
        extent_m: side of the cube (m), from the first to the last voxel centre.
        centre_body_m: the cube's centre in the body frame (m); default the hip centre.

    Returns:
        ``(B, size, size, size)`` in ``R_body_cam``'s float dtype, 1.0 where the voxel centre
        projects validly onto a foreground pixel (nearest pixel centre), else 0.0. Axes
        ``(B, x, y, z)``; not differentiable (a binary input feature).

    Example:
        >>> cam = FisheyeCamera.from_fov(64, 64, 180.0)
        >>> R, p = camera_pose_from_head(
        ...     torch.zeros(1, 3), torch.tensor([[0.0, 0, 1]]), torch.tensor([[0.0, 1, 0]])
        ... )
        >>> vol = pose_volume(torch.ones(1, 64, 64, dtype=torch.bool), R, p, cam)
        >>> vol.shape, float(vol[0, 20, 20, 40]), float(vol[0, 20, 20, 0])  # ahead / behind
        (torch.Size([1, 41, 41, 41]), 1.0, 0.0)
    """
    if mask.ndim != 3:
        raise ValueError(f"mask must have shape (B, H, W), got {tuple(mask.shape)}")
    batch, height, width = mask.shape
    if (height, width) != (camera.height, camera.width):
        raise ValueError(
            f"mask is {height}x{width} (HxW) but camera is {camera.height}x{camera.width}; "
            "pass camera.scaled(W, H) for a resampled mask"
        )
    if R_body_cam.shape != (batch, 3, 3):
        raise ValueError(
            f"R_body_cam must have shape ({batch}, 3, 3), got {tuple(R_body_cam.shape)}"
        )
    _check_vectors("p_body_cam", p_body_cam, batch)
    if not R_body_cam.is_floating_point():
        raise ValueError(f"R_body_cam must be floating point, got {R_body_cam.dtype}")
    with torch.no_grad():
        R = R_body_cam.detach()
        p = p_body_cam.detach().to(R.dtype)
        voxels = _voxels(size, float(extent_m), tuple(map(float, centre_body_m)), R.dtype, R.device)
        # p_cam = Rᵀ (p_body - p), as three contiguous coordinate rows: Rᵀ (Vᵀ - p).
        p_cam = R.transpose(1, 2) @ (voxels.transpose(1, 2) - p[:, :, None])
        u, v, valid = camera.project_coords_no_grad(p_cam[:, 0], p_cam[:, 1], p_cam[:, 2])
        # Nearest pixel centre (integers); valid pixels lie in [-0.5, W - 0.5], so clamp the edge.
        col = u.add_(0.5).floor_().clamp_(0, width - 1)
        row = v.add_(0.5).floor_().clamp_(0, height - 1)
        index = row.mul_(width).add_(col).long()
        foreground = mask.detach().to(R.device)
        foreground = foreground if foreground.dtype == torch.bool else foreground > 0.5
        flat = foreground.reshape(batch, height * width)
        hit = torch.gather(flat, 1, index) & valid
        return hit.to(R.dtype).reshape(batch, size, size, size)
