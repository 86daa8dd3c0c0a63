"""Stage 2 of the constrained fit: every pixel's ``T_obj`` in closed form, with its uncertainty.

With the shared parameters fixed the model ``S_f = S_amb + Δ·ε(θ_f)`` is linear in
``Δ = S(T_obj) − S(T_amb)``, so each pixel's weighted least-squares solution is a ratio of two sums
over its views. Its standard deviation has two parts: the pixel's own residual noise, and the
shared parameters' covariance propagated through the closed form (common to a whole region).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.emissivity.model import GRID_SIZE, AngleLookup, EmissivityTable
from thermomap.emissivity.profile import signal_and_weight
from thermomap.emissivity.stack import run_chunks
from thermomap.radiometry import (
    PlanckConstants,
    normal_emissivity,
    signal_derivative,
    signal_from_temperature,
    temperature_from_signal,
)

__all__ = ["StackedTables", "correct_pixels", "normal_emissivity_with_sigma"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class StackedTables:
    """Several regions' tables end to end, so that one gather serves pixels of any region."""

    eps: FloatArray
    eps_eps_ln_n: FloatArray  # ε · n ∂ε/∂n
    eps_eps_ln_k: FloatArray  # ε · k ∂ε/∂k

    def __init__(self, tables: list[EmissivityTable]) -> None:
        object.__setattr__(self, "eps", np.concatenate([t.eps for t in tables]))
        object.__setattr__(self, "eps_eps_ln_n", np.concatenate([t.eps * t.eps_ln_n for t in tables]))
        object.__setattr__(self, "eps_eps_ln_k", np.concatenate([t.eps * t.eps_ln_k for t in tables]))


def correct_pixels(
    apparent_k: FloatArray,
    theta_rad: FloatArray,
    region: IntArray,
    tables: list[EmissivityTable],
    ambient_k: float,
    covariances: FloatArray,
    constants: PlanckConstants,
    workers: int | None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Closed-form ``T_obj`` of every pixel of a region, in chunks of contiguous pixels on threads.

    Parameters
    ----------
    apparent_k, theta_rad
        (F, P) checked stack (kelvin, radians; NaN where a view is missing).
    region
        (P,) index into ``tables`` of each pixel's region; -1 for pixels not corrected.
    tables
        Every region's emissivity table at its fitted ``n, k``.
    ambient_k
        The fitted reflected temperature, kelvin.
    covariances
        (R, 3, 3) covariance of each region's shared parameters ``(T_amb, ln n, ln k)``.
    constants
        Camera signal constants.
    workers
        Threads (``None``: one per CPU, at most 4).

    Returns
    -------
    corrected_k, sigma_k, sigma_noise_k, residual_rms_k
        (P,) each, kelvin; NaN for pixels of region -1, with fewer than 3 views or a signal that
        cannot be inverted (the RMS needs 2 views).
    """
    P = apparent_k.shape[1]
    stacked = StackedTables(tables)
    corrected = np.full(P, np.nan)
    sigma = np.full(P, np.nan)
    sigma_noise = np.full(P, np.nan)
    rms = np.full(P, np.nan)

    def run(cols: slice) -> None:
        reg = region[cols]
        use = reg >= 0
        if not use.any():
            return
        out = _correct_chunk(
            apparent_k[:, cols], theta_rad[:, cols], stacked, reg.clip(0), ambient_k, covariances, constants
        )
        for dst, src in zip((corrected, sigma, sigma_noise, rms), out, strict=True):
            dst[cols] = np.where(use, src, np.nan)

    run_chunks(run, P, workers)
    return corrected, sigma, sigma_noise, rms


def _correct_chunk(
    apparent_k: FloatArray,
    theta_rad: FloatArray,
    tables: StackedTables,
    region: IntArray,
    ambient_k: float,
    covariances: FloatArray,
    constants: PlanckConstants,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Closed-form ``T_obj``, its standard deviation (total and noise-only) and the residual RMS (all K).

    With ``d = S − S_amb`` and weights ``W``: ``Δ = Σ W ε d / Σ W ε²``, ``RSS = Σ W d² − Δ Σ W ε d``.
    ``region`` (Q,) selects each pixel's table and its (3, 3) block of ``covariances`` (shared
    parameters ``T_amb, ln n, ln k``). Pixels with fewer than 3 views, or whose signal cannot be
    inverted, get NaN; the RMS needs 2 views.
    """
    valid = np.isfinite(apparent_k)
    S, W = signal_and_weight(apparent_k, valid, constants)
    lookup = AngleLookup(theta_rad, offset=region * GRID_SIZE)
    eps = lookup(tables.eps)
    S_amb = float(signal_from_temperature(ambient_k, constants))
    d = S - S_amb
    We = W * eps
    A = np.einsum("fq,fq->q", We, eps)
    B = np.einsum("fq,fq->q", We, d)
    m = valid.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = B / A
        rss = np.maximum(np.einsum("fq,fq->q", W * d, d) - delta * B, 0.0)
        rms = np.sqrt(rss / np.maximum(m - 1, 1))
        t_obj = temperature_from_signal(S_amb + delta, constants)
        # the shared parameters' covariance, propagated through the closed form: ∂S_obj/∂T_amb and, at
        # the solution (Gauss–Newton: residuals neglected against the model), ∂Δ/∂q = −Δ Σ W ε ε_q / Σ W ε²
        J = np.stack(
            [
                (1.0 - We.sum(axis=0) / A) * float(signal_derivative(ambient_k, constants)),
                -delta * np.einsum("fq,fq->q", W, lookup(tables.eps_eps_ln_n)) / A,
                -delta * np.einsum("fq,fq->q", W, lookup(tables.eps_eps_ln_k)) / A,
            ],
            axis=1,
        )
        var_noise = rms * rms / A
        dS_dT = signal_derivative(t_obj, constants)
        sigma = np.sqrt(var_noise + np.einsum("qi,qij,qj->q", J, covariances[region], J)) / dS_dT
        sigma_noise = np.sqrt(var_noise) / dS_dT
    bad = (m < 3) | ~np.isfinite(t_obj)
    for arr in (t_obj, sigma, sigma_noise):
        arr[bad] = np.nan
    return t_obj, sigma, sigma_noise, np.where(m >= 2, rms, np.nan)


def normal_emissivity_with_sigma(n: float, k: float, covariance_log_nk: FloatArray) -> tuple[float, float]:
    """``ε_n = 4n / ((n + 1)² + k²)`` and its standard deviation from the (2, 2) covariance of ``(ln n, ln k)``."""
    eps = float(normal_emissivity(n, k))
    denom = (n + 1.0) ** 2 + k * k
    d_n = (4.0 / denom - 8.0 * n * (n + 1.0) / denom**2) * n  # ∂ε_n/∂ln n
    d_k = (-8.0 * n * k / denom**2) * k  # ∂ε_n/∂ln k
    J = np.array([d_n, d_k])
    return eps, float(math.sqrt(max(J @ covariance_log_nk @ J, 0.0)))
