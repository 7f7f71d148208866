"""Projection: a 3D point or ray in the camera frame to the *angle plane*, and back.

Design: ``m = θ · (x, y)/‖(x, y)‖`` with ``θ = atan2(‖(x, y)‖, z)``. The angle plane stands where
pinhole models use the ``z = 1`` plane; it never divides by ``z``, so rays at and past 90°
off-axis (where a 180° lens sees the wearer's body) map correctly, up to ``θ → π``. Values and
gradients stay finite on the optical axis (series expansions below small thresholds).
Conventions (OpenCV camera frame): docs/conventions.md.
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor

from egopose.camera.arrays import array_boundary, check_last_dim

__all__ = ["equidistant_project", "equidistant_unproject", "ray_theta"]

# Below ρ/z = 1e-3 the projection uses atan(t)/t ≈ 1 − t²/3 + t⁴/5 (error < t⁶/7 ≈ 1e-19):
# this keeps values and gradients finite on the optical axis, where ‖xy‖ has no derivative.
_NEAR_AXIS_RATIO = 1e-3
# Below θ² = 1e-6 the unprojection uses the series of sin θ/θ and cos θ (error < θ⁶/720).
_SMALL_THETA_SQ = 1e-6


@array_boundary
def ray_theta(p_cam: Float[Tensor, "*b 3"]) -> Float[Tensor, "*b"]:
    """Angle ``θ = atan2(‖(x, y)‖, z)`` (rad, in ``[0, π]``) between a ray and the optical axis.

    Args:
        p_cam: points or ray directions in the camera frame; the norm does not matter.

    Returns:
        ``θ`` per point; ``0`` for the origin. Its gradient is finite everywhere (zero on the
        axis, where ``θ`` has a cone-shaped kink).
    """
    check_last_dim(p_cam, 3, "p_cam")
    x, y, z = p_cam.unbind(-1)
    rho2 = x * x + y * y
    positive = rho2 > 0
    rho = torch.where(positive, torch.sqrt(torch.where(positive, rho2, 1.0)), 0.0)
    return torch.atan2(rho, z)


@array_boundary
def equidistant_project(p_cam: Float[Tensor, "*b 3"]) -> Float[Tensor, "*b 2"]:
    """Map camera-frame points to the angle plane: ``m = θ · (x, y)/‖(x, y)‖``.

    ``‖m‖ = θ = atan2(‖(x, y)‖, z)``, so rays at and past 90° off-axis are exact; nothing is
    divided by ``z``. The map is invariant to the point's distance (``m(λp) = m(p)``, ``λ > 0``).

    Args:
        p_cam: points in the camera frame (OpenCV axes, see docs/conventions.md).

    Returns:
        Angle-plane coordinates (rad). The origin and the ray along ``-z`` map to ``(0, 0)``.

    Example:
        >>> m = equidistant_project(np.array([1.0, 0.0, 0.0]))  # θ = 90° along +x
        >>> np.allclose(m, [np.pi / 2, 0.0])
        True
    """
    check_last_dim(p_cam, 3, "p_cam")
    x, y, z = p_cam.unbind(-1)
    rho2 = x * x + y * y
    near_axis = (z > 0) & (rho2 <= (_NEAR_AXIS_RATIO * z) ** 2)
    # Off the axis: m = xy · atan2(ρ, z)/ρ. The double `where` keeps the unused branch finite.
    far = ~near_axis & (rho2 > 0)
    rho = torch.sqrt(torch.where(far, rho2, 1.0))
    scale_far = torch.atan2(rho, z) / rho
    # Near the axis (z > 0): m = (x/z, y/z) · atan(t)/t with t = ρ/z, by its series.
    z_safe = torch.where(near_axis, z, 1.0)
    a, b = x / z_safe, y / z_safe
    t2 = torch.where(near_axis, a * a + b * b, 0.0)
    series = 1.0 - t2 / 3.0 + t2 * t2 / 5.0
    mx = torch.where(near_axis, a * series, x * scale_far)
    my = torch.where(near_axis, b * series, y * scale_far)
    return torch.stack([mx, my], dim=-1)


@array_boundary
def equidistant_unproject(m: Float[Tensor, "*b 2"]) -> Float[Tensor, "*b 3"]:
    """Map angle-plane coordinates to unit rays: ``(sin θ · m/θ, cos θ)`` with ``θ = ‖m‖``.

    Args:
        m: angle-plane coordinates (rad), any ``θ`` (``θ > π`` wraps around the sphere).

    Returns:
        Unit rays in the camera frame; ``m = 0`` gives the optical axis ``(0, 0, 1)``.
    """
    check_last_dim(m, 2, "m")
    q = (m * m).sum(dim=-1)
    small = q < _SMALL_THETA_SQ
    theta = torch.sqrt(torch.where(small, 1.0, q))
    sinc = torch.where(small, 1.0 - q / 6.0 + q * q / 120.0, torch.sin(theta) / theta)
    cos = torch.where(small, 1.0 - q / 2.0 + q * q / 24.0, torch.cos(theta))
    return torch.cat([m * sinc.unsqueeze(-1), cos.unsqueeze(-1)], dim=-1)
