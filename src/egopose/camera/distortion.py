"""Distortion: the Kannala–Brandt radial polynomial, applied in the angle plane.

Design: ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`` and ``m_d = m · θ_d/θ``. It is a
polynomial in ``‖m‖²``, so smooth at the optical axis. The inverse solves the polynomial by
Newton iterations (to ~8 ulp, i.e. ~1e-15 rad in float64), then attaches the gradient by one
implicit-function step, so autograd sees the exact derivative without backpropagating through the
loop. ``k = 0`` is the equidistant model ``r = f θ``.
"""

from __future__ import annotations

import math

import torch
from jaxtyping import Float
from torch import Tensor

from egopose.camera.arrays import Coeffs, array_boundary, check_last_dim, coeffs_like

__all__ = ["kb_distort", "kb_distort_theta", "kb_undistort", "kb_undistort_theta"]

_NEWTON_MAX_ITERATIONS = 50


def _kb_poly(w: Tensor, k: Tensor) -> tuple[Tensor, Tensor]:
    """``P(w) = 1 + k1 w + k2 w² + k3 w³ + k4 w⁴`` and ``dP/dw``, with ``w = θ²``."""
    k1, k2, k3, k4 = k.unbind(-1)
    p = 1.0 + w * (k1 + w * (k2 + w * (k3 + w * k4)))
    dp = k1 + w * (2.0 * k2 + w * (3.0 * k3 + w * 4.0 * k4))
    return p, dp


@array_boundary
def kb_distort_theta(theta: Float[Tensor, "*b"], k: Coeffs) -> Float[Tensor, "*b"]:
    """Kannala–Brandt ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``.

    Args:
        theta: angles from the optical axis (rad).
        k: coefficients ``(k1, k2, k3, k4)``, shape ``(4,)`` or broadcastable ``(..., 4)``.
    """
    p, _ = _kb_poly(theta * theta, coeffs_like(k, theta))
    return theta * p


def _newton_theta(theta_d: Tensor, k: Tensor, theta_max_rad: float) -> Tensor:
    """Solve ``θ P(θ²) = θ_d`` for ``θ ∈ [0, theta_max_rad]`` by Newton iterations (no grad)."""
    tol = 8.0 * torch.finfo(theta_d.dtype).eps * max(1.0, theta_max_rad)
    theta = theta_d.clamp(0.0, theta_max_rad)
    for _ in range(_NEWTON_MAX_ITERATIONS):
        w = theta * theta
        p, dp = _kb_poly(w, k)
        residual = theta * p - theta_d
        slope = (p + 2.0 * w * dp).clamp_min(1e-12)
        updated = (theta - residual / slope).clamp(0.0, theta_max_rad)
        step = (updated - theta).abs()
        theta = updated
        if step.numel() == 0 or bool(step.max() <= tol):
            break
    return theta


@array_boundary
def kb_undistort_theta(
    theta_d: Float[Tensor, "*b"], k: Coeffs, *, theta_max_rad: float = math.pi
) -> Float[Tensor, "*b"]:
    """Invert :func:`kb_distort_theta` by Newton iterations (differentiable).

    Args:
        theta_d: distorted angles (rad), ``≥ 0``.
        k: coefficients ``(k1, k2, k3, k4)``.
        theta_max_rad: the search interval is ``[0, theta_max_rad]``; the polynomial must be
            increasing on it for the answer to be unique.

    Returns:
        ``θ`` with ``|kb_distort_theta(θ) − θ_d| ≲ 1e-15`` in float64 wherever a solution exists in
        the interval (clamped to its ends elsewhere).
    """
    kt = coeffs_like(k, theta_d)
    with torch.no_grad():
        theta0 = _newton_theta(theta_d.detach(), kt.detach(), theta_max_rad)
    p, dp = _kb_poly(theta0 * theta0, kt)
    slope = (p + 2.0 * theta0 * theta0 * dp).clamp_min(1e-12)
    residual = theta0 * p - theta_d
    # Value theta0; gradient -∂residual/∂(θ_d, k) / slope (implicit function theorem).
    return theta0 - (residual - residual.detach()) / slope


@array_boundary
def kb_distort(m: Float[Tensor, "*b 2"], k: Coeffs) -> Float[Tensor, "*b 2"]:
    """Apply Kannala–Brandt distortion in the angle plane: ``m_d = m · P(‖m‖²)``.

    Args:
        m: undistorted angle-plane coordinates, ``‖m‖ = θ`` (rad).
        k: coefficients ``(k1, k2, k3, k4)``; zeros give the identity (equidistant model).

    Returns:
        Distorted coordinates with ``‖m_d‖ = θ_d``.
    """
    check_last_dim(m, 2, "m")
    p, _ = _kb_poly((m * m).sum(dim=-1), coeffs_like(k, m))
    return m * p.unsqueeze(-1)


@array_boundary
def kb_undistort(
    m_d: Float[Tensor, "*b 2"], k: Coeffs, *, theta_max_rad: float = math.pi
) -> Float[Tensor, "*b 2"]:
    """Invert :func:`kb_distort` (Newton on ``θ``, then an implicit-gradient step in ``θ²``).

    The gradient step is written in ``w = θ²`` and ``q = ‖m_d‖² = θ_d²``, where the equation
    ``w P(w)² = q`` is polynomial, so no square root enters the graph and the optical axis
    (``m_d = 0``) has finite gradients.

    Args:
        m_d: distorted angle-plane coordinates.
        k: coefficients ``(k1, k2, k3, k4)``.
        theta_max_rad: upper end of the Newton search interval (see :func:`kb_undistort_theta`).

    Returns:
        Undistorted coordinates ``m`` with ``‖m‖ = θ``.
    """
    check_last_dim(m_d, 2, "m_d")
    kt = coeffs_like(k, m_d)
    q = (m_d * m_d).sum(dim=-1)
    with torch.no_grad():
        theta0 = _newton_theta(torch.sqrt(q), kt.detach(), theta_max_rad)
    w0 = theta0 * theta0
    p, dp = _kb_poly(w0, kt)
    residual = w0 * p * p - q
    slope = (p * (p + 2.0 * w0 * dp)).clamp_min(1e-12)
    w = w0 - (residual - residual.detach()) / slope
    p_w, _ = _kb_poly(w, kt)
    return m_d / p_w.unsqueeze(-1)
