"""Fisheye camera: OpenCV's equidistant model with four coefficients ``(k1, k2, k3, k4)``."""

from __future__ import annotations

import numpy as np

from thermomap.camera._radial import first_stationary_point, invert_odd_poly, odd_poly, odd_poly_derivative
from thermomap.camera.base import Array, BaseCamera, BoolArray
from thermomap.camera.intrinsics import Intrinsics

__all__ = ["FisheyeCamera"]

# Below this incidence angle the Jacobian uses the limits of g = θ_d/ρ and (∂g/∂ρ)/ρ as ρ → 0.
_AXIS_RAD = 1e-7


class FisheyeCamera(BaseCamera):
    """OpenCV's fisheye (equidistant) model, exactly as ``cv2.fisheye.projectPoints``.

    With the incidence angle ``θ = atan2(√(X² + Y²), Z)``::

        θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)
        (x_d, y_d) = θ_d (X, Y) / √(X² + Y²)
        u = fx x_d + s y_d + cx,   v = fy y_d + cy

    (``s = K[0, 1] = fx · alpha`` in OpenCV's notation.)

    Valid field of view: ``Z > 0`` and ``θ < max_incidence_rad``, the smaller of π/2 and the first
    angle where ``θ_d(θ)`` stops increasing; beyond it the model folds back and is not invertible.

    ``unproject`` solves ``θ_d(θ) = |(x_d, y_d)|`` for θ in ``[0, max_incidence_rad]`` by Newton's
    method kept inside a bracket; pixels beyond ``θ_d(max_incidence_rad)`` get NaN rays.

    Parameters
    ----------
    intrinsics
        ``Intrinsics`` with ``model == "fisheye"``.
    """

    model = "fisheye"

    def __init__(self, intrinsics: Intrinsics) -> None:
        super().__init__(intrinsics)
        self._k = np.array(intrinsics.dist, dtype=np.float64)
        self._theta_max = min(0.5 * np.pi, first_stationary_point(self._k))

    @property
    def max_incidence_rad(self) -> float:
        """Largest valid incidence angle, radians: ``min(π/2, first stationary point of θ_d(θ))``."""
        return float(self._theta_max)

    def _project_chunk(self, P: Array, jacobian: bool) -> tuple[Array, BoolArray, Array | None]:
        X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
        rho = np.hypot(X, Y)
        theta = np.arctan2(rho, Z)
        valid = (Z > 0.0) & (theta < self._theta_max)
        theta_d = odd_poly(theta, self._k)
        on_axis = theta < _AXIS_RAD
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv_z = 1.0 / Z
            g = np.where(rho > 0.0, theta_d / rho, inv_z)  # (x_d, y_d) = g (X, Y)
            xd, yd = g * X, g * Y
            uv = self._pixels(xd, yd)
            uv[~valid] = np.nan
            if not jacobian:
                return uv, valid, None
            # d(x_d, y_d)/d(X, Y) = g I + h (X, Y)ᵀ(X, Y), with h = (∂g/∂ρ)/ρ; d/dZ = -θ_d'(θ) (X, Y) / |P|².
            dtheta_d = odd_poly_derivative(theta, self._k)
            r2 = rho * rho + Z * Z
            h = np.where(
                on_axis,
                2.0 * (self._k[0] - 1.0 / 3.0) * inv_z**3,
                (dtheta_d * Z * rho / r2 - theta_d) / rho**3,
            )
            dz = -dtheta_d / r2
            m00, m01, m02 = g + h * X * X, h * X * Y, dz * X
            m11, m12 = g + h * Y * Y, dz * Y
            J = np.empty((P.shape[0], 2, 3))
            J[:, 0, 0] = self._fx * m00 + self._skew * m01
            J[:, 0, 1] = self._fx * m01 + self._skew * m11
            J[:, 0, 2] = self._fx * m02 + self._skew * m12
            J[:, 1, 0] = self._fy * m01
            J[:, 1, 1] = self._fy * m11
            J[:, 1, 2] = self._fy * m12
            J[~valid] = np.nan
        return uv, valid, J

    def _unproject_chunk(self, p: Array) -> Array:
        xd, yd = self._normalised(p)
        theta_d = np.hypot(xd, yd)
        theta, ok = invert_odd_poly(theta_d, self._k, self._theta_max)
        ok &= theta < self._theta_max
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(theta_d > 0.0, np.sin(theta) / theta_d, 1.0)
        rays = np.column_stack([scale * xd, scale * yd, np.cos(theta)])
        rays[~ok] = np.nan
        return rays
