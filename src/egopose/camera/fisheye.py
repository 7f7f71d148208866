"""Fisheye camera: equidistant and Kannala–Brandt (OpenCV fisheye) projection.

Geometry conventions (OpenCV camera frame, pixel centres at integer coordinates, ``θ`` measured
from the optical axis): ``docs/conventions.md``.

Design
------
A camera is three pure maps composed, each a free function with shape checks, in its own module:

1. **projection** (:mod:`egopose.camera.projection`: :func:`equidistant_project` /
   :func:`equidistant_unproject`): a 3D point or ray ``p_cam`` to the *angle plane*
   ``m = θ · (x, y)/‖(x, y)‖`` with ``θ = atan2(‖(x, y)‖, z)``. The angle plane stands where
   pinhole models use the ``z = 1`` plane; it never divides by ``z``, so rays at and past 90°
   off-axis (where a 180° lens sees the wearer's body) map correctly, up to ``θ → π``.
2. **distortion** (:mod:`egopose.camera.distortion`: :func:`kb_distort` /
   :func:`kb_undistort`): the Kannala–Brandt radial polynomial
   ``θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`` applied in the angle plane,
   ``m_d = m · θ_d/θ``. It is a polynomial in ``‖m‖²``, so smooth at the optical axis. The
   inverse solves the polynomial by Newton iterations (to ~8 ulp, i.e. ~1e-15 rad in float64),
   then attaches the gradient by one implicit-function step, so autograd sees the exact
   derivative without backpropagating through the loop. ``k = 0`` is the equidistant model
   ``r = f θ``.
3. **intrinsics** (:mod:`egopose.camera.intrinsics`: :func:`normalized_to_pixels` /
   :func:`pixels_to_normalized`): ``uv = (fx · m_d,x + cx, fy · m_d,y + cy)``.

:class:`FisheyeCamera` (this module) is a frozen dataclass that holds the parameters (named
fields, validated in ``__post_init__``), composes the three maps and reports validity: a point is
valid when it is not the origin, its ray lies within half the field of view (``θ ≤ fov/2``), and
its pixel lies in the image rectangle ``[-0.5, W - 0.5] × [-0.5, H - 0.5]``.

Arrays (:mod:`egopose.camera.arrays`): everything is implemented once in torch. Every public
function and method takes numpy arrays or torch tensors with any batch shape
(``(..., 3) → (..., 2)``); numpy in gives numpy (float64) out, torch in gives torch out with
dtype and device preserved and gradients flowing (float64 ``gradcheck`` passes, including on the
optical axis). Integer tensors are promoted to torch's default float dtype.

Example:
    >>> import numpy as np
    >>> cam = FisheyeCamera.from_fov(256, 256, fov_deg=180.0)
    >>> uv, valid = cam.project(np.array([1.0, 0.0, 0.0]))  # θ = 90°: on the image border
    >>> bool(valid), float(uv[0] - cam.cx)
    (True, 128.0)
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
import torch
from jaxtyping import Bool, Float, Real
from torch import Tensor

from egopose.camera.arrays import ArrayLike, Coeffs, as_tensor, check_last_dim, to_numpy
from egopose.camera.distortion import kb_distort, kb_distort_theta, kb_undistort, kb_undistort_theta
from egopose.camera.fields import finite_float, positive_int
from egopose.camera.intrinsics import normalized_to_pixels, pixels_to_normalized
from egopose.camera.projection import equidistant_project, equidistant_unproject, ray_theta

__all__ = ["FisheyeCamera"]

# Slack on θ ≤ fov/2 (rad, ≈ 1e-7 px) so that a ray on the image circle and its pixel agree on
# validity under round-off.
_VALID_SLACK_RAD = 1e-9
# Grid on which the distortion polynomial's monotonicity is checked.
_MONOTONIC_GRID = 4097
# The dataclass fields, in the order they are validated.
_FIELDS = ("width", "height", "fx", "fy", "cx", "cy", "k", "fov_deg")


def _coefficients(value: Any) -> tuple[float, float, float, float]:
    """Kannala–Brandt ``k`` as 4 finite floats; any sequence or array with 4 elements."""
    k = np.asarray(value, dtype=object).reshape(-1)
    if k.shape != (4,):
        raise ValueError(f"k must hold 4 coefficients (k1..k4), got {value!r}")
    k1, k2, k3, k4 = (finite_float(f"k[{i}]", v) for i, v in enumerate(k))
    return (k1, k2, k3, k4)


def _normalized_fields(fields: Mapping[str, Any]) -> dict[str, Any]:
    """The given :class:`FisheyeCamera` fields validated and converted to their declared types.

    One set of rules for the constructor (``__post_init__``) and :meth:`FisheyeCamera.from_dict`
    (JSON gives lists and ints), checked in field order; the monotonicity of the distortion
    polynomial is checked by the constructor.
    """
    out: dict[str, Any] = {}
    for name in (n for n in _FIELDS if n in fields):
        value = fields[name]
        if name in ("width", "height"):
            out[name] = positive_int(name, value)
        elif name == "k":
            out[name] = _coefficients(value)
        else:
            x = finite_float(name, value)
            if name in ("fx", "fy") and x <= 0:
                raise ValueError(f"{name} must be > 0 (pixels), got {x!r}")
            if name == "fov_deg" and not 0.0 < x < 360.0:
                raise ValueError(f"fov_deg must be in (0, 360) degrees, got {x!r}")
            out[name] = x
    return out


def _slope_grid(k: tuple[float, ...], theta_end_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """``dθ_d/dθ`` of the Kannala–Brandt polynomial on a grid over ``[0, theta_end_rad]``."""
    theta = np.linspace(0.0, theta_end_rad, _MONOTONIC_GRID)
    w = theta * theta
    k1, k2, k3, k4 = k
    slope = 1.0 + w * (3.0 * k1 + w * (5.0 * k2 + w * (7.0 * k3 + w * 9.0 * k4)))
    return theta, slope


@dataclass(frozen=True)
class FisheyeCamera:
    """A Kannala–Brandt fisheye camera (equidistant when ``k`` is all zeros).

    Pixels: ``uv = (fx · m_d,x + cx, fy · m_d,y + cy)`` where ``m_d`` is the distorted angle-plane
    point (see the module docstring); this is exactly OpenCV's ``cv2.fisheye`` model (without
    skew), extended past 90° by measuring ``θ`` with ``atan2``.

    Attributes:
        width: image width ``W`` (pixels).
        height: image height ``H`` (pixels).
        fx: horizontal focal length (pixels per radian of ``θ_d``).
        fy: vertical focal length (pixels per radian of ``θ_d``).
        cx: principal point column (pixel centres at integers; the image centre is ``(W-1)/2``).
        cy: principal point row.
        k: Kannala–Brandt coefficients ``(k1, k2, k3, k4)``; ``θ_d`` must increase with ``θ`` up
            to ``fov_deg / 2``.
        fov_deg: full field of view (degrees, in ``(0, 360)``); rays with ``θ > fov_deg/2`` are
            invalid.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    fov_deg: float = 180.0

    def __post_init__(self) -> None:
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name, value in _normalized_fields(fields).items():
            object.__setattr__(self, name, value)
        theta, slope = _slope_grid(self.k, self.half_fov_rad)
        if not np.all(slope > 0):
            bad = float(np.degrees(theta[np.argmax(slope <= 0)]))
            raise ValueError(
                f"k={self.k} gives a distortion polynomial that stops increasing at "
                f"θ = {bad:.2f}° < fov_deg/2 = {self.fov_deg / 2:.2f}°; projection would not be "
                "invertible (lower fov_deg or fix k)"
            )

    # ---- construction ---------------------------------------------------------------------

    @classmethod
    def from_fov(
        cls,
        width: int = 256,
        height: int = 256,
        fov_deg: float = 180.0,
        k: Coeffs = (0.0, 0.0, 0.0, 0.0),
    ) -> FisheyeCamera:
        """The camera whose image circle (``θ = fov/2``) touches the left and right borders.

        ``fx = fy = (W/2) / θ_d(fov/2)`` (for equidistant ``(W/2)/(fov/2)``), principal point at
        the image centre ``((W-1)/2, (H-1)/2)``. The default is the paper's 256×256 180° camera.
        """
        k_t = tuple(float(v) for v in np.asarray(k, dtype=np.float64).reshape(-1))
        if len(k_t) != 4:
            raise ValueError(f"k must hold 4 coefficients (k1..k4), got {k!r}")
        fov = finite_float("fov_deg", fov_deg)
        half_rad = math.radians(fov) / 2.0
        k1, k2, k3, k4 = k_t
        w = half_rad * half_rad
        theta_d = half_rad * (1.0 + w * (k1 + w * (k2 + w * (k3 + w * k4))))
        if not theta_d > 0:
            raise ValueError(f"k={k_t} maps θ = fov_deg/2 to θ_d = {theta_d!r} ≤ 0")
        f = (positive_int("width", width) / 2.0) / theta_d
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0, k_t, fov)

    @classmethod
    def from_opencv(
        cls,
        K: np.ndarray | Sequence[Sequence[float]],
        D: np.ndarray | Sequence[float],
        width: int,
        height: int,
        fov_deg: float = 180.0,
    ) -> FisheyeCamera:
        """From OpenCV fisheye intrinsics (``cv2.fisheye`` calibration).

        Args:
            K: 3×3 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew).
            D: the 4 coefficients ``(k1, k2, k3, k4)``, any shape with 4 elements.
            width: image width (pixels).
            height: image height (pixels).
            fov_deg: field of view the calibration is trusted over (degrees).
        """
        K_arr = np.asarray(K, dtype=np.float64)
        if K_arr.shape != (3, 3):
            raise ValueError(f"K must be 3x3, got shape {K_arr.shape}")
        if K_arr[0, 1] != 0 or K_arr[1, 0] != 0 or not np.array_equal(K_arr[2], [0.0, 0.0, 1.0]):
            raise ValueError(
                f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K_arr}"
            )
        D_arr = np.asarray(D, dtype=np.float64).reshape(-1)
        if D_arr.shape != (4,):
            raise ValueError(f"D must hold 4 coefficients (k1..k4), got shape {np.shape(D)}")
        k1, k2, k3, k4 = (float(v) for v in D_arr)
        return cls(
            width=width,
            height=height,
            fx=K_arr[0, 0],
            fy=K_arr[1, 1],
            cx=K_arr[0, 2],
            cy=K_arr[1, 2],
            k=(k1, k2, k3, k4),
            fov_deg=fov_deg,
        )

    def to_opencv(self) -> tuple[np.ndarray, np.ndarray]:
        """``(K, D)`` for ``cv2.fisheye`` functions: K ``(3, 3)``, D ``(4,)``, float64."""
        K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])
        return K, np.array(self.k, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description; :meth:`from_dict` reads it back."""
        return {
            "model": "kannala_brandt",
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "k": list(self.k),
            "fov_deg": self.fov_deg,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FisheyeCamera:
        """Inverse of :meth:`to_dict`; unknown or missing keys raise ``ValueError``."""
        data = dict(data)
        model = data.pop("model", "kannala_brandt")
        if model != "kannala_brandt":
            raise ValueError(f"model must be 'kannala_brandt', got {model!r}")
        required = {"width", "height", "fx", "fy", "cx", "cy"}
        allowed = required | {"k", "fov_deg"}
        if unknown := sorted(set(data) - allowed):
            raise ValueError(f"unknown FisheyeCamera field(s): {unknown}")
        if missing := sorted(required - set(data)):
            raise ValueError(f"missing FisheyeCamera field(s): {missing}")
        return cls(**_normalized_fields(data))

    def scaled(self, new_width: int, new_height: int) -> FisheyeCamera:
        """The same lens on a resampled image (pixel-centre rule: ``u' = (u + 0.5) s − 0.5``)."""
        sx = positive_int("new_width", new_width) / self.width
        sy = positive_int("new_height", new_height) / self.height
        return FisheyeCamera(
            width=new_width,
            height=new_height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            k=self.k,
            fov_deg=self.fov_deg,
        )

    # ---- derived quantities ---------------------------------------------------------------

    @property
    def half_fov_rad(self) -> float:
        """``θ`` of the image circle: half the field of view (rad)."""
        return math.radians(self.fov_deg) / 2.0

    @property
    def pixels_per_radian(self) -> tuple[float, float]:
        """``(du/dθ, dv/dθ)`` on the optical axis: ``(fx, fy)`` (as :class:`OCamCamera`'s)."""
        return (self.fx, self.fy)

    @property
    def theta_d_max(self) -> float:
        """``θ_d`` of the image circle (the distorted angle-plane radius at ``θ = fov/2``)."""
        return float(kb_distort_theta(np.float64(self.half_fov_rad), self.k))

    @property
    def _valid_theta_rad(self) -> float:
        return self.half_fov_rad + _VALID_SLACK_RAD

    @functools.cached_property
    def _theta_search_max_rad(self) -> float:
        """End of the interval ``[0, ·] ⊂ [0, π]`` where ``θ_d(θ)`` increases (Newton bound)."""
        theta, slope = _slope_grid(self.k, math.pi)
        stops = np.flatnonzero(slope <= 0)
        return math.pi if stops.size == 0 else float(theta[max(stops[0] - 1, 0)])

    # ---- projection -----------------------------------------------------------------------

    # numpy (or a Python sequence) in gives numpy out, a tensor in a tensor out (module
    # docstring); the overloads say so to the type checker.

    @overload
    def project(
        self, p_cam: Real[Tensor, "*b 3"]
    ) -> tuple[Float[Tensor, "*b 2"], Bool[Tensor, "*b"]]: ...
    @overload
    def project(
        self, p_cam: Real[np.ndarray, "*b 3"] | Sequence[Any]
    ) -> tuple[Float[np.ndarray, "*b 2"], Bool[np.ndarray, "*b"]]: ...
    def project(
        self, p_cam: Real[ArrayLike, "*b 3"] | Sequence[Any]
    ) -> tuple[Float[ArrayLike, "*b 2"], Bool[ArrayLike, "*b"]]:
        """Project camera-frame points to pixels.

        Args:
            p_cam: points (or ray directions) in the camera frame, shape ``(..., 3)``; integer
                arrays and nested lists are accepted.

        Returns:
            ``(uv, valid)``: pixels ``(..., 2)`` (computed for every point, differentiable) and
            ``valid (...)``: not the origin, ``θ ≤ fov/2`` (+1e-9 rad for round-off) and ``uv``
            inside the image rectangle ``[-0.5, W - 0.5] × [-0.5, H - 0.5]``.
        """
        p, from_numpy = as_tensor(p_cam)
        check_last_dim(p, 3, "p_cam")
        m_d = kb_distort(equidistant_project(p), self.k)
        uv = normalized_to_pixels(m_d, self.fx, self.fy, self.cx, self.cy)
        with torch.no_grad():
            nonzero = (p.detach() * p.detach()).sum(dim=-1) > 0
            in_fov = ray_theta(p.detach()) <= self._valid_theta_rad
            valid = nonzero & in_fov & self._in_image(uv.detach())
        out = (uv, valid)
        return to_numpy(out) if from_numpy else out

    def project_no_grad(self, p_cam: Float[Tensor, "*b 3"]) -> tuple[Tensor, Tensor]:
        """:meth:`project` for torch tensors without autograd, in about half the time: one
        ``atan2`` per point (``project`` takes two and a series near the axis, to keep its
        gradients finite). The same ``uv`` to float round-off (a test holds ≤ 1e-3 px at 128 px
        in float32) and the same ``valid``. For per-frame hot paths that need no gradient (the
        pose volume, :func:`egopose.features.pose_volume.pose_volume`).
        """
        x, y, z = p_cam.unbind(-1)
        u, v, valid = self.project_coords_no_grad(x, y, z)
        return torch.stack([u, v], -1), valid

    def project_coords_no_grad(
        self, x: Tensor, y: Tensor, z: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """:meth:`project_no_grad` of points given as three coordinate tensors of one shape
        (contiguous ones are fastest): ``(u, v, valid)``, each of that shape. Every step but
        the first works in place on a few buffers: about 25 passes over the points, the pose
        volume's hot path."""
        with torch.no_grad():
            rho2 = x * x
            rho2.addcmul_(y, y)
            theta = torch.sqrt(rho2)
            theta = torch.atan2(theta, z, out=theta)
            # θ_d = θ (1 + w (k1 + w (k2 + w (k3 + w k4)))), w = θ², by Horner in place.
            w = theta * theta
            k1, k2, k3, k4 = self.k
            poly = w * k4
            for k in (k3, k2, k1, 1.0):
                if k != 1.0:
                    poly.add_(k).mul_(w)
                else:
                    poly.add_(1.0)
            poly.mul_(theta)
            # m_d = θ_d · (x, y)/ρ; on the axis (ρ = 0) x = y = 0, so any finite scale gives 0.
            poly.div_(torch.sqrt(rho2).clamp_min_(1e-30))
            u = torch.addcmul(torch.full_like(x, self.cx), x, poly, value=self.fx)
            v = torch.addcmul(torch.full_like(y, self.cy), y, poly, value=self.fy)
            # Not the origin, inside the field of view and the image (a non-finite u or v
            # fails the range tests).
            valid = rho2.addcmul_(z, z) > 0
            valid &= theta <= self._valid_theta_rad
            valid &= u >= -0.5
            valid &= u <= self.width - 0.5
            valid &= v >= -0.5
            valid &= v <= self.height - 0.5
        return u, v, valid

    @overload
    def unproject(self, uv: Real[Tensor, "*b 2"]) -> Float[Tensor, "*b 3"]: ...
    @overload
    def unproject(
        self, uv: Real[np.ndarray, "*b 2"] | Sequence[Any]
    ) -> Float[np.ndarray, "*b 3"]: ...
    def unproject(self, uv: Real[ArrayLike, "*b 2"] | Sequence[Any]) -> Float[ArrayLike, "*b 3"]:
        """Unit rays in the camera frame through pixels ``uv`` (the inverse of :meth:`project`).

        Pixels outside the image circle still get a ray (along the largest ``θ`` the polynomial
        can invert); :meth:`pixel_valid` says which pixels are inside the field of view.
        """
        uv_t, from_numpy = as_tensor(uv)
        check_last_dim(uv_t, 2, "uv")
        m_d = pixels_to_normalized(uv_t, self.fx, self.fy, self.cx, self.cy)
        m = kb_undistort(m_d, self.k, theta_max_rad=self._theta_search_max_rad)
        rays = equidistant_unproject(m)
        return to_numpy(rays) if from_numpy else rays

    @overload
    def pixel_valid(self, uv: Real[Tensor, "*b 2"]) -> Bool[Tensor, "*b"]: ...
    @overload
    def pixel_valid(
        self, uv: Real[np.ndarray, "*b 2"] | Sequence[Any]
    ) -> Bool[np.ndarray, "*b"]: ...
    def pixel_valid(self, uv: Real[ArrayLike, "*b 2"] | Sequence[Any]) -> Bool[ArrayLike, "*b"]:
        """Whether pixels lie in the image rectangle and inside the image circle (``θ ≤ fov/2``)."""
        uv_t, from_numpy = as_tensor(uv)
        check_last_dim(uv_t, 2, "uv")
        with torch.no_grad():
            m_d = pixels_to_normalized(uv_t.detach(), self.fx, self.fy, self.cx, self.cy)
            # θ_d increases with θ up to fov/2, so θ ≤ fov/2 ⟺ θ_d ≤ θ_d(fov/2).
            theta_d_edge = float(kb_distort_theta(np.float64(self._valid_theta_rad), self.k))
            in_circle = (m_d * m_d).sum(dim=-1) <= theta_d_edge**2
            valid = in_circle & self._in_image(uv_t.detach())
        return to_numpy(valid) if from_numpy else valid

    def _in_image(self, uv: Tensor) -> Tensor:
        u, v = uv.unbind(-1)
        return (
            (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)
        ) & torch.isfinite(uv).all(dim=-1)

    # ---- per-pixel grids (numpy, float64; torch.from_numpy for the torch side) -------------

    def pixel_uv(self) -> Float[np.ndarray, "h w 2"]:
        """Pixel-centre coordinates ``(H, W, 2)``: ``[i, j] = (u, v) = (j, i)``."""
        v, u = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        return np.stack([u, v], axis=-1).astype(np.float64)

    def pixel_rays(self) -> Float[np.ndarray, "h w 3"]:
        """Unit ray through every pixel centre, ``(H, W, 3)`` float64, camera frame."""
        return self.unproject(self.pixel_uv())

    def theta_of_pixels(self) -> Float[np.ndarray, "h w"]:
        """``θ`` (rad) of every pixel centre's ray, ``(H, W)``."""
        m_d = pixels_to_normalized(self.pixel_uv(), self.fx, self.fy, self.cx, self.cy)
        theta_d = np.linalg.norm(m_d, axis=-1)
        return kb_undistort_theta(theta_d, self.k, theta_max_rad=self._theta_search_max_rad)

    def valid_mask(self) -> Bool[np.ndarray, "h w"]:
        """Pixels inside the image circle (``θ ≤ fov/2``), ``(H, W)`` bool."""
        return self.pixel_valid(self.pixel_uv())
