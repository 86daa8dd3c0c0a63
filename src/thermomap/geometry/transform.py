"""Rigid transforms (SE(3)) with the exponential and logarithm maps.

Naming convention: a :class:`Transform` named ``T_cam_lidar`` maps points expressed in the LiDAR
frame into the camera frame, ``p_cam = T_cam_lidar.apply(p_lidar) = R @ p_lidar + t``; so
``T_a_c = T_a_b @ T_b_c`` and ``T_b_a = T_a_b.inverse()``.

Twists are ordered ``xi = (rho, phi)``: ``rho`` (3,) the translational part (metres), ``phi`` (3,)
the rotation vector (radians), with ``Transform.exp(xi) = (so3_exp(phi), J(phi) @ rho)`` and ``J``
the left Jacobian of SO(3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.geometry.checks import check_array, check_vector
from thermomap.geometry.so3 import check_rotation, hat, rotation_angle, so3_exp, so3_log

__all__ = ["Transform", "so3_left_jacobian", "so3_left_jacobian_inverse"]

Array = npt.NDArray[np.float64]

# Below this angle the Jacobian coefficients use their Taylor series: the closed forms cancel
# catastrophically (relative error ~ eps / θ²) while the series truncation error is below 1e-16.
_SERIES_BELOW_RAD = 0.25


def _coefficients(theta: float) -> tuple[float, float, float]:
    """``(B, C, D)`` = ``((1 − cos θ)/θ², (θ − sin θ)/θ³, (1 − (θ/2) cot(θ/2))/θ²)``."""
    t2 = theta * theta
    B = 0.5 * float(np.sinc(theta / (2.0 * np.pi))) ** 2
    if theta < _SERIES_BELOW_RAD:
        C = 1 / 6 - t2 / 120 + t2**2 / 5040 - t2**3 / 362880 + t2**4 / 39916800
        D = 1 / 12 + t2 / 720 + t2**2 / 30240 + t2**3 / 1209600 + t2**4 / 47900160
    else:
        C = (theta - np.sin(theta)) / (theta * t2)
        half = 0.5 * theta
        D = (1.0 - half * np.cos(half) / np.sin(half)) / t2
    return B, float(C), float(D)


def so3_left_jacobian(phi: npt.ArrayLike) -> Array:
    """Left Jacobian of SO(3), ``J = I + B [φ]× + C [φ]×²``, exact (closed form).

    Parameters
    ----------
    phi
        (3,) rotation vector, radians.

    Returns
    -------
    (3, 3) matrix with ``Transform.exp((rho, phi)).t == J @ rho``.
    """
    p = check_vector(phi, 3, "phi")
    B, C, _ = _coefficients(float(np.linalg.norm(p)))
    W = hat(p)
    return np.eye(3) + B * W + C * (W @ W)


def so3_left_jacobian_inverse(phi: npt.ArrayLike) -> Array:
    """The (3, 3) inverse of :func:`so3_left_jacobian` at the (3,) rotation vector ``phi`` (radians),
    ``J⁻¹ = I − ½ [φ]× + D [φ]×²``, for ``|φ| < 2π``."""
    p = check_vector(phi, 3, "phi")
    _, _, D = _coefficients(float(np.linalg.norm(p)))
    W = hat(p)
    return np.eye(3) - 0.5 * W + D * (W @ W)


@dataclass(frozen=True, eq=False)
class Transform:
    """A rigid transform ``p ↦ R p + t``.

    Attributes
    ----------
    R
        (3, 3) rotation (validated: orthonormal to 1e-6, det +1). Stored read-only, float64.
    t
        (3,) translation, metres.

    Examples
    --------
    >>> T_b_a = Transform.exp([1.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])
    >>> bool(np.allclose((T_b_a @ T_b_a.inverse()).matrix, np.eye(4)))
    True
    """

    R: Array
    t: Array

    def __post_init__(self) -> None:
        R = check_rotation(self.R, "R").copy()
        t = check_vector(self.t, 3, "t").copy()
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @classmethod
    def identity(cls) -> Transform:
        """The identity transform."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, T: npt.ArrayLike, atol: float = 1e-9) -> Transform:
        """Build from a homogeneous (4, 4) matrix ``[[R, t], [0, 0, 0, 1]]``.

        Raises
        ------
        ValueError
            On a wrong shape, a bottom row other than ``(0, 0, 0, 1)`` (within ``atol``) or a
            rotation block that is not a rotation.
        """
        M = check_array(T, (4, 4), "T")
        if not np.allclose(M[3], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=atol):
            raise ValueError(f"T's bottom row must be (0, 0, 0, 1), got {tuple(M[3])}")
        return cls(M[:3, :3], M[:3, 3])

    @property
    def matrix(self) -> Array:
        """(4, 4) homogeneous matrix (a fresh, writable copy)."""
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.t
        return M

    def inverse(self) -> Transform:
        """The inverse transform ``p ↦ Rᵀ (p − t)``."""
        return Transform(self.R.T, -(self.R.T @ self.t))

    def __matmul__(self, other: Transform) -> Transform:
        """Composition: ``(A @ B).apply(p) == A.apply(B.apply(p))``."""
        if not isinstance(other, Transform):
            return NotImplemented
        return Transform(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: npt.ArrayLike) -> Array:
        """Transform points.

        Parameters
        ----------
        points
            (N, 3) or (3,) points in the source frame, metres.

        Returns
        -------
        Points in the target frame, same shape as ``points``.
        """
        p = _check_points_or_point(points)
        out: Array = (
            p @ np.ascontiguousarray(self.R.T) + self.t
        )  # a transposed view sends OpenBLAS down a slow threaded path
        return out

    def apply_direction(self, directions: npt.ArrayLike) -> Array:
        """Rotate directions (normals, rays): no translation.

        Parameters
        ----------
        directions
            (N, 3) or (3,) vectors in the source frame.

        Returns
        -------
        Vectors in the target frame, same shape as ``directions``.
        """
        d = _check_points_or_point(directions, "directions")
        out: Array = d @ np.ascontiguousarray(self.R.T)
        return out

    @classmethod
    def exp(cls, xi: npt.ArrayLike) -> Transform:
        """Exponential map of SE(3).

        Parameters
        ----------
        xi
            (6,) twist ``(rho, phi)``: translational part rho (metres) then rotation vector phi (radians).

        Returns
        -------
        ``Transform(so3_exp(phi), J(phi) @ rho)`` with ``J`` the exact left Jacobian.
        """
        x = check_vector(xi, 6, "xi")
        rho, phi = x[:3], x[3:]
        return cls(so3_exp(phi), so3_left_jacobian(phi) @ rho)

    def log(self) -> Array:
        """Logarithm map of SE(3), the inverse of :meth:`exp`.

        Returns
        -------
        (6,) twist ``(rho, phi)`` with ``|phi| <= π``.
        """
        phi = so3_log(self.R)
        rho = so3_left_jacobian_inverse(phi) @ self.t
        return np.concatenate([rho, phi])

    def interpolate(self, other: Transform, alpha: float) -> Transform:
        """Geodesic interpolation on SE(3): ``self @ exp(alpha · log(self⁻¹ @ other))``.

        Parameters
        ----------
        other
            The end point (``alpha = 1``).
        alpha
            Fraction along the geodesic; 0 gives ``self``, 1 gives ``other``; values outside
            ``[0, 1]`` extrapolate.
        """
        if not np.isfinite(alpha):
            raise ValueError(f"alpha must be finite, got {alpha}")
        delta = (self.inverse() @ other).log()
        return self @ Transform.exp(float(alpha) * delta)

    def rotation_angle_to(self, other: Transform) -> float:
        """Angle of the relative rotation ``Rᵀ R_other``, radians in ``[0, π]``."""
        return float(rotation_angle(self.R, other.R))

    def translation_distance_to(self, other: Transform) -> float:
        """Euclidean distance between the translations, metres."""
        return float(np.linalg.norm(self.t - other.t))

    def isclose(
        self, other: Transform, rotation_atol_rad: float = 1e-9, translation_atol_m: float = 1e-9
    ) -> bool:
        """Whether both the rotation angle and the translation distance to ``other`` are within tolerance."""
        return (
            self.rotation_angle_to(other) <= rotation_atol_rad
            and self.translation_distance_to(other) <= translation_atol_m
        )

    def __repr__(self) -> str:
        phi = so3_log(self.R)
        return f"Transform(t={np.array2string(self.t, precision=6)}, phi={np.array2string(phi, precision=6)})"


def _check_points_or_point(points: npt.ArrayLike, name: str = "points") -> Array:
    p = np.asarray(points, dtype=np.float64)
    if p.shape != (3,) and (p.ndim != 2 or p.shape[1] != 3):
        raise ValueError(f"{name} must have shape (N, 3) or (3,), got {p.shape}")
    return p
