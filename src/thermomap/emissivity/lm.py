"""A batched Levenberg–Marquardt solver for many small, independent least-squares problems.

Each of ``P`` problems (one per pixel) has ``D`` parameters and ``M`` residuals. Every iteration
forms all ``P`` normal equations ``(JᵀJ + λ·D) δ = −Jᵀr`` at once (``D``: the largest
``diag(JᵀJ)`` met so far, as in MINPACK), solves the ``(P, D, D)``
stack with :func:`numpy.linalg.solve`, evaluates every trial point in one call of the residual
function and accepts or rejects each problem's step on its own, with its own damping ``λ``
(Nielsen's update: shrink after a good step, double the growth factor after each rejection).
Problems that have converged leave the active set, so late iterations only touch the hard ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["BatchedLMResult", "ResidualFn", "batched_least_squares"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

ResidualFn = Callable[[FloatArray, IntArray], tuple[FloatArray, FloatArray]]
"""``fun(x, idx) -> (r, J)``: residuals ``(Q, M)`` and Jacobian ``(Q, M, D)`` of problems ``idx`` (Q,)
at parameters ``x`` (Q, D). Missing residuals are returned as 0 with a zero Jacobian row; a trial
point outside the model's domain returns a non-finite residual (the step is then rejected)."""

_LAMBDA_MAX = 1e16
_DIAG_FLOOR = 1e-300


@dataclass(frozen=True)
class BatchedLMResult:
    """Solutions of a batch of least-squares problems.

    Attributes
    ----------
    x
        (P, D) parameters at the end.
    cost
        (P,) ``½ Σ r²`` at ``x``.
    jtj
        (P, D, D) Gauss–Newton matrix ``JᵀJ`` at ``x`` (its inverse, scaled by the residual
        variance, is the covariance of ``x``).
    n_iter
        (P,) iterations each problem took.
    converged
        (P,) the cost, the step or the gradient met its tolerance (otherwise the iteration limit was
        reached or the damping ran away).
    """

    x: FloatArray
    cost: FloatArray
    jtj: FloatArray
    n_iter: IntArray
    converged: BoolArray


def batched_least_squares(
    fun: ResidualFn,
    x0: npt.ArrayLike,
    *,
    max_iter: int = 100,
    ftol: float = 1e-12,
    xtol: float = 1e-10,
    gtol: float = 1e-12,
    lambda0: float = 1e-3,
) -> BatchedLMResult:
    """Minimise ``½‖r_p(x_p)‖²`` for every problem ``p`` by Levenberg–Marquardt.

    Parameters
    ----------
    fun
        Residuals and Jacobian of a subset of the problems (see :data:`ResidualFn`).
    x0
        (P, D) starting points; the residuals at ``x0`` must be finite.
    max_iter
        Maximum number of iterations per problem (each evaluates ``fun`` once at the trial points).
    ftol
        Stop when an accepted step lowers the cost by less than ``ftol · cost``.
    xtol
        Stop when an accepted step is shorter than ``xtol · (‖x‖ + xtol)``.
    gtol
        Stop when ``max |Jᵀr|`` falls below ``gtol``.
    lambda0
        Initial damping relative to the scaling ``D``.

    Returns
    -------
    BatchedLMResult
        The solutions; problems that did not converge keep their best point.

    Raises
    ------
    ValueError
        If ``x0`` is not a finite 2-D array, ``fun`` returns the wrong shapes or the residuals at
        ``x0`` are not finite.
    """
    x = _check_start(x0)
    P, D = x.shape
    all_idx = np.arange(P, dtype=np.intp)
    r, J = fun(x, all_idx)
    _check_outputs(r, J, P, D)
    if not np.all(np.isfinite(r)) or not np.all(np.isfinite(J)):
        raise ValueError("residuals and Jacobian at x0 must be finite")
    cost = 0.5 * np.einsum("pm,pm->p", r, r)
    H, g = _normal(J, r)
    lam = np.full(P, float(lambda0))
    nu = np.full(P, 2.0)
    n_iter = np.zeros(P, dtype=np.intp)
    converged = np.max(np.abs(g), axis=1) < gtol
    active = ~converged
    eye = np.eye(D)
    scale = np.einsum("pii->pi", H).copy()
    with np.errstate(over="ignore", invalid="ignore"):  # trial points may overflow: they are rejected
        for _ in range(max_iter):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            n_iter[idx] += 1
            Hi, gi = H[idx], g[idx]
            # Marquardt scaling by the largest diag(JᵀJ) seen so far (as MINPACK): a parameter whose
            # column fades away (k → 0) keeps its damping instead of taking an unbounded step
            scale[idx] = np.maximum(scale[idx], np.einsum("pii->pi", Hi))
            diag = np.maximum(scale[idx], _DIAG_FLOOR)
            A = Hi + lam[idx, None, None] * diag[:, :, None] * eye
            step = _solve(A, -gi)
            x_try = x[idx] + step
            r_try, J_try = fun(x_try, idx)
            cost_try = 0.5 * np.einsum("pm,pm->p", r_try, r_try)
            ok = np.isfinite(cost_try) & np.all(np.isfinite(J_try), axis=(1, 2)) & (cost_try <= cost[idx])
            # gain ratio: actual / predicted decrease; predicted = ½ δᵀ(λ·diag·δ − g)
            predicted = 0.5 * np.einsum("pi,pi->p", step, lam[idx, None] * diag * step - gi)
            rho = np.where(predicted > 0, (cost[idx] - cost_try) / np.maximum(predicted, _DIAG_FLOOR), 0.0)

            acc = idx[ok]
            decrease = cost[acc] - cost_try[ok]
            step_ok = step[ok]
            old_cost = cost[acc]
            x[acc] = x_try[ok]
            cost[acc] = cost_try[ok]
            H[acc], g[acc] = _normal(J_try[ok], r_try[ok])
            lam[acc] *= np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho[ok] - 1.0) ** 3)
            nu[acc] = 2.0
            rej = idx[~ok]
            lam[rej] *= nu[rej]
            nu[rej] *= 2.0

            x_norm = np.linalg.norm(x[acc], axis=1)
            done = (
                (decrease <= ftol * old_cost)
                | (np.linalg.norm(step_ok, axis=1) <= xtol * (x_norm + xtol))
                | (np.max(np.abs(g[acc]), axis=1) < gtol)
            )
            converged[acc[done]] = True
            active[acc[done]] = False
            active[rej[lam[rej] > _LAMBDA_MAX]] = False
    return BatchedLMResult(x, cost, H, n_iter, converged)


def _normal(J: FloatArray, r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``JᵀJ`` (P, D, D) and ``Jᵀr`` (P, D) by batched matrix products."""
    Jt = J.transpose(0, 2, 1)
    return np.matmul(Jt, J), np.matmul(Jt, r[..., None])[..., 0]


def _solve(A: FloatArray, b: FloatArray) -> FloatArray:
    """Solve the stack ``A δ = b``; singular systems get a zero step (and are rejected by the caller)."""
    try:
        return np.asarray(np.linalg.solve(A, b[..., None])[..., 0], dtype=np.float64)
    except np.linalg.LinAlgError:
        out = np.zeros_like(b)
        for i in range(A.shape[0]):  # only on the rare batch that holds a singular system
            try:
                out[i] = np.linalg.solve(A[i], b[i])
            except np.linalg.LinAlgError:
                out[i] = 0.0
        return out


def _check_start(x0: npt.ArrayLike) -> FloatArray:
    x = np.array(x0, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"x0 must have shape (P, D) with D >= 1, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x0 must be finite")
    return x


def _check_outputs(r: FloatArray, J: FloatArray, P: int, D: int) -> None:
    if r.ndim != 2 or r.shape[0] != P:
        raise ValueError(f"fun must return residuals of shape ({P}, M), got {r.shape}")
    if J.shape != (P, r.shape[1], D):
        raise ValueError(f"fun must return a Jacobian of shape ({P}, {r.shape[1]}, {D}), got {J.shape}")
