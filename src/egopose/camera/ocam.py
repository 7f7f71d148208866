"""The OCamCalib (Scaramuzza) omnidirectional camera model, in egopose's conventions.

Geometry conventions (OpenCV camera frame, pixel centres at integers): ``docs/conventions.md``;
the model, its file fields and the conversion from OCamCalib's ``calib_results.txt``:
``docs/camera.md`` ("OCamCalib lenses").

The model (Scaramuzza, Martinelli and Siegwart, IROS 2006; OCamCalib's ``cam2world`` /
``world2cam``). A pixel's offset from the centre, through the inverse of the affine stretch,
is a sensor point ``m``; the ray through it is ``(m, f(ρ))`` with ``ρ = ‖m‖`` and
``f(ρ) = a0 + a1 ρ + a2 ρ² + …`` (``poly``). OCamCalib writes sensor points as ``(row, column)``
and its ``z`` points *away from* the scene (``a0 < 0``: the central ray is ``(0, 0, a0)``). In
our OpenCV frame (``x`` right = column, ``y`` down = row, ``z`` forward):

    m = (m_x, m_y) = A⁻¹ (u − cx, v − cy),   A = [[1, e], [d, c]]   (OCamCalib's [[c, d], [e, 1]]
                                                                     with rows and columns swapped)
    ray_cam = (m_x, m_y, −f(ρ)) / ‖·‖

so ``(x, y, z)_ours = (y, x, −z)_OCamCalib``, a proper rotation. ``invpol`` is OCamCalib's fitted
inverse, ``ρ = Σ p_i t^i`` with ``t = atan(z / ‖(x, y)‖)`` in its frame (``t = θ − π/2`` here,
``θ`` the angle from the optical axis); it is only an approximation of the inverse of ``poly``, so
:meth:`OCamCamera.project` solves ``poly`` instead (a table of ``θ(ρ)``, then Newton steps on
``θ(ρ) = atan2(ρ, −f(ρ))``), and project and unproject are exact inverses (~1e-12 px). A given
``invpol`` is checked against ``poly`` (they must agree within :data:`INVPOL_TOLERANCE_PX`), which
catches a file whose lines were read in the wrong order.

Validity is :class:`~egopose.camera.FisheyeCamera`'s: a ray is valid when it is not the origin,
``θ ≤ fov/2`` and its pixel lies in ``[−0.5, W − 0.5] × [−0.5, H − 0.5]``; ``θ(ρ)`` must increase
up to ``fov/2``. Arrays are numpy, float64, any batch shape.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Real
from numpy.polynomial import polynomial as P

from egopose.camera.fields import finite_float, positive_int

__all__ = ["INVPOL_TOLERANCE_PX", "OCamCamera"]

INVPOL_TOLERANCE_PX = 1.0
"""Largest allowed gap between ``invpol`` and the exact inverse of ``poly`` over the field of view
(pixels); OCamCalib's own fits are good to a small fraction of a pixel."""

# Slack on θ ≤ fov/2 (rad) so that a ray on the image circle and its pixel agree on validity.
_VALID_SLACK_RAD = 1e-9
# The table of θ(ρ) that starts the Newton steps, and the steps (quadratic convergence: the
# table's interpolation error ~1e-3 px goes below 1e-12 px in three).
_TABLE_SIZE = 4097
_NEWTON_STEPS = 5
_FIELDS = ("width", "height", "cx", "cy", "poly", "invpol", "c", "d", "e", "fov_deg")
_REQUIRED = ("width", "height", "cx", "cy", "poly")


def _coefficients(name: str, value: Any, *, min_len: int) -> tuple[float, ...]:
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{name} must be a list of numbers, got {value!r}")
    items = value.tolist() if isinstance(value, np.ndarray) else list(value)
    out = tuple(finite_float(f"{name}[{i}]", v) for i, v in enumerate(items))
    if len(out) < min_len:
        raise ValueError(f"{name} must hold at least {min_len} coefficient(s), got {len(out)}")
    return out


def _normalized_fields(fields: Mapping[str, Any]) -> dict[str, Any]:
    """The given :class:`OCamCamera` fields checked and converted to their declared types (one
    set of rules for the constructor and :meth:`OCamCamera.from_dict`, in field order)."""
    out: dict[str, Any] = {}
    for name in (n for n in _FIELDS if n in fields):
        value = fields[name]
        if name in ("width", "height"):
            out[name] = positive_int(name, value)
        elif name in ("poly", "invpol"):
            out[name] = _coefficients(name, value, min_len=1 if name == "poly" else 0)
        else:
            out[name] = finite_float(name, value)
    return out


@dataclass(frozen=True)
class OCamCamera:
    """An OCamCalib omnidirectional camera (module docstring for the model).

    Attributes:
        width: image width ``W`` (pixels).
        height: image height ``H`` (pixels).
        cx: column of the distortion centre (OCamCalib's ``yc``; 0-based, as
            ``calib_results.txt`` writes it).
        cy: row of the distortion centre (OCamCalib's ``xc``).
        poly: ``(a0, a1, a2, …)``: OCamCalib's ``z`` of the ray through a sensor point at
            distance ``ρ`` (pixels), lowest power first; ``a0 < 0``.
        invpol: OCamCalib's inverse polynomial ``ρ(t)``, lowest power first (``()``: none); only
            checked against ``poly``.
        c, d, e: OCamCalib's affine stretch ``[[c, d], [e, 1]]`` in its (row, column) order.
        fov_deg: full field of view (degrees, in ``(0, 360)``); rays with ``θ > fov/2`` are invalid.
    """

    width: int
    height: int
    cx: float
    cy: float
    poly: tuple[float, ...]
    invpol: tuple[float, ...] = ()
    c: float = 1.0
    d: float = 0.0
    e: float = 0.0
    fov_deg: float = 180.0

    def __post_init__(self) -> None:
        fields = {name: getattr(self, name) for name in _FIELDS}
        for name, value in _normalized_fields(fields).items():
            object.__setattr__(self, name, value)
        if not 0.0 < self.fov_deg < 360.0:
            raise ValueError(f"fov_deg must be in (0, 360) degrees, got {self.fov_deg!r}")
        if not self.poly[0] < 0.0:
            raise ValueError(
                f"poly[0] must be < 0 (OCamCalib's z points away from the scene), got "
                f"{self.poly[0]!r}; a file with a positive a0 uses the opposite sign: negate "
                "every coefficient of poly"
            )
        if not self.c - self.d * self.e > 0.0:
            raise ValueError(
                f"the affine stretch [[c, d], [e, 1]] = [[{self.c}, {self.d}], [{self.e}, 1]] "
                "must have a positive determinant c - d*e"
            )
        self._check_table()
        if self.invpol:
            self._check_invpol()

    # ---- construction ---------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OCamCamera:
        """Inverse of :meth:`to_dict`; unknown or missing keys raise ``ValueError``."""
        data = dict(data)
        model = data.pop("model", "ocamcalib")
        if model != "ocamcalib":
            raise ValueError(f"model must be 'ocamcalib', got {model!r}")
        if unknown := sorted(set(data) - set(_FIELDS)):
            raise ValueError(f"unknown field(s) {unknown}")
        if missing := sorted(set(_REQUIRED) - set(data)):
            raise ValueError(f"missing field(s) {missing}")
        return cls(**_normalized_fields(data))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (``model: "ocamcalib"``); :meth:`from_dict` reads it back."""
        return {
            "model": "ocamcalib",
            "width": self.width,
            "height": self.height,
            "cx": self.cx,
            "cy": self.cy,
            "poly": list(self.poly),
            "invpol": list(self.invpol),
            "c": self.c,
            "d": self.d,
            "e": self.e,
            "fov_deg": self.fov_deg,
        }

    def scaled(self, new_width: int, new_height: int) -> OCamCamera:
        """The same lens on a resampled image (pixel-centre rule: ``u' = (u + 0.5) s − 0.5``).

        ``m`` scales by ``sx`` (``a_i → a_i sx^(1−i)``, ``invpol → sx · invpol``); a different
        vertical factor goes into the stretch (``c, d → c, d · sy/sx``).
        """
        sx = positive_int("new_width", new_width) / self.width
        sy = positive_int("new_height", new_height) / self.height
        return OCamCamera(
            width=new_width,
            height=new_height,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            poly=tuple(a * sx ** (1 - i) for i, a in enumerate(self.poly)),
            invpol=tuple(p * sx for p in self.invpol),
            c=self.c * sy / sx,
            d=self.d * sy / sx,
            e=self.e,
            fov_deg=self.fov_deg,
        )

    # ---- derived quantities ---------------------------------------------------------------

    @property
    def half_fov_rad(self) -> float:
        """``θ`` of the image circle: half the field of view (rad)."""
        return math.radians(self.fov_deg) / 2.0

    @property
    def pixels_per_radian(self) -> tuple[float, float]:
        """``(du/dθ, dv/dθ)`` on the optical axis: ``(−a0, −a0 · c)`` (the focal lengths of an
        equidistant lens of the same centre; the shear ``d, e`` left out)."""
        return (-self.poly[0], -self.poly[0] * self.c)

    @functools.cached_property
    def _stretch(self) -> np.ndarray:
        """``A`` of ``(u − cx, v − cy) = A m`` in our (column, row) order."""
        return np.array([[1.0, self.e], [self.d, self.c]])

    @functools.cached_property
    def _stretch_inv(self) -> np.ndarray:
        return np.linalg.inv(self._stretch)

    @functools.cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ρ, θ(ρ))`` on a grid over ``[0, ρ_end]``, where ``θ`` increases (to at most π)."""
        corners = np.array([[-0.5, -0.5], [self.width - 0.5, -0.5], [-0.5, self.height - 0.5],
                            [self.width - 0.5, self.height - 0.5]])  # fmt: skip
        m = (corners - [self.cx, self.cy]) @ self._stretch_inv.T
        rho = np.linspace(0.0, 2.0 * float(np.linalg.norm(m, axis=1).max()), _TABLE_SIZE)
        theta = self._theta_of_rho(rho)
        stops = np.flatnonzero(~(np.diff(theta) > 0))  # NaN (an overflowing poly) stops too
        end = _TABLE_SIZE if stops.size == 0 else int(stops[0]) + 1
        return rho[:end], theta[:end]

    @functools.cached_property
    def _rho_fov(self) -> float:
        """``ρ`` of the image circle (``θ = fov/2``)."""
        return float(self._solve_rho(np.array([self.half_fov_rad + _VALID_SLACK_RAD]))[0])

    def _theta_of_rho(self, rho: np.ndarray) -> np.ndarray:
        return np.arctan2(rho, -P.polyval(rho, self.poly))

    def _check_table(self) -> None:
        rho, theta = self._table
        if theta[-1] < self.half_fov_rad:
            where = (
                "stops increasing"
                if rho.size < _TABLE_SIZE
                else "only reaches it at twice the image's size"
            )
            raise ValueError(
                f"poly={list(self.poly)} gives rays whose angle from the optical axis {where} at "
                f"θ = {math.degrees(float(theta[-1])):.2f}° (ρ = {float(rho[-1]):.1f} px) < "
                f"fov_deg/2 = {self.fov_deg / 2:.2f}°; lower fov_deg or check poly"
            )

    def _check_invpol(self) -> None:
        theta = np.linspace(0.0, self.half_fov_rad, 721)
        exact = self._solve_rho(theta)
        fitted = P.polyval(theta - math.pi / 2.0, self.invpol)
        gap = np.abs(fitted - exact)
        k = int(np.argmax(gap))
        if not gap[k] <= INVPOL_TOLERANCE_PX:
            raise ValueError(
                f"invpol disagrees with poly by {float(gap[k]):.3g} px at θ = "
                f"{math.degrees(float(theta[k])):.1f}° from the optical axis (ρ = "
                f"{float(exact[k]):.1f} px by poly, {float(fitted[k]):.1f} px by invpol; at most "
                f"{INVPOL_TOLERANCE_PX:g} px): check that poly and invpol come from the same "
                "calibration, lowest power first"
            )

    def _solve_rho(self, theta: np.ndarray) -> np.ndarray:
        """The ``ρ ∈ [0, ρ_end]`` with ``θ(ρ) = theta`` (the end of the table past its range)."""
        rho_t, theta_t = self._table
        rho = np.interp(theta, theta_t, rho_t)
        dpoly = P.polyder(np.asarray(self.poly)) if len(self.poly) > 1 else np.zeros(1)
        for _ in range(_NEWTON_STEPS):
            z = P.polyval(rho, self.poly)
            slope = (rho * P.polyval(rho, dpoly) - z) / (rho * rho + z * z)
            slope = np.where(slope > 0, slope, np.inf)  # the end of the table: no step
            rho = np.clip(rho - (np.arctan2(rho, -z) - theta) / slope, 0.0, rho_t[-1])
        return np.asarray(rho, dtype=np.float64)

    # ---- projection -----------------------------------------------------------------------

    def project(
        self, p_cam: Real[np.ndarray, "*b 3"] | Sequence[Any]
    ) -> tuple[Float[np.ndarray, "*b 2"], Bool[np.ndarray, "*b"]]:
        """Project camera-frame points (or rays) to pixels.

        Returns:
            ``(uv, valid)``: pixels ``(..., 2)`` for every point and ``valid (...)``: not the
            origin, ``θ ≤ fov/2`` (+1e-9 rad) and inside the image rectangle.
        """
        p_in = np.asarray(p_cam, dtype=np.float64)
        if p_in.ndim == 0 or p_in.shape[-1] != 3:
            raise ValueError(f"p_cam must have shape (..., 3), got {p_in.shape}")
        p = p_in.reshape(-1, 3)  # flat: numpy's ufuncs turn 0-d arrays into scalars
        xy = p[:, :2]
        n = np.hypot(xy[:, 0], xy[:, 1])
        theta = np.arctan2(n, p[:, 2])
        rho = self._solve_rho(theta)
        scale = np.divide(rho, n, out=np.zeros_like(n), where=n > 0)
        uv = (xy * scale[:, None]) @ self._stretch.T + [self.cx, self.cy]
        valid = (n > 0) | (p[:, 2] != 0)
        valid &= (theta <= self.half_fov_rad + _VALID_SLACK_RAD) & self._in_image(uv)
        batch = p_in.shape[:-1]
        return uv.reshape(*batch, 2), valid.reshape(batch)

    def unproject(self, uv: Real[np.ndarray, "*b 2"] | Sequence[Any]) -> Float[np.ndarray, "*b 3"]:
        """Unit rays through pixels ``uv`` (OCamCalib's ``cam2world`` in our frame); pixels
        outside the image circle still get a ray, :meth:`pixel_valid` says which are inside."""
        m = self._sensor_points(uv)
        z = -P.polyval(np.hypot(m[..., 0], m[..., 1]), self.poly)
        rays = np.concatenate([m, np.asarray(z)[..., None]], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def pixel_valid(self, uv: Real[np.ndarray, "*b 2"] | Sequence[Any]) -> Bool[np.ndarray, "*b"]:
        """Whether pixels lie in the image rectangle and inside the image circle (``θ ≤ fov/2``)."""
        uv_a = np.asarray(uv, dtype=np.float64)
        m = self._sensor_points(uv_a)
        return np.asarray((np.hypot(m[..., 0], m[..., 1]) <= self._rho_fov) & self._in_image(uv_a))

    def _sensor_points(self, uv: Any) -> np.ndarray:
        """``m = A⁻¹ (uv − c)`` (module docstring), ``(..., 2)``."""
        uv_a = np.asarray(uv, dtype=np.float64)
        if uv_a.ndim == 0 or uv_a.shape[-1] != 2:
            raise ValueError(f"uv must have shape (..., 2), got {uv_a.shape}")
        return (uv_a - [self.cx, self.cy]) @ self._stretch_inv.T

    def _in_image(self, uv: np.ndarray) -> np.ndarray:
        u, v = uv[..., 0], uv[..., 1]
        inside = (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)
        return inside & np.isfinite(uv).all(axis=-1)

    # ---- per-pixel grids ------------------------------------------------------------------

    def pixel_uv(self) -> Float[np.ndarray, "h w 2"]:
        """Pixel-centre coordinates ``(H, W, 2)``: ``[i, j] = (u, v) = (j, i)``."""
        v, u = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        return np.stack([u, v], axis=-1).astype(np.float64)

    def pixel_rays(self) -> Float[np.ndarray, "h w 3"]:
        """Unit ray through every pixel centre, ``(H, W, 3)`` float64, camera frame."""
        return self.unproject(self.pixel_uv())

    def theta_of_pixels(self) -> Float[np.ndarray, "h w"]:
        """``θ`` (rad) of every pixel centre's ray, ``(H, W)``."""
        rays = self.pixel_rays()
        return np.arctan2(np.hypot(rays[..., 0], rays[..., 1]), rays[..., 2])

    def valid_mask(self) -> Bool[np.ndarray, "h w"]:
        """Pixels inside the image circle (``θ ≤ fov/2``), ``(H, W)`` bool."""
        return self.pixel_valid(self.pixel_uv())
