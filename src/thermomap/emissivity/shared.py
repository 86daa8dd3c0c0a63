"""Stage 1 of the constrained fit: the shared parameters by Levenberg–Marquardt on the profiled cost.

The shared parameters are ``g = (T_amb, ln n_0, ln k_0, ln n_1, ln k_1, ...)``: one reflected
temperature for the scene and one ``n, k`` per material region. Every pixel's ``T_obj`` is profiled
out in closed form (:func:`~thermomap.emissivity.profile.profile_region`), so the cost is a sum over
a sample of each region's pixels of their reduced χ², plus weak log-normal priors on ``n, k``, an
optional prior on ``T_amb`` and, for regions in thermal contact, a prior on the difference of their
mean temperatures. ``n = exp(q_n)`` and ``k = exp(q_k)`` keep the constants positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.emissivity.model import EmissivityTable
from thermomap.emissivity.profile import RegionProfile, ViewSums, profile_region
from thermomap.errors import CalibrationError
from thermomap.radiometry import (
    PlanckConstants,
    signal_derivative,
    signal_from_temperature,
    temperature_from_signal,
)

__all__ = ["SharedProblem"]

FloatArray = npt.NDArray[np.float64]

_LOG_BOUND = 12.0  # |ln n|, |ln k| beyond this is no material: such trial steps are rejected
_DECREMENT_TOL = 1e-6  # in units of χ²/2: far below any statistical meaning


@dataclass
class SharedProblem:
    """The shared parameters ``g = (T_amb, ln n_0, ln k_0, ln n_1, ...)`` over region samples.

    Attributes
    ----------
    views
        One sample of pixels per region, in the order of ``g``.
    prior_mean, prior_sigma
        Priors on every entry of ``g`` (``inf`` sigma: no prior, the mean only starts the fit).
    constants
        Camera signal constants.
    contact_sigma_k
        ``None``, or the standard deviation in kelvin of the prior on the difference of the
        regions' mean temperatures (thermal contact).
    """

    views: list[ViewSums]
    prior_mean: FloatArray
    prior_sigma: FloatArray  # inf: no prior
    constants: PlanckConstants
    contact_sigma_k: float | None = None

    def tables(self, params: FloatArray) -> list[EmissivityTable]:
        """Every region's emissivity table at the shared parameters ``params``."""
        return [
            EmissivityTable.build(math.exp(params[1 + 2 * i]), math.exp(params[2 + 2 * i]))
            for i in range(len(self.views))
        ]

    def evaluate(
        self, params: FloatArray, noise_k: float, derivatives: bool
    ) -> tuple[float, FloatArray, FloatArray, list[RegionProfile]]:
        """Cost (χ²/2 with priors), Gauss–Newton matrix and gradient at ``params``, and the per-pixel profiles.

        ``noise_k`` scales the residuals (kelvin); without ``derivatives`` the matrix and gradient
        hold only the priors' part.
        """
        G = params.size
        H = np.zeros((G, G))
        grad = np.zeros(G)
        cost = 0.0
        profiles = []
        mean_t = []
        mean_dt = []
        S_amb = float(signal_from_temperature(params[0], self.constants))
        for i, (views, table) in enumerate(zip(self.views, self.tables(params), strict=True)):
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # bad trial points: NaN cost
                prof = profile_region(views, table, float(params[0]), self.constants, derivatives)
            profiles.append(prof)
            cost += 0.5 * float(prof.rss.sum()) / noise_k**2
            idx = np.array([0, 1 + 2 * i, 2 + 2 * i])
            if self.contact_sigma_k is not None:
                t_obj = temperature_from_signal(S_amb + prof.delta, self.constants)
                mean_t.append(float(np.mean(t_obj)))
                if derivatives:
                    assert prof.dS_obj is not None
                    dt = np.zeros(G)
                    dt[idx] = np.mean(prof.dS_obj / signal_derivative(t_obj, self.constants)[:, None], axis=0)
                    mean_dt.append(dt)
            if derivatives:
                assert prof.hessian is not None and prof.gradient is not None
                H[np.ix_(idx, idx)] += prof.hessian.sum(axis=0) / noise_k**2
                grad[idx] += prof.gradient.sum(axis=0) / noise_k**2
        finite = np.isfinite(self.prior_sigma)
        inv_var = np.where(finite, 1.0 / np.where(finite, self.prior_sigma, 1.0) ** 2, 0.0)
        resid = params - self.prior_mean
        cost += 0.5 * float(inv_var @ (resid * resid))
        H[np.diag_indices(G)] += inv_var
        grad += inv_var * resid
        if self.contact_sigma_k is not None:
            # thermal contact: the regions' mean temperatures differ by N(0, σ_contact)
            for a in range(len(mean_t) - 1):
                r_c = (mean_t[a] - mean_t[a + 1]) / self.contact_sigma_k
                cost += 0.5 * r_c * r_c
                if derivatives:
                    J_c = (mean_dt[a] - mean_dt[a + 1]) / self.contact_sigma_k
                    H += np.outer(J_c, J_c)
                    grad += J_c * r_c
        return cost, H, grad, profiles

    def solve(self, start: FloatArray, noise_k: float, max_iter: int) -> tuple[FloatArray, int, bool]:
        """Levenberg–Marquardt on the profiled cost from ``start``; returns the solution, iterations and convergence.

        Raises
        ------
        CalibrationError
            If the cost at ``start`` is not finite.
        """
        g = start.copy()
        cost, H, grad, _ = self.evaluate(g, noise_k, True)
        if not math.isfinite(cost):
            raise CalibrationError("emissivity fit: the starting point gives non-finite residuals")
        lam, nu = 1e-4, 2.0
        for it in range(1, max_iter + 1):
            if _newton_decrement(H, grad) < _DECREMENT_TOL:
                return g, it - 1, True
            damped = H + lam * np.diag(np.diag(H))
            try:
                step = np.linalg.solve(damped, -grad)
            except np.linalg.LinAlgError:
                step = np.full_like(g, np.nan)
            g_new = g + step
            ok = (
                bool(np.all(np.isfinite(step)))
                and g_new[0] > 0
                and bool(np.all(np.abs(g_new[1:]) < _LOG_BOUND))
            )
            if ok:
                cost_new, H_new, grad_new, _ = self.evaluate(g_new, noise_k, True)
                ok = math.isfinite(cost_new) and cost_new <= cost and bool(np.all(np.isfinite(H_new)))
            if ok:
                g, cost, H, grad = g_new, cost_new, H_new, grad_new
                lam, nu = max(lam / 3.0, 1e-12), 2.0
            else:
                lam *= nu
                nu *= 2.0
                if lam > 1e12:
                    return g, it, _newton_decrement(H, grad) < 1e3 * _DECREMENT_TOL
        return g, max_iter, False

    def residual_noise_k(self, params: FloatArray) -> float:
        """Residual noise in kelvin at ``params``: √(RSS / degrees of freedom) over the samples."""
        _, _, _, profiles = self.evaluate(params, 1.0, False)
        rss = sum(float(p.rss.sum()) for p in profiles)
        n_obs = sum(int(v.m.sum()) for v in self.views)
        n_par = sum(int(v.m.size) for v in self.views) + params.size
        return max(math.sqrt(rss / max(n_obs - n_par, 1)), 1e-9)


def _newton_decrement(hessian: FloatArray, gradient: FloatArray) -> float:
    """``½ gᵀ H⁻¹ g``: how much the cost (in units of χ²/2) could still fall."""
    try:
        return 0.5 * float(gradient @ np.linalg.solve(hessian, gradient))
    except np.linalg.LinAlgError:
        return math.inf
