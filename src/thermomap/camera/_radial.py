"""Odd radial polynomials ``f(x) = x (1 + c1 x² + c2 x⁴ + ...)`` and their safeguarded inverse.

Both camera models distort radially with such a polynomial: the pinhole model maps the undistorted
radius ``r`` to ``r (1 + k1 r² + k2 r⁴ + k3 r⁶)`` and the fisheye model maps the incidence angle ``θ`` to
``θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)``. The model is invertible only while ``f`` increases, i.e.
up to the first positive zero of ``f'``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_MAX_ITERATIONS = 100
_STEP_TOL = 1e-15
_TABLE_SIZE = 2049


def odd_poly(x: Array, coeffs: Array) -> Array:
    """``f(x) = x (1 + Σ c_i x^{2i})`` evaluated by Horner's rule in ``x²``."""
    s = x * x
    acc = np.zeros_like(x)
    for c in coeffs[::-1]:
        acc = (acc + c) * s
    out: Array = x * (1.0 + acc)
    return out


def odd_poly_derivative(x: Array, coeffs: Array) -> Array:
    """``f'(x) = 1 + Σ (2i + 1) c_i x^{2i}``."""
    s = x * x
    acc = np.zeros_like(x)
    for i in range(len(coeffs), 0, -1):
        acc = (acc + (2 * i + 1) * coeffs[i - 1]) * s
    out: Array = 1.0 + acc
    return out


def first_stationary_point(coeffs: Array) -> float:
    """Smallest ``x > 0`` with ``f'(x) = 0``; ``inf`` when ``f`` increases for every ``x > 0``."""
    # f'(x) as a polynomial in s = x², highest degree first, for np.roots.
    poly = [(2 * i + 1) * float(c) for i, c in enumerate(coeffs, start=1)][::-1]
    poly.append(1.0)
    while poly and poly[0] == 0.0:
        poly.pop(0)
    if len(poly) < 2:
        return float("inf")
    roots = np.roots(poly)
    real = roots[(np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots.real))) & (roots.real > 0)].real
    if real.size == 0:
        return float("inf")
    s = float(real.min())
    # Polish the root: np.roots is accurate to a few ulps of the largest root only.
    for _ in range(3):
        x = np.array([np.sqrt(s)])
        d = float(odd_poly_derivative(x, coeffs)[0])
        slope = sum((2 * i + 1) * i * float(c) * s ** (i - 1) for i, c in enumerate(coeffs, start=1))
        if slope == 0.0:
            break
        s -= d / slope
    return float(np.sqrt(s))


def invert_odd_poly(y: Array, coeffs: Array, x_max: float) -> tuple[Array, BoolArray]:
    """Solve ``f(x) = y`` for ``x`` in ``[0, x_max]`` where ``f`` increases.

    Parameters
    ----------
    y
        (N,) non-negative values.
    coeffs
        ``(c1, c2, ...)``.
    x_max
        End of the increasing branch (``inf`` if it never ends).

    Returns
    -------
    x
        (N,) solutions, NaN where ``y`` exceeds ``f(x_max)`` or is not finite.
    ok
        (N,) True where a solution exists.

    Notes
    -----
    Newton's method kept inside a shrinking bracket ``[lo, hi]``: a step that leaves the bracket is
    replaced by bisection, so the iteration converges for every ``y`` in range.
    """
    y = np.asarray(y, dtype=np.float64)
    lo = np.zeros_like(y)
    if np.isfinite(x_max):
        hi = np.full_like(y, x_max)
        ok = np.isfinite(y) & (y <= float(odd_poly(np.array([x_max]), coeffs)[0]))
    else:
        ok = np.isfinite(y)
        hi = np.where(ok, np.maximum(y, 1.0), 1.0)
        for _ in range(_MAX_ITERATIONS):
            short = odd_poly(hi, coeffs) < np.where(ok, y, 0.0)
            if not short.any():
                break
            hi = np.where(short, 2.0 * hi, hi)
    target = np.where(ok, y, 0.0)
    # Start from a tabulated inverse (error ~1e-6 relative) so that Newton needs two or three steps.
    x_table = np.linspace(0.0, float(hi.max(initial=1.0)), _TABLE_SIZE)
    x = np.clip(np.interp(target, odd_poly(x_table, coeffs), x_table), lo, hi)
    active = np.flatnonzero(target > 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_MAX_ITERATIONS):
            if active.size == 0:
                break
            xa, ya, la, ha = x[active], target[active], lo[active], hi[active]
            residual = odd_poly(xa, coeffs) - ya
            la = np.where(residual < 0.0, xa, la)
            ha = np.where(residual > 0.0, xa, ha)
            new = xa - residual / odd_poly_derivative(xa, coeffs)
            new = np.where((new >= la) & (new <= ha), new, 0.5 * (la + ha))
            x[active], lo[active], hi[active] = new, la, ha
            # Newton converges quadratically: once a step is a few ulps the next one would be rounding.
            moving = (np.abs(new - xa) > _STEP_TOL * new) & (residual != 0.0)
            active = active[moving]
    return np.where(ok, x, np.nan), ok
