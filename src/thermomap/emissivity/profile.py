"""The constrained model's per-pixel algebra: view sums, and ``T_obj`` profiled out in closed form.

Every view ``f`` of a pixel measures ``S_f = S_amb + Δ·ε(θ_f)`` with ``Δ = S(T_obj) − S(T_amb)``.
Once the shared parameters (``T_amb`` and the region's ``n, k``) are given, the model is linear in
``Δ``: :func:`profile_region` eliminates it for every pixel of a region and returns the residual sum
and, optionally, the pixel's reduced Gauss–Newton blocks and gradient for the shared parameters
(variable projection with Kaufman's Jacobian: the Schur complement of the per-pixel blocks).

The per-pixel sums over views never loop over views: :class:`ViewSums` keeps each pixel's views as
sparse (pixels × angle grid) matrices (:meth:`~thermomap.emissivity.model.AngleLookup.sum_matrix`),
so that ``Σ_f W φ(θ_f)`` is one sparse product with the table of any ``φ``. Residuals are in kelvin:
signal residuals are weighted by ``W = (dS/dT)⁻²`` at the measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import sparse

from thermomap.emissivity.model import AngleLookup, EmissivityTable
from thermomap.radiometry import PlanckConstants, signal_derivative, signal_from_temperature

__all__ = ["RegionProfile", "ViewSums", "profile_region", "signal_and_weight"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


def signal_and_weight(
    apparent_k: FloatArray, valid: BoolArray, constants: PlanckConstants
) -> tuple[FloatArray, FloatArray]:
    """Signal ``S(T)`` and weight ``W = (dS/dT)⁻²`` (0 where not valid) from one exponential.

    Parameters
    ----------
    apparent_k
        (F, Q) apparent temperatures in kelvin (any value where not valid).
    valid
        (F, Q) views to use.
    constants
        Camera signal constants.
    """
    c = constants
    T0 = np.where(valid, apparent_k, 300.0)
    e = np.exp(c.B / T0)
    em = e - c.F
    S = c.R / em - c.O
    W = T0 * T0 * em * em / (c.R * c.B * e)  # 1 / (dS/dT)
    W *= W
    W[~valid] = 0.0
    return S, W


@dataclass(frozen=True)
class ViewSums:
    """One set of pixels' views, reduced to what the fits need.

    Weights ``W = 1 / (dS/dT)²`` at each measurement make signal residuals kelvin residuals. Signals
    are centred on each pixel's weighted mean ``S̄`` (``y = S − S̄``) so that residual sums keep
    their precision. Any per-pixel sum ``Σ_f W φ(θ_f)`` is ``KW @ φ`` and ``Σ_f W y φ(θ_f)`` is
    ``KWY @ φ``.
    """

    KW: sparse.csr_matrix
    KWY: sparse.csr_matrix
    sW: FloatArray  # Σ W
    sWY: FloatArray  # Σ W y (zero up to rounding)
    sWYY: FloatArray  # Σ W y²
    mean_signal: FloatArray  # S̄
    m: IntArray  # valid views

    @classmethod
    def of(cls, apparent_k: FloatArray, theta_rad: FloatArray, constants: PlanckConstants) -> ViewSums:
        """Reduce (F, Q) apparent temperatures (kelvin) and viewing angles (radians); NaN: no view."""
        valid = np.isfinite(apparent_k) & np.isfinite(theta_rad)
        S, W = signal_and_weight(apparent_k, valid, constants)
        sW = W.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_signal = np.einsum("fq,fq->q", W, S) / sW
        Y = np.where(valid, S - mean_signal, 0.0)
        WY = W * Y
        lookup = AngleLookup(np.where(valid, theta_rad, np.nan))
        return cls(
            lookup.sum_matrix(W),
            lookup.sum_matrix(WY),
            sW,
            WY.sum(axis=0),
            np.einsum("fq,fq->q", WY, Y),
            mean_signal,
            valid.sum(axis=0),
        )

    def rows(self, keep: BoolArray) -> ViewSums:
        """The sums of the pixels ``keep`` (Q,) selects."""
        return ViewSums(
            self.KW[keep],
            self.KWY[keep],
            self.sW[keep],
            self.sWY[keep],
            self.sWYY[keep],
            self.mean_signal[keep],
            self.m[keep],
        )


@dataclass(frozen=True)
class RegionProfile:
    """Per-pixel results of a region at given shared parameters (``T_obj`` eliminated in closed form)."""

    delta: FloatArray  # S_obj − S_amb
    rss: FloatArray  # Σ W (S − S_amb − Δ ε)², kelvin²
    hessian: FloatArray | None  # (Q, 3, 3) reduced Gauss–Newton blocks for (T_amb, ln n, ln k), unit noise
    gradient: FloatArray | None  # (Q, 3)
    dS_obj: FloatArray | None  # (Q, 3) ∂S_obj/∂(T_amb, ln n, ln k) through the closed form


def profile_region(
    views: ViewSums,
    table: EmissivityTable,
    ambient_k: float,
    constants: PlanckConstants,
    derivatives: bool,
) -> RegionProfile:
    """Eliminate every pixel's ``Δ`` and return its residual sum and reduced normal equations.

    With ``d = S − S_amb = y + c`` (``c = S̄ − S_amb``): ``Δ = Σ W ε d / Σ W ε²`` and
    ``RSS = Σ W d² − Δ·Σ W ε d``. Derivatives hold ``Δ`` fixed and project out its column
    (variable projection, Kaufman's Jacobian), which gives the Schur complement of the full problem.

    Parameters
    ----------
    views
        The region's view sums.
    table
        The region's emissivity table at its current ``n, k``.
    ambient_k
        The shared reflected temperature, kelvin.
    constants
        Camera signal constants.
    derivatives
        Also return the Gauss–Newton blocks, gradients and ``∂S_obj`` (otherwise ``None``).
    """
    eps, en, ek = table.eps, table.eps_ln_n, table.eps_ln_k
    S_amb = float(signal_from_temperature(ambient_k, constants))
    c = views.mean_signal - S_amb
    cols = (
        [eps * eps, eps, eps * en, eps * ek, en, ek, en * en, en * ek, ek * ek]
        if derivatives
        else [eps * eps, eps]
    )
    sw = views.KW @ np.column_stack(cols)
    swy = views.KWY @ np.column_stack([eps, en, ek] if derivatives else [eps])
    s_ee, s_e = sw[:, 0], sw[:, 1]
    b = swy[:, 0] + c * s_e
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = b / s_ee
    dd = views.sWYY + 2.0 * c * views.sWY + c * c * views.sW
    rss = np.maximum(dd - delta * b, 0.0)
    if not derivatives:
        return RegionProfile(delta, rss, None, None, None)
    dSa = float(signal_derivative(ambient_k, constants))
    s_een, s_eek, s_en, s_ek = sw[:, 2], sw[:, 3], sw[:, 4], sw[:, 5]
    s_enen, s_enek, s_ekek = sw[:, 6], sw[:, 7], sw[:, 8]
    Q = delta.size
    uJ = np.stack([dSa * s_e, delta * s_een, delta * s_eek], axis=1)
    JJ = np.empty((Q, 3, 3))
    JJ[:, 0, 0] = dSa * dSa * views.sW
    JJ[:, 0, 1] = JJ[:, 1, 0] = dSa * delta * s_en
    JJ[:, 0, 2] = JJ[:, 2, 0] = dSa * delta * s_ek
    JJ[:, 1, 1] = delta * delta * s_enen
    JJ[:, 1, 2] = JJ[:, 2, 1] = delta * delta * s_enek
    JJ[:, 2, 2] = delta * delta * s_ekek
    hessian = JJ - np.einsum("qi,qj->qij", uJ, uJ) / s_ee[:, None, None]
    # Jᵀr with r = √W (d − Δε) and J = −√W (∂model/∂g): Σ W φ (d − Δε) = KWY@φ + c·KW@φ − Δ·KW@(εφ)
    gradient = -np.stack(
        [
            dSa * (views.sWY + c * views.sW - delta * s_e),
            delta * (swy[:, 1] + c * s_en - delta * s_een),
            delta * (swy[:, 2] + c * s_ek - delta * s_eek),
        ],
        axis=1,
    )
    # the closed form's own derivatives (implicit function theorem on Σ W ε (d − Δε) = 0)
    dS_obj = np.stack(
        [
            dSa * (1.0 - s_e / s_ee),
            (swy[:, 1] + c * s_en - 2.0 * delta * s_een) / s_ee,
            (swy[:, 2] + c * s_ek - 2.0 * delta * s_eek) / s_ee,
        ],
        axis=1,
    )
    return RegionProfile(delta, rss, hessian, gradient, dS_obj)
