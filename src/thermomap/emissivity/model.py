"""The per-pixel signal model of the emissivity stage, its derivatives and fast angle tables.

Every registered view ``f`` of a surface pixel measures (seed, equation 6)

.. math::  S_f = ε(θ_f; n, k)\\,S(T_{obj}) + (1 - ε(θ_f; n, k))\\,S(T_{amb}),

with the Fresnel directional emissivity ``ε`` of :mod:`thermomap.radiometry.fresnel`. The fits need
``∂ε/∂n`` and ``∂ε/∂k``: the Fresnel amplitudes are holomorphic in ``N = n + ik``, so with
``R = |r|²``, ``∂R/∂n = 2 Re(r̄ r')`` and ``∂R/∂k = −2 Im(r̄ r')`` where ``r' = dr/dN``.

When ``n, k`` are shared by a whole material region, ``ε`` depends on a view only through ``θ``:
:class:`EmissivityTable` tabulates it (and its derivatives with respect to ``ln n`` and ``ln k``) on
a fine uniform grid of angles, and :class:`AngleLookup` interpolates any such table linearly at the
views' angles. The interpolation weights of a stack are computed once; as a sparse (pixels × grid)
matrix they turn every per-pixel sum ``Σ_f w_f φ(θ_f)`` into one sparse product with the table of
``φ``, whatever ``φ`` is, which is what makes repeated fits over thousands of pixels cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import sparse

from thermomap.radiometry import directional_emissivity

__all__ = ["GRID_SIZE", "THETA_GRID", "AngleLookup", "EmissivityTable", "emissivity_and_gradient"]

FloatArray = npt.NDArray[np.float64]

# 0.022° steps: linear interpolation of ε is exact to 3e-7 (relative) up to 70° and 3e-6 up to 85°.
GRID_SIZE = 4097
_GRID_STEP = (np.pi / 2) / (GRID_SIZE - 1)
THETA_GRID = np.linspace(0.0, np.pi / 2, GRID_SIZE)


def emissivity_and_gradient(
    cos_theta: npt.ArrayLike, n: npt.ArrayLike, k: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Directional emissivity and its partial derivatives with respect to ``n`` and ``k``.

    Parameters
    ----------
    cos_theta
        Cosine of the viewing angle, in [0, 1].
    n, k
        Refractive index (> 0) and extinction coefficient (>= 0); broadcast with ``cos_theta``.

    Returns
    -------
    eps, deps_dn, deps_dk
        Arrays of the broadcast shape: ``ε = 1 − (R_s + R_p) / 2`` and its derivatives.
        Inputs are not validated (this is the inner loop of the fits).
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    N = np.asarray(n, dtype=np.float64) + 1j * np.asarray(k, dtype=np.float64)
    N2 = N * N
    w = np.sqrt(N2 - (1.0 - c * c))
    dw = N / w
    sum_s = c + w
    r_s = (c - w) / sum_s
    dr_s = -2.0 * c * dw / (sum_s * sum_s)
    N2c = N2 * c
    sum_p = N2c + w
    r_p = (N2c - w) / sum_p
    dr_p = (4.0 * N * c * w - 2.0 * N2c * dw) / (sum_p * sum_p)
    eps = 1.0 - 0.5 * (r_s.real**2 + r_s.imag**2 + r_p.real**2 + r_p.imag**2)
    g = np.conj(r_s) * dr_s + np.conj(r_p) * dr_p
    return (
        np.asarray(eps, dtype=np.float64),
        np.asarray(-g.real, dtype=np.float64),
        np.asarray(g.imag, dtype=np.float64),
    )


@dataclass(frozen=True)
class EmissivityTable:
    """``ε(θ)`` of one material and its derivatives with respect to ``ln n`` and ``ln k`` on the angle grid.

    Attributes
    ----------
    n, k
        The material's refractive index and extinction coefficient.
    eps
        (GRID_SIZE,) emissivity at ``THETA_GRID`` (0 to π/2 radians).
    eps_ln_n, eps_ln_k
        (GRID_SIZE,) ``n ∂ε/∂n`` and ``k ∂ε/∂k``.
    """

    n: float
    k: float
    eps: FloatArray
    eps_ln_n: FloatArray
    eps_ln_k: FloatArray

    @classmethod
    def build(cls, n: float, k: float) -> EmissivityTable:
        """Tabulate the material ``n + ik`` (validated as in :func:`~thermomap.radiometry.directional_emissivity`)."""
        directional_emissivity(0.0, n, k)
        eps, dn, dk = emissivity_and_gradient(np.cos(THETA_GRID), n, k)
        return cls(float(n), float(k), eps, dn * n, dk * k)

    def __call__(self, theta_rad: npt.ArrayLike) -> FloatArray:
        """``ε`` at angles ``theta_rad`` (any shape, radians in [0, π/2]; NaN stays NaN)."""
        t = np.asarray(theta_rad, dtype=np.float64)
        return np.asarray(np.interp(t, THETA_GRID, self.eps), dtype=np.float64)


class AngleLookup:
    """Linear interpolation weights of a stack of viewing angles on the uniform angle grid.

    Parameters
    ----------
    theta_rad
        (F, Q) angles in radians; NaN marks a missing view.
    offset
        Optional (Q,) multiples of ``GRID_SIZE``: pixel ``q`` reads tables stacked end to end at
        that offset (one gather serves pixels of several materials).
    """

    def __init__(self, theta_rad: FloatArray, offset: npt.NDArray[np.intp] | None = None) -> None:
        th = np.asarray(theta_rad, dtype=np.float64)
        self.valid = np.isfinite(th)
        pos = np.where(self.valid, np.clip(th, 0.0, np.pi / 2), 0.0) * (1.0 / _GRID_STEP)
        index = np.minimum(pos.astype(np.intp), GRID_SIZE - 2)
        self.frac = pos - index
        if offset is not None:
            index += np.asarray(offset, dtype=np.intp)[None, :]
        self.index = index

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.index.shape)

    def __call__(self, table: FloatArray) -> FloatArray:
        """Interpolate a (GRID_SIZE,) table (or stacked tables, see ``offset``) at every angle: (F, Q).

        Values at missing views are those of ``θ = 0``: callers weight missing views by zero.
        """
        slope = np.diff(table, append=table[-1])
        out = np.take(table, self.index)
        out += self.frac * np.take(slope, self.index)
        return np.asarray(out, dtype=np.float64)

    def sum_matrix(self, weights: FloatArray) -> sparse.csr_matrix:
        """(Q, GRID_SIZE) sparse matrix ``M`` with ``(M @ φ)_q = Σ_f weights_fq φ(θ_fq)`` for any table ``φ``.

        Missing views get zero weight. Only for lookups without an offset.
        """
        F, Q = self.index.shape
        w = np.where(self.valid, weights, 0.0)
        indices = np.empty((Q, 2 * F), dtype=np.int32)
        indices[:, :F] = self.index.T
        indices[:, F:] = self.index.T + 1
        data = np.empty((Q, 2 * F))
        data[:, :F] = (w * (1.0 - self.frac)).T
        data[:, F:] = (w * self.frac).T
        indptr = np.arange(0, 2 * F * Q + 1, 2 * F, dtype=np.int64)
        return sparse.csr_matrix((data.ravel(), indices.ravel(), indptr), shape=(Q, GRID_SIZE))
