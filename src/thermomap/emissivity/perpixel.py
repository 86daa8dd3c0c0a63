"""The seed's per-pixel fit (equation 9): ``p = {n, k, T_obj, T_amb}`` for every pixel on its own.

This is the baseline the constrained model of :mod:`.fit` is measured against. Every pixel's four
parameters are fitted to its views by the batched Levenberg–Marquardt of :mod:`.lm`, all pixels of a
chunk at once; ``n = exp(x₀)`` and ``k = exp(x₁)`` keep the optical constants positive. Nothing ties
pixels together, so on bare metal the problem is nearly singular (see :mod:`.fit`) and the result
depends on where the iteration starts and stops: the starting point is the material's prior and the
scene's starting reflected temperature, as the seed's method would have it.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.emissivity.ambient import estimate_ambient
from thermomap.emissivity.classify import DIELECTRIC, METAL
from thermomap.emissivity.lm import batched_least_squares
from thermomap.emissivity.model import emissivity_and_gradient
from thermomap.emissivity.options import DEFAULT_PRIORS, MaterialPrior
from thermomap.emissivity.stack import check_stack
from thermomap.errors import CalibrationError
from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    PlanckConstants,
    signal_derivative,
    signal_from_temperature,
    temperature_from_signal,
)

__all__ = ["PerPixelFit", "PixelResiduals", "fit_per_pixel", "starting_points"]

FloatArray = npt.NDArray[np.float64]
_LOG_BOUND = 12.0
_SAFE_POINT = np.array([0.0, 0.0, 300.0, 300.0])
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class PerPixelFit:
    """Result of the per-pixel fit; every array has the pixel shape, NaN where not fitted.

    Attributes
    ----------
    temperature_k
        Fitted object temperature, kelvin.
    ambient_k
        Fitted reflected temperature of each pixel, kelvin.
    n, k
        Fitted optical constants.
    sigma_k
        Standard deviation of ``temperature_k`` from the pixel's Gauss–Newton covariance and residual
        variance (inf where the 4×4 problem is singular).
    converged
        The pixel's iteration met a tolerance.
    n_iter
        Iterations per pixel.
    """

    temperature_k: FloatArray
    ambient_k: FloatArray
    n: FloatArray
    k: FloatArray
    sigma_k: FloatArray
    converged: BoolArray
    n_iter: IntArray


class PixelResiduals:
    """Residuals (kelvin) and Jacobian of equation 9 for a chunk of pixels, pixel-major (Q, F).

    The parameters of a pixel are ``x = (ln n, ln k, T_obj, T_amb)``; an instance is the residual
    function of :func:`~thermomap.emissivity.lm.batched_least_squares`.

    Parameters
    ----------
    apparent_k, theta_rad
        (Q, F) apparent temperatures (kelvin) and viewing angles (radians) of each pixel's views;
        NaN in either: no view.
    constants
        Camera signal constants.
    """

    def __init__(self, apparent_k: FloatArray, theta_rad: FloatArray, constants: PlanckConstants) -> None:
        valid = np.isfinite(apparent_k) & np.isfinite(theta_rad)
        T0 = np.where(valid, apparent_k, 300.0)
        self.signal = signal_from_temperature(T0, constants)
        self.weight = np.where(valid, 1.0 / signal_derivative(T0, constants), 0.0)
        self.cos_theta = np.cos(np.where(valid, theta_rad, 0.0))
        self.constants = constants

    def __call__(self, params: FloatArray, pixels: IntArray) -> tuple[FloatArray, FloatArray]:
        """Residuals (Q, F) and Jacobian (Q, F, 4) of the pixels ``pixels`` (Q,) at ``params`` (Q, 4)."""
        c = self.constants
        # outside the box (n or k beyond e^±12, temperatures below 1 K) the step is rejected
        outside = np.any(np.abs(params[:, :2]) > _LOG_BOUND, axis=1) | np.any(params[:, 2:] < 1.0, axis=1)
        xb = np.where(outside[:, None], _SAFE_POINT, params)
        n, k = np.exp(xb[:, 0:1]), np.exp(xb[:, 1:2])
        T_o, T_a = xb[:, 2:3], xb[:, 3:4]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            eps, dn, dk = emissivity_and_gradient(self.cos_theta[pixels], n, k)
            S_o = signal_from_temperature(T_o, c)
            S_a = signal_from_temperature(T_a, c)
            w = self.weight[pixels]
            r = w * (self.signal[pixels] - eps * S_o - (1.0 - eps) * S_a)
            delta = S_o - S_a
            J = np.empty((*r.shape, 4))
            J[..., 0] = -w * delta * dn * n
            J[..., 1] = -w * delta * dk * k
            J[..., 2] = -w * eps * signal_derivative(T_o, c)
            J[..., 3] = -w * (1.0 - eps) * signal_derivative(T_a, c)
        r[outside] = np.nan
        return r, J


def fit_per_pixel(
    apparent_k: npt.ArrayLike,
    theta_rad: npt.ArrayLike,
    labels: npt.ArrayLike,
    *,
    mask: npt.ArrayLike | None = None,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
    ambient_guess_k: float | None = None,
    priors: dict[int, MaterialPrior] | None = None,
    max_iter: int = 50,
    chunk_pixels: int = 4096,
    workers: int = 1,
) -> PerPixelFit:
    """Fit ``{n, k, T_obj, T_amb}`` to every labelled pixel's views independently (the seed's method).

    Parameters
    ----------
    apparent_k, theta_rad
        (F, H, W) or (F, P) registered apparent temperatures (kelvin) and viewing angles (radians).
    labels
        ``METAL`` / ``DIELECTRIC`` / ``UNKNOWN`` per pixel; UNKNOWN pixels are not fitted.
    mask
        Optional boolean mask of pixels to fit.
    constants
        Camera signal constants.
    ambient_guess_k
        Starting reflected temperature; ``None`` estimates one from the metal pixels (as the
        constrained fit starts).
    priors
        Starting ``n, k`` per material (only the medians are used: this model has no priors).
    max_iter
        Levenberg–Marquardt iterations per pixel.
    chunk_pixels
        Pixels solved together (bounds the (chunk, F, 4) Jacobian).
    workers
        Threads solving chunks in parallel (numpy releases the GIL in its array loops).

    Returns
    -------
    PerPixelFit

    Raises
    ------
    ValueError
        On inconsistent shapes or bad settings.
    CalibrationError
        When no starting reflected temperature can be found.
    """
    T, th, shape = check_stack(apparent_k, theta_rad)
    lab = np.asarray(labels).reshape(-1)
    if lab.size != T.shape[1]:
        raise ValueError(f"labels must have the pixel shape {shape}, got {np.asarray(labels).shape}")
    inside = np.ones(T.shape[1], dtype=bool) if mask is None else np.asarray(mask, dtype=bool).reshape(-1)
    if inside.size != T.shape[1]:
        raise ValueError(f"mask must have the pixel shape {shape}, got {np.asarray(mask).shape}")
    if max_iter < 1 or chunk_pixels < 1 or workers < 1:
        raise ValueError("max_iter, chunk_pixels and workers must be >= 1")
    start = {**DEFAULT_PRIORS, **(priors or {})}
    T_amb0 = (
        ambient_guess_k if ambient_guess_k is not None else estimate_ambient(T, th, lab, inside, constants)
    )
    if not math.isfinite(T_amb0):
        raise CalibrationError("per-pixel fit: cannot start the reflected temperature")

    P = T.shape[1]
    out = {name: np.full(P, np.nan) for name in ("t", "a", "n", "k", "s")}
    converged = np.zeros(P, dtype=bool)
    n_iter = np.zeros(P, dtype=np.intp)
    fit_cols = np.flatnonzero(
        ((lab == METAL) | (lab == DIELECTRIC)) & inside & (np.isfinite(T).sum(axis=0) >= 5)
    )

    def solve(cols: IntArray) -> None:
        fun = PixelResiduals(T[:, cols].T.copy(), th[:, cols].T.copy(), constants)
        x0 = starting_points(fun, lab[cols], start, T_amb0, constants)
        res = batched_least_squares(fun, x0, max_iter=max_iter)
        m = (fun.weight > 0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            s2 = 2.0 * res.cost / np.maximum(m - 4, 1)
            cov_tt = _inverse_diagonal(res.jtj)[:, 2]
            var_tt = s2 * cov_tt
        var_tt[~(var_tt >= 0.0)] = np.inf  # a numerically indefinite 4x4 problem: no usable sigma
        out["n"][cols], out["k"][cols] = np.exp(res.x[:, 0]), np.exp(res.x[:, 1])
        out["t"][cols], out["a"][cols] = res.x[:, 2], res.x[:, 3]
        out["s"][cols] = np.sqrt(var_tt)
        converged[cols] = res.converged
        n_iter[cols] = res.n_iter

    chunks = [fit_cols[i : i + chunk_pixels] for i in range(0, fit_cols.size, chunk_pixels)]
    if workers == 1:
        for cols in chunks:
            solve(cols)
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(solve, chunks))
    return PerPixelFit(
        out["t"].reshape(shape),
        out["a"].reshape(shape),
        out["n"].reshape(shape),
        out["k"].reshape(shape),
        out["s"].reshape(shape),
        converged.reshape(shape),
        n_iter.reshape(shape),
    )


def starting_points(
    residuals: PixelResiduals,
    labels: npt.NDArray[np.generic],
    priors: dict[int, MaterialPrior],
    ambient_k: float,
    constants: PlanckConstants,
) -> FloatArray:
    """Per-pixel starting point: the material's prior ``n, k``, the scene's ``T_amb`` and closed-form ``T_obj``.

    Parameters
    ----------
    residuals
        The pixels' residual function (its signals, weights and angles are used).
    labels
        (Q,) ``METAL`` or ``DIELECTRIC`` of each pixel.
    priors
        Starting ``n, k`` per material (the medians).
    ambient_k
        Starting reflected temperature, kelvin.
    constants
        Camera signal constants.

    Returns
    -------
    numpy.ndarray
        (Q, 4) ``(ln n, ln k, T_obj, T_amb)``; ``T_obj`` is the brightest view where the closed form
        fails.
    """
    Q = labels.size
    x0 = np.empty((Q, 4))
    for L in (METAL, DIELECTRIC):
        sel = labels == L
        x0[sel, 0], x0[sel, 1] = math.log(priors[L].n), math.log(priors[L].k)
    x0[:, 3] = ambient_k
    eps = emissivity_and_gradient(residuals.cos_theta, np.exp(x0[:, 0:1]), np.exp(x0[:, 1:2]))[0]
    S_a = float(signal_from_temperature(ambient_k, constants))
    W = residuals.weight**2
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = np.einsum("qf,qf->q", W * eps, residuals.signal - S_a) / np.einsum("qf,qf->q", W * eps, eps)
    t = temperature_from_signal(S_a + delta, constants)
    brightest = np.nanmax(
        np.where(residuals.weight > 0, temperature_from_signal(residuals.signal, constants), np.nan), axis=1
    )
    x0[:, 2] = np.where(np.isfinite(t), t, brightest)
    return x0


def _inverse_diagonal(matrices: FloatArray) -> FloatArray:
    """Diagonal of each (D, D) inverse of ``matrices`` (P, D, D); inf where the matrix is singular."""
    out = np.full(matrices.shape[:2], np.inf)
    det_ok = np.abs(np.linalg.det(matrices)) > 0
    if det_ok.any():
        inv = np.linalg.inv(matrices[det_ok])
        out[det_ok] = np.einsum("pii->pi", inv)
    return out
