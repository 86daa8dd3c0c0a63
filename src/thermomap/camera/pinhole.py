"""Pinhole camera with OpenCV's 5-coefficient radial-tangential distortion ``(k1, k2, p1, p2, k3)``."""

from __future__ import annotations

import numpy as np

from thermomap.camera._radial import first_stationary_point, invert_odd_poly
from thermomap.camera.base import Array, BaseCamera, BoolArray
from thermomap.camera.intrinsics import Intrinsics

__all__ = ["PinholeCamera"]

# unproject: Newton on the tangential terms stops after this many steps; a pixel whose residual in
# normalised coordinates is still above the tolerance gets NaN.
_NEWTON_STEPS = 20
_RESIDUAL_TOL = 1e-12


class PinholeCamera(BaseCamera):
    """OpenCV's pinhole model with radial-tangential distortion, exactly as ``cv2.projectPoints``.

    With ``x = X/Z``, ``y = Y/Z``, ``r² = x² + y²``::

        x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
        y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
        u = fx x_d + s y_d + cx,   v = fy y_d + cy

    (OpenCV ignores the skew ``s = K[0, 1]``; it is honoured here and is 0 for every OpenCV calibration).

    Valid field of view: the radial factor ``r (1 + k1 r² + k2 r⁴ + k3 r⁶)`` must still increase, i.e.
    ``r < max_normalised_radius`` (its first stationary point, ``inf`` if none), and the distortion's
    2×2 Jacobian must have a positive determinant. Beyond that the model folds back onto itself and
    distant points would land on the same pixels as central ones: such points are reported invalid.

    ``unproject`` inverts the radial part by a bracketed Newton iteration on its increasing branch,
    then removes the tangential terms by Newton's method on the 2×2 system with the analytic Jacobian
    until the residual in normalised coordinates is below 1e-12; pixels beyond the valid region (or,
    in principle, where Newton does not converge) get NaN rays.

    Parameters
    ----------
    intrinsics
        ``Intrinsics`` with ``model == "pinhole"``.
    """

    model = "pinhole"

    def __init__(self, intrinsics: Intrinsics) -> None:
        super().__init__(intrinsics)
        k1, k2, p1, p2, k3 = (float(c) for c in intrinsics.dist)
        self._radial = np.array([k1, k2, k3])
        self._p1, self._p2 = p1, p2
        self._r_max = first_stationary_point(self._radial)

    @property
    def max_normalised_radius(self) -> float:
        """End of the valid region in normalised undistorted radius ``r = |(X, Y)| / Z`` (may be ``inf``)."""
        return self._r_max

    @property
    def max_incidence_rad(self) -> float:
        """``atan(max_normalised_radius)``, radians (π/2 when unbounded)."""
        return float(np.arctan(self._r_max))

    def _distort(self, x: Array, y: Array) -> tuple[Array, Array, Array, Array, Array]:
        """Distorted ``(x_d, y_d)`` and the Jacobian entries ``(∂x_d/∂x, ∂x_d/∂y = ∂y_d/∂x, ∂y_d/∂y)``."""
        k1, k2, k3 = self._radial
        p1, p2 = self._p1, self._p2
        xx, yy, xy = x * x, y * y, x * y
        s = xx + yy
        radial = 1.0 + s * (k1 + s * (k2 + s * k3))
        dradial = k1 + s * (2.0 * k2 + s * (3.0 * k3))  # d radial / d s
        xd = x * radial + 2.0 * p1 * xy + p2 * (s + 2.0 * xx)
        yd = y * radial + p1 * (s + 2.0 * yy) + 2.0 * p2 * xy
        j00 = radial + 2.0 * xx * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = 2.0 * xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j11 = radial + 2.0 * yy * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        return xd, yd, j00, j01, j11

    def _project_chunk(self, P: Array, jacobian: bool) -> tuple[Array, BoolArray, Array | None]:
        X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv_z = 1.0 / Z
            x, y = X * inv_z, Y * inv_z
            xd, yd, j00, j01, j11 = self._distort(x, y)
            valid = (Z > 0.0) & (x * x + y * y < self._r_max**2) & (j00 * j11 - j01 * j01 > 0.0)
            uv = self._pixels(xd, yd)
            uv[~valid] = np.nan
            if not jacobian:
                return uv, valid, None
            # d(uv)/d(x_d, y_d) @ d(x_d, y_d)/d(x, y), then d(x, y)/d(X, Y, Z) = [[1, 0, -x], [0, 1, -y]] / Z.
            a00 = self._fx * j00 + self._skew * j01
            a01 = self._fx * j01 + self._skew * j11
            a10 = self._fy * j01
            a11 = self._fy * j11
            J = np.empty((P.shape[0], 2, 3))
            J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = a00 * inv_z, a01 * inv_z, -(a00 * x + a01 * y) * inv_z
            J[:, 1, 0], J[:, 1, 1], J[:, 1, 2] = a10 * inv_z, a11 * inv_z, -(a10 * x + a11 * y) * inv_z
            J[~valid] = np.nan
        return uv, valid, J

    def _unproject_chunk(self, p: Array) -> Array:
        xd, yd = self._normalised(p)
        rd = np.hypot(xd, yd)
        r, ok = invert_odd_poly(rd, self._radial, self._r_max)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            scale = np.where(rd > 0.0, r / rd, 1.0)
            x, y = xd * scale, yd * scale
            if self._p1 != 0.0 or self._p2 != 0.0:
                for _ in range(_NEWTON_STEPS):
                    fx, fy, j00, j01, j11 = self._distort(x, y)
                    f0, f1 = fx - xd, fy - yd
                    det = j00 * j11 - j01 * j01
                    dx = (j11 * f0 - j01 * f1) / det
                    dy = (j00 * f1 - j01 * f0) / det
                    x, y = x - dx, y - dy
                    step = np.fmax(np.abs(dx), np.abs(dy))
                    if not np.any(step[ok] > 1e-16 * (1.0 + np.abs(x[ok]) + np.abs(y[ok]))):
                        break
            fx, fy, j00, j01, j11 = self._distort(x, y)
            converged = np.fmax(np.abs(fx - xd), np.abs(fy - yd)) <= _RESIDUAL_TOL
            inside = (x * x + y * y < self._r_max**2) & (j00 * j11 - j01 * j01 > 0.0)
            good = ok & converged & inside
            rays = np.column_stack([x, y, np.ones_like(x)])
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        rays[~good] = np.nan
        return rays
