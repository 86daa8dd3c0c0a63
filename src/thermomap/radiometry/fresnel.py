"""Fresnel reflectance of an absorbing medium and the directional emissivity it implies.

Light arrives from air (index 1) at angle ``θ`` from the surface normal on a medium of complex
refractive index ``N = n + ik``. With ``w = sqrt(N² − sin²θ)`` (principal branch; ``w = N cos θ_t``),

.. math::  r_s = \\frac{\\cos θ - w}{\\cos θ + w}, \\qquad r_p = \\frac{N^2 \\cos θ - w}{N^2 \\cos θ + w},

and ``R_s = |r_s|²``, ``R_p = |r_p|²`` (evaluated in real arithmetic). For an opaque surface
Kirchhoff's law gives the directional emissivity of unpolarised radiation,
``ε(θ) = 1 − (R_s + R_p) / 2`` (Howell et al., *Thermal Radiation Heat Transfer*, which the seed
cites for its equation 9). Dielectrics (``k ≈ 0``) emit best along the normal and their emissivity
falls with angle; metals (``n, k ≫ 1``) emit little along the normal and their emissivity rises to
a peak close to grazing incidence before it falls to zero (seed, Fig. 4).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["directional_emissivity", "emissivity_from_cos", "fresnel_reflectance", "normal_emissivity"]

FloatArray = npt.NDArray[np.float64]
_ANGLE_TOL_RAD = 1e-9


def _check_optical_inputs(
    theta_rad: npt.ArrayLike, n: npt.ArrayLike, k: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    theta = np.asarray(theta_rad, dtype=np.float64)
    n_arr = np.asarray(n, dtype=np.float64)
    k_arr = np.asarray(k, dtype=np.float64)
    try:
        np.broadcast_shapes(theta.shape, n_arr.shape, k_arr.shape)
    except ValueError as err:
        raise ValueError(
            "theta_rad, n and k must broadcast together, "
            f"got shapes {theta.shape}, {n_arr.shape}, {k_arr.shape}"
        ) from err
    if np.any(~((theta >= -_ANGLE_TOL_RAD) & (theta <= np.pi / 2 + _ANGLE_TOL_RAD))):
        raise ValueError("theta_rad must lie in [0, π/2] (angle from the surface normal)")
    if np.any(~(n_arr > 0)):
        raise ValueError("refractive index n must be positive")
    if np.any(~(k_arr >= 0)):
        raise ValueError("extinction coefficient k must be >= 0")
    return np.clip(theta, 0.0, np.pi / 2), n_arr, k_arr


def fresnel_reflectance(
    theta_rad: npt.ArrayLike, n: npt.ArrayLike, k: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Return the s- and p-polarised power reflectances from air onto a medium ``n + ik``.

    Parameters
    ----------
    theta_rad
        Angle of incidence from the surface normal in radians, in [0, π/2].
    n, k
        Refractive index (> 0) and extinction coefficient (>= 0). ``theta_rad``, ``n`` and ``k``
        broadcast together.

    Returns
    -------
    R_s, R_p
        Reflectances in [0, 1], of the broadcast shape. Both equal 1 at grazing incidence.

    Raises
    ------
    ValueError
        If an angle is outside [0, π/2], ``n <= 0``, ``k < 0`` or the shapes do not broadcast.
    """
    theta, n_arr, k_arr = _check_optical_inputs(theta_rad, n, k)
    return _reflectance_cos(np.cos(theta), n_arr, k_arr)


def _reflectance_cos(c: FloatArray, n: FloatArray, k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(R_s, R_p)`` from ``c = cos θ`` in real arithmetic (faster than complex, same formulas).

    With ``w = a + ib = sqrt(N² − sin²θ)``, ``A = n² − k² − sin²θ`` and ``B = 2nk``:
    ``a² − b² = A``, ``2ab = B``, ``a, b >= 0``; the root is taken in the form that avoids cancellation.
    """
    P = n * n - k * k
    Q = 2.0 * n * k
    A = P - (1.0 - c * c)
    modulus = np.hypot(A, Q)
    with np.errstate(divide="ignore", invalid="ignore"):
        big = np.sqrt(0.5 * (modulus + np.abs(A)))
        small = np.where(big > 0, 0.5 * Q / big, 0.0)
    a = np.where(A >= 0, big, small)
    b = np.where(A >= 0, small, big)
    R_s = ((c - a) ** 2 + b * b) / ((c + a) ** 2 + b * b)
    # r_p = (N² c − w) / (N² c + w) with N² = P + iQ
    Pc, Qc = P * c, Q * c
    R_p = ((Pc - a) ** 2 + (Qc - b) ** 2) / ((Pc + a) ** 2 + (Qc + b) ** 2)
    return np.asarray(R_s, dtype=np.float64), np.asarray(R_p, dtype=np.float64)


def emissivity_from_cos(cos_theta: npt.ArrayLike, n: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
    """:func:`directional_emissivity` from ``cos θ`` in [0, 1] instead of ``θ`` (ray tracers have it).

    Raises
    ------
    ValueError
        If a cosine is outside [0, 1] or ``n``, ``k`` are invalid (see :func:`fresnel_reflectance`).
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    if np.any(~((c >= 0.0) & (c <= 1.0))):
        raise ValueError("cos_theta must lie in [0, 1]")
    _, n_arr, k_arr = _check_optical_inputs(0.0, n, k)
    R_s, R_p = _reflectance_cos(c, n_arr, k_arr)
    return np.asarray(1.0 - 0.5 * (R_s + R_p), dtype=np.float64)


def directional_emissivity(theta_rad: npt.ArrayLike, n: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
    """Return the directional emissivity ``1 − (R_s + R_p) / 2`` of an opaque surface (Kirchhoff).

    Parameters
    ----------
    theta_rad
        Viewing angle from the surface normal in radians, in [0, π/2].
    n, k
        Refractive index and extinction coefficient; broadcast with ``theta_rad``.

    Returns
    -------
    numpy.ndarray
        Emissivity in [0, 1], of the broadcast shape; 0 at grazing incidence.
    """
    R_s, R_p = fresnel_reflectance(theta_rad, n, k)
    return np.asarray(1.0 - 0.5 * (R_s + R_p), dtype=np.float64)


def normal_emissivity(n: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
    """Return the emissivity along the normal, ``4n / ((n + 1)² + k²)``."""
    _, n_arr, k_arr = _check_optical_inputs(0.0, n, k)
    return np.asarray(4.0 * n_arr / ((n_arr + 1.0) ** 2 + k_arr**2), dtype=np.float64)
