"""The robust point-to-plane least squares: the losses, their IRLS weights, the automatic loss scale, the
inlier band, and the Levenberg–Marquardt solve that minimises ``Σ w ρ(r²)``.

A loss ``ρ`` of the squared residual enters by iteratively re-weighted least squares (IRLS): each
linearisation weights a point by ``ρ'(r²)``, ``1`` for the linear loss, ``min(1, s / |r|)`` for Huber's,
``1 / (1 + (r / s)²)`` for Cauchy's (``s`` the loss scale, metres).
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.calib._lm import damped_step
from thermomap.calib.observation import MAD_TO_SIGMA
from thermomap.calib.problem import StackedPlanes
from thermomap.geometry import Transform

__all__ = [
    "LossName",
    "auto_scale",
    "check_loss",
    "inlier_mask",
    "robust_cost",
    "robust_weights",
    "solve_robust",
]

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]
LossName = Literal["huber", "cauchy", "linear"]

# Huber's and Cauchy's 95 %-efficiency tuning constants, in units of the residuals' robust sigma.
_AUTO_SCALE_FACTOR = {"huber": 1.345, "cauchy": 2.385, "linear": 1.0}
# Points farther than this many robust sigmas (1.4826 MAD, per plane) from their plane's median residual are
# outliers; the band is never narrower than _MIN_INLIER_BAND_M (noise-free data).
_INLIER_SIGMAS = 3.0
_MIN_INLIER_BAND_M = 1e-4


def check_loss(loss: str) -> None:
    """Raise ``ValueError`` unless ``loss`` is one of the losses (:data:`LossName`)."""
    if loss not in _AUTO_SCALE_FACTOR:
        raise ValueError(f"loss must be one of {sorted(_AUTO_SCALE_FACTOR)}, got {loss!r}")


def robust_weights(residuals_m: Array, loss: LossName, scale_m: float) -> Array:
    """IRLS weights ``ρ'(r²)`` of the robust loss, in (0, 1]."""
    if loss == "linear":
        return np.ones_like(residuals_m)
    z = np.abs(residuals_m) / scale_m
    if loss == "huber":
        out: Array = 1.0 / np.maximum(z, 1.0)
        return out
    out = 1.0 / (1.0 + z * z)
    return out


def robust_cost(residuals_m: Array, weights: Array, loss: LossName, scale_m: float) -> float:
    """``Σ w ρ(r²)`` in m² (``ρ(z) = z`` for the linear loss)."""
    z = residuals_m * residuals_m
    if loss == "linear":
        rho = z
    elif loss == "huber":
        a = np.abs(residuals_m)
        rho = np.where(a <= scale_m, z, 2.0 * scale_m * a - scale_m * scale_m)
    else:
        rho = scale_m * scale_m * np.log1p(z / (scale_m * scale_m))
    return float(weights @ rho)


def inlier_mask(stacked: StackedPlanes, residuals_m: Array) -> npt.NDArray[np.bool_]:
    """Points within 3 robust sigmas of their plane's median residual (sigma per plane: 1.4826 MAD)."""
    median = stacked.segment_median(residuals_m)
    dev = np.abs(residuals_m - median[stacked.plane_index])
    sigma = MAD_TO_SIGMA * stacked.segment_median(dev)
    band = np.maximum(_INLIER_SIGMAS * sigma, _MIN_INLIER_BAND_M)
    out: npt.NDArray[np.bool_] = dev <= band[stacked.plane_index]
    return out


def auto_scale(residuals_m: Array, loss: LossName) -> float:
    """The loss scale for ``loss``, metres: its 95 %-efficiency constant times the residuals' robust sigma
    (1.4826 MAD), at least 1 µm."""
    sigma = _robust_sigma(residuals_m)
    return max(_AUTO_SCALE_FACTOR[loss] * sigma, 1e-6)


def _robust_sigma(residuals_m: Array) -> float:
    return MAD_TO_SIGMA * float(np.median(np.abs(residuals_m - np.median(residuals_m))))


def solve_robust(
    stacked: StackedPlanes,
    initial: Transform,
    point_weights: Array,
    loss: LossName,
    scale_m: float,
    max_iterations: int,
    ftol: float,
    xtol: float,
    range_m: float,
) -> tuple[Transform, int, bool, Array]:
    """Minimise ``Σ w ρ(r²)`` over ``T_cam_lidar`` by Levenberg–Marquardt from ``initial``.

    Damped Gauss–Newton with Marquardt's diagonal scaling; the robust loss by IRLS weights. Each step solves
    ``(H + λ diag(H)) δ = −g`` with ``H = Jᵀ W J`` and ``g = Jᵀ W r``, ``W`` the point weights times
    ``ρ'(r²)`` (so ``2g`` is the exact gradient of the robust cost); a step is accepted when the robust cost
    decreases (λ ÷ 10), rejected otherwise (λ × 10).

    Parameters
    ----------
    stacked
        The problem's points and planes.
    initial
        Starting transform.
    point_weights
        (N,) weights ``w`` of the points (pair weights, zero for rejected points).
    loss, scale_m
        The robust loss and its scale, metres.
    max_iterations, ftol, xtol, range_m
        As for :func:`thermomap.calib.extrinsic.refine_extrinsic`; ``range_m`` scales the translation in the
        step test.

    Returns
    -------
    The transform, the number of iterations, whether it converged, and the cost history.
    """
    T = initial
    q = stacked.transformed_3n(T)
    r = stacked.residuals_3n(q)
    cost = robust_cost(r, point_weights, loss, scale_m)
    history = [cost]
    lam = 1e-3
    step_scale = np.array([1.0 / range_m] * 3 + [1.0] * 3)
    converged = False
    iterations = 0
    need_linearisation = True
    H = np.zeros((6, 6))
    g = np.zeros(6)
    while iterations < max_iterations:
        if need_linearisation:
            w = point_weights * robust_weights(r, loss, scale_m)
            J = stacked.jacobian_6n(q)
            Jw = J * w
            H = Jw @ J.T
            g = Jw @ r
            need_linearisation = False
        iterations += 1
        delta = damped_step(H, g, lam, "extrinsic refinement")
        if delta is None:
            lam *= 10.0
            continue
        T_new = Transform.exp(delta) @ T
        q_new = stacked.transformed_3n(T_new)
        r_new = stacked.residuals_3n(q_new)
        cost_new = robust_cost(r_new, point_weights, loss, scale_m)
        step = float(np.linalg.norm(delta * step_scale))
        if cost_new < cost:
            decrease = cost - cost_new
            T, q, r, cost = T_new, q_new, r_new, cost_new
            history.append(cost)
            lam = max(lam / 10.0, 1e-12)
            need_linearisation = True
            if decrease <= ftol * max(cost, 1e-300) or step <= xtol:
                converged = True
                break
        else:
            if step <= xtol or cost - cost_new == 0.0:
                converged = True
                break
            lam *= 10.0
            if lam > 1e12:
                logger.debug("extrinsic LM: damping exceeded 1e12 without decrease; at a minimum")
                converged = True
                break
    if not converged:
        logger.warning("extrinsic refinement did not converge in %d iterations", max_iterations)
    return T, iterations, converged, np.array(history)
