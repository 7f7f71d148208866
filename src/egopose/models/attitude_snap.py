"""Head vectors snapped to gravity: the head pose nearest to stage 1's whose pitch and roll are
those the attitude input gives (beyond the paper; ``ModelConfig.attitude_snap``).

Why. The body-local frame is only rotated about the vertical (docs/conventions.md), so its
``+y`` is world up, and the head vectors are the camera's axes in it: ``f = z_cam`` and
``u = −y_cam`` (:mod:`egopose.camera.rig`). The attitude rows give gravity in the camera frame,
``ĝ`` (:mod:`egopose.features.attitude`), so the ``y`` components of the camera's three axes in
the body frame are known exactly: they are ``−ĝ``. Of the head's three rotational degrees of
freedom against the body only the yaw is unknown. Stage 1's heads predict all three; this maps
their prediction to the nearest rotation that has the known pitch and roll, so the head error
that is left is the yaw's alone.

How. With ``R̂ = [x̂ ŷ ẑ]`` (the camera's axes in the body frame, from the predicted ``f``, ``u``:
``ẑ = f/|f|``, ``ŷ = −u`` made orthogonal to ``ẑ`` and unit, ``x̂ = ŷ × ẑ``) and ``R₀`` any rotation
whose row 1 is ``−ĝᵀ``, every rotation with that row is ``R_y(ψ) R₀``. The nearest to ``R̂`` in the
Frobenius norm maximises ``tr(R_y(ψ) R₀ R̂ᵀ)``, which for ``M = R₀ R̂ᵀ`` is
``cos ψ (M₀₀ + M₂₂) + sin ψ (M₂₀ − M₀₂) + M₁₁``: ``(cos ψ, sin ψ)`` is the unit vector along
``(M₀₀ + M₂₂, M₂₀ − M₀₂)``. No trigonometric function is evaluated (the ONNX export has none to
map), and the map is differentiable, so stage 1 is trained through it.
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor
from torch.nn.functional import normalize

from egopose.features.pose_volume import camera_axes_from_head

__all__ = ["snap_head_to_gravity"]

_EPS = 1e-8


def _level_basis(down: Float[Tensor, "*b 3"]) -> Float[Tensor, "*b 3 3"]:
    """A rotation ``R₀`` whose row 1 is ``−down`` (rows: unit, orthogonal, right-handed)."""
    r1 = -down
    # A helper axis not parallel to r1: the camera's z, or its x when r1 is (nearly) along z.
    along_z = r1[..., 2:3].abs() > 0.9
    helper = torch.where(
        along_z,
        torch.tensor([1.0, 0.0, 0.0], dtype=r1.dtype, device=r1.device),
        torch.tensor([0.0, 0.0, 1.0], dtype=r1.dtype, device=r1.device),
    )
    r0 = normalize(torch.linalg.cross(r1, helper), dim=-1, eps=_EPS)
    r2 = torch.linalg.cross(r0, r1)
    return torch.stack((r0, r1, r2), dim=-2)


def snap_head_to_gravity(
    f: Float[Tensor, "*b 3"], u: Float[Tensor, "*b 3"], gravity_cam: Float[Tensor, "*b 3"]
) -> tuple[Float[Tensor, "*b 3"], Float[Tensor, "*b 3"]]:
    """The unit head vectors nearest to ``(f, u)`` whose pitch and roll match ``gravity_cam``.

    Args:
        f: predicted facing vectors, body-local frame (any length, not parallel to ``u``).
        u: predicted up vectors, body-local frame.
        gravity_cam: gravity's direction in the camera frame (OpenCV axes; the attitude rows,
            :mod:`egopose.features.attitude`; normalised here).

    Returns:
        ``(f, u)``, unit and orthogonal, with ``f_y = −ĝ_z`` and ``u_y = ĝ_y`` exactly (the
        camera's axes' heights in a frame whose ``y`` is up), and the heading of the predicted
        pose kept (module docstring). A prediction that already satisfies that comes back as
        it was (normalised).
    """
    R_hat = camera_axes_from_head(f, u)  # columns: the camera's axes in the body frame
    R0 = _level_basis(normalize(gravity_cam, dim=-1, eps=_EPS))
    M = R0 @ R_hat.transpose(-1, -2)
    cs = normalize(
        torch.stack((M[..., 0, 0] + M[..., 2, 2], M[..., 2, 0] - M[..., 0, 2]), dim=-1),
        dim=-1,
        eps=_EPS,
    )
    c, s = cs[..., 0:1], cs[..., 1:2]
    # R = R_y(ψ) R₀; its columns 2 and 1 are f and −u. Row by row: R_y's rows are
    # (c, 0, s), (0, 1, 0), (−s, 0, c).
    r0 = c * R0[..., 0, :] + s * R0[..., 2, :]
    r2 = -s * R0[..., 0, :] + c * R0[..., 2, :]
    R = torch.stack((r0, R0[..., 1, :], r2), dim=-2)
    return R[..., :, 2], -R[..., :, 1]
