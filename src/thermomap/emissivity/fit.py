"""Temperature correction of metal and dielectric pixels: the constrained multi-view fit.

Model (seed, equations 6-9): view ``f`` of pixel ``p`` measures
``S_fp = ε(θ_fp; n_r, k_r)·S(T_p) + (1 − ε(θ_fp; n_r, k_r))·S(T_amb)``.

The seed fits ``p = {n, k, T_obj, T_amb}`` for every pixel on its own (:mod:`.perpixel`). For bare
metal that problem is nearly singular: with ``|N| ≫ 1``, ``ε(θ) ≈ ε_n·(cos θ + 1/cos θ)/2`` has a
shape that hardly depends on ``n, k``, so ``ε_n`` trades against ``T_obj − T_amb``. This module uses
the constraints the physics gives:

- ``T_amb`` is one number for the scene (what every surface reflects, after reflection removal);
- ``n, k`` are shared by every pixel of a material region (metal, dielectric);
- per pixel only ``T_obj`` is free, so per-pixel problems are one-dimensional and well posed;
- ``n = exp(q_n)``, ``k = exp(q_k)`` keeps them positive (a smooth bound), and weak log-normal priors
  bound the directions the data cannot see.

Even so one direction stays almost unobservable for bare aluminium (``n = 30, k = 45``) seen up to
70°: ``T_amb + 10 mK`` with ``n × 0.25, k × 0.8`` and ``T_obj(metal) + 3.8 K`` changes the signals by
a few µK rms.
The dielectric pixels pin ``T_amb`` only to some 30 mK (their ``k`` trades against it in turn), so
from radiometry alone the metal temperature is known to a few kelvin, and the reported uncertainty
says so. Two scene constraints remove the ambiguity, when they hold: a measured reflected
temperature (``FitOptions.ambient_k``, to a few mK, e.g. with a reflector as in ASTM E1862) or
thermal contact between the regions (``FitOptions.contact_sigma_k``: tape on a heated plate is
within about a kelvin of the plate, a prior on the difference of the regions' mean temperatures).

Stage 1 estimates the shared parameters from a sample of interior pixels of each region (pixels
near a material border mix two materials through the optics): each pixel's ``T_obj`` is eliminated
in closed form (variable projection; with Kaufman's Jacobian the normal equations are the Schur
complement of the per-pixel blocks), the per-pixel sums over views come from sparse products with
angle tables (:class:`~thermomap.emissivity.model.AngleLookup`), and a Levenberg–Marquardt on the
few shared parameters converges in a handful of iterations. The residual noise is then measured,
the sample trimmed of pixels that fit badly and the fit repeated. Stage 2 solves every pixel's
``T_obj`` in closed form (the model is linear in ``S(T_obj)`` once the shared parameters are fixed)
with its uncertainty: the pixel's own residual noise plus the shared parameters' covariance
propagated through the closed form.

Residuals are expressed in kelvin (signal residual divided by ``dS/dT`` at the measurement) so that
the camera's NETD is the noise of every view.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.ndimage import binary_erosion

from thermomap.emissivity.classify import (
    DIELECTRIC,
    LABEL_NAMES,
    METAL,
    UNKNOWN,
    check_stack,
    classify_checked,
    run_chunks,
)
from thermomap.emissivity.model import GRID_SIZE, AngleLookup, EmissivityTable
from thermomap.emissivity.viewing import border_distance_in_views
from thermomap.errors import CalibrationError
from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    PlanckConstants,
    normal_emissivity,
    signal_derivative,
    signal_from_temperature,
    temperature_from_signal,
)

__all__ = [
    "EmissivityResult",
    "FitOptions",
    "MaterialFit",
    "MaterialPrior",
    "correct_emissivity",
    "estimate_ambient",
    "fit_constrained",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_CHUNK_PIXELS = 2048  # pixels per chunk: the (F, chunk) temporaries stay in cache
_LOG_BOUND = 12.0  # |ln n|, |ln k| beyond this is no material: such trial steps are rejected
_FIRST_PASS_ITER = 30
_DECREMENT_TOL = 1e-6  # in units of χ²/2: far below any statistical meaning


@dataclass(frozen=True)
class MaterialPrior:
    """A weak log-normal prior on a material's ``n`` and ``k``.

    Attributes
    ----------
    n, k
        Prior medians (also the starting point).
    sigma_log_n, sigma_log_k
        Standard deviations of ``ln n`` and ``ln k``.
    """

    n: float
    k: float
    sigma_log_n: float
    sigma_log_k: float

    def __post_init__(self) -> None:
        if not (self.n > 0 and self.k > 0 and self.sigma_log_n > 0 and self.sigma_log_k > 0):
            raise ValueError(f"prior needs n, k and both sigmas > 0, got {self}")


# Metals in the 8-14 µm band: n ~ 5-50, k ~ 10-100 (ε_n 0.01-0.2); dielectrics: n ~ 1.3-2, k < 0.5.
DEFAULT_PRIORS = {
    METAL: MaterialPrior(n=20.0, k=35.0, sigma_log_n=1.5, sigma_log_k=1.5),
    DIELECTRIC: MaterialPrior(n=1.5, k=0.1, sigma_log_n=0.5, sigma_log_k=1.5),
}


@dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit_constrained`.

    Attributes
    ----------
    netd_k
        The camera's noise in kelvin: the starting noise level of stage 1 (the noise is then measured).
    ambient_k
        Known reflected (ambient) temperature in kelvin, used as a prior; ``None`` to estimate it.
    ambient_sigma_k
        Standard deviation of that prior (``inf``: only a starting point).
    priors
        Priors on ``n, k`` per material label.
    contact_sigma_k
        ``None``, or the regions are parts of one body in thermal contact (tape on a heated plate):
        a prior ``N(0, σ²)`` on the difference of their mean temperatures, in kelvin.
    max_sample_pixels
        Pixels per region used to estimate the shared parameters.
    border_px
        Pixels closer than this to another label or the mask border are kept out of the sample.
    max_chi2
        Sample pixels whose reduced χ² exceeds this many times the median are dropped before the refit.
    max_iter
        Iteration limit of the stage-1 Levenberg–Marquardt.
    """

    netd_k: float = 0.03
    ambient_k: float | None = None
    ambient_sigma_k: float = math.inf
    priors: dict[int, MaterialPrior] = field(default_factory=lambda: dict(DEFAULT_PRIORS))
    contact_sigma_k: float | None = None
    max_sample_pixels: int = 10000
    border_px: int = 2
    max_chi2: float = 4.0
    max_iter: int = 200

    def __post_init__(self) -> None:
        if not (math.isfinite(self.netd_k) and self.netd_k > 0):
            raise ValueError(f"netd_k must be > 0, got {self.netd_k}")
        if self.ambient_k is not None and not (math.isfinite(self.ambient_k) and self.ambient_k > 0):
            raise ValueError(f"ambient_k must be a positive temperature, got {self.ambient_k}")
        if not self.ambient_sigma_k > 0:
            raise ValueError(f"ambient_sigma_k must be > 0, got {self.ambient_sigma_k}")
        if self.contact_sigma_k is not None and not self.contact_sigma_k > 0:
            raise ValueError(f"contact_sigma_k must be > 0 or None, got {self.contact_sigma_k}")
        if self.max_sample_pixels < 1 or self.border_px < 0 or self.max_iter < 1 or not self.max_chi2 > 1:
            raise ValueError("max_sample_pixels and max_iter must be >= 1, border_px >= 0 and max_chi2 > 1")


@dataclass(frozen=True)
class MaterialFit:
    """Shared optical constants estimated for one material region.

    Attributes
    ----------
    label
        ``METAL`` or ``DIELECTRIC``.
    n, k
        Effective refractive index and extinction coefficient over the camera band.
    covariance_log_nk
        (2, 2) covariance of ``(ln n, ln k)``.
    normal_emissivity, sigma_normal_emissivity
        ``ε_n = 4n / ((n + 1)² + k²)`` and its standard deviation.
    n_sample_pixels
        Pixels used to estimate ``n, k`` (after trimming).
    n_pixels
        Pixels of the region that were corrected.
    """

    label: int
    n: float
    k: float
    covariance_log_nk: FloatArray
    normal_emissivity: float
    sigma_normal_emissivity: float
    n_sample_pixels: int
    n_pixels: int

    @property
    def name(self) -> str:
        return LABEL_NAMES[self.label]


@dataclass(frozen=True)
class EmissivityResult:
    """Material map, corrected temperatures and their uncertainties; images share the pixel shape.

    Attributes
    ----------
    labels
        ``METAL``, ``DIELECTRIC`` or ``UNKNOWN`` (int8).
    score
        Classification evidence (> 0 metal), NaN outside the mask.
    corrected_k
        Corrected surface temperature in kelvin; NaN where not corrected (UNKNOWN, outside the
        mask, too few views, or a signal that cannot be inverted).
    sigma_k
        Standard deviation of ``corrected_k`` in kelvin: the pixel's own noise and the shared
        parameters' uncertainty (common to a whole region).
    sigma_noise_k
        The pixel's own part of ``sigma_k`` (independent between pixels), kelvin.
    apparent_k
        Mean apparent temperature over the views (what an ``ε = 1`` camera shows), kelvin.
    residual_rms_k
        Per-pixel RMS of the fit residuals, kelvin.
    n_views
        Valid views per pixel.
    materials
        One :class:`MaterialFit` per region.
    ambient_k, sigma_ambient_k
        Shared reflected temperature and its standard deviation, kelvin.
    noise_k
        Residual noise of the stage-1 fit, kelvin (compare with the camera's NETD).
    covariance
        Covariance of the shared parameters ``(T_amb, ln n, ln k per material...)``.
    iterations
        Stage-1 iterations (all passes).
    converged
        Stage 1 met its tolerance.
    """

    labels: npt.NDArray[np.int8]
    score: FloatArray
    corrected_k: FloatArray
    sigma_k: FloatArray
    sigma_noise_k: FloatArray
    apparent_k: FloatArray
    residual_rms_k: FloatArray
    n_views: IntArray
    materials: tuple[MaterialFit, ...]
    ambient_k: float
    sigma_ambient_k: float
    noise_k: float
    covariance: FloatArray
    iterations: int
    converged: bool

    def material(self, label: int) -> MaterialFit:
        """The fit of material ``label``.

        Raises
        ------
        KeyError
            If no region of that material was fitted.
        """
        for m in self.materials:
            if m.label == label:
                return m
        raise KeyError(f"no {LABEL_NAMES.get(label, label)} region was fitted")


# ---------------------------------------------------------------------------------------- view sums


@dataclass(frozen=True)
class _Views:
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
    def of(cls, T: FloatArray, th: FloatArray, constants: PlanckConstants) -> _Views:
        valid = np.isfinite(T) & np.isfinite(th)
        S, W = _signal_and_weight(T, valid, constants)
        sW = W.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_signal = np.einsum("fq,fq->q", W, S) / sW
        Y = np.where(valid, S - mean_signal, 0.0)
        WY = W * Y
        lookup = AngleLookup(np.where(valid, th, np.nan))
        return cls(
            lookup.sum_matrix(W),
            lookup.sum_matrix(WY),
            sW,
            WY.sum(axis=0),
            np.einsum("fq,fq->q", WY, Y),
            mean_signal,
            valid.sum(axis=0),
        )

    def rows(self, keep: BoolArray) -> _Views:
        return _Views(
            self.KW[keep],
            self.KWY[keep],
            self.sW[keep],
            self.sWY[keep],
            self.sWYY[keep],
            self.mean_signal[keep],
            self.m[keep],
        )


@dataclass(frozen=True)
class _Profile:
    """Per-pixel results of a region at given shared parameters (``T_obj`` eliminated in closed form)."""

    delta: FloatArray  # S_obj − S_amb
    rss: FloatArray  # Σ W (S − S_amb − Δ ε)², kelvin²
    hessian: FloatArray | None  # (Q, 3, 3) reduced Gauss–Newton blocks for (T_amb, ln n, ln k), unit noise
    gradient: FloatArray | None  # (Q, 3)
    dS_obj: FloatArray | None  # (Q, 3) ∂S_obj/∂(T_amb, ln n, ln k) through the closed form


def _profile(
    views: _Views, table: EmissivityTable, T_amb: float, constants: PlanckConstants, derivs: bool
) -> _Profile:
    """Eliminate every pixel's ``Δ`` and return its residual sum and reduced normal equations.

    With ``d = S − S_amb = y + c`` (``c = S̄ − S_amb``): ``Δ = Σ W ε d / Σ W ε²`` and
    ``RSS = Σ W d² − Δ·Σ W ε d``. Derivatives hold ``Δ`` fixed and project out its column
    (variable projection, Kaufman's Jacobian), which gives the Schur complement of the full problem.
    """
    eps, en, ek = table.eps, table.eps_ln_n, table.eps_ln_k
    S_amb = float(signal_from_temperature(T_amb, constants))
    c = views.mean_signal - S_amb
    cols = (
        [eps * eps, eps, eps * en, eps * ek, en, ek, en * en, en * ek, ek * ek]
        if derivs
        else [eps * eps, eps]
    )
    sw = views.KW @ np.column_stack(cols)
    swy = views.KWY @ np.column_stack([eps, en, ek] if derivs else [eps])
    s_ee, s_e = sw[:, 0], sw[:, 1]
    b = swy[:, 0] + c * s_e
    with np.errstate(invalid="ignore", divide="ignore"):
        delta = b / s_ee
    dd = views.sWYY + 2.0 * c * views.sWY + c * c * views.sW
    rss = np.maximum(dd - delta * b, 0.0)
    if not derivs:
        return _Profile(delta, rss, None, None, None)
    dSa = float(signal_derivative(T_amb, constants))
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
    return _Profile(delta, rss, hessian, gradient, dS_obj)


# ---------------------------------------------------------------------------------------- stage 1


@dataclass
class _Shared:
    """Stage 1: the shared parameters ``g = (T_amb, ln n_0, ln k_0, ln n_1, ...)`` over region samples."""

    views: list[_Views]
    prior_mean: FloatArray
    prior_sigma: FloatArray  # inf: no prior
    constants: PlanckConstants
    contact_sigma_k: float | None = None

    def tables(self, g: FloatArray) -> list[EmissivityTable]:
        return [
            EmissivityTable.build(math.exp(g[1 + 2 * i]), math.exp(g[2 + 2 * i]))
            for i in range(len(self.views))
        ]

    def evaluate(
        self, g: FloatArray, noise_k: float, derivs: bool
    ) -> tuple[float, FloatArray, FloatArray, list[_Profile]]:
        """Cost (χ²/2 with priors), Gauss–Newton matrix and gradient at ``g``, and the per-pixel profiles."""
        G = g.size
        H = np.zeros((G, G))
        grad = np.zeros(G)
        cost = 0.0
        profiles = []
        mean_t = []
        mean_dt = []
        S_amb = float(signal_from_temperature(g[0], self.constants))
        for i, (views, table) in enumerate(zip(self.views, self.tables(g), strict=True)):
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # bad trial points: NaN cost
                prof = _profile(views, table, float(g[0]), self.constants, derivs)
            profiles.append(prof)
            cost += 0.5 * float(prof.rss.sum()) / noise_k**2
            idx = np.array([0, 1 + 2 * i, 2 + 2 * i])
            if self.contact_sigma_k is not None:
                t_obj = temperature_from_signal(S_amb + prof.delta, self.constants)
                mean_t.append(float(np.mean(t_obj)))
                if derivs:
                    assert prof.dS_obj is not None
                    dt = np.zeros(G)
                    dt[idx] = np.mean(prof.dS_obj / signal_derivative(t_obj, self.constants)[:, None], axis=0)
                    mean_dt.append(dt)
            if derivs:
                assert prof.hessian is not None and prof.gradient is not None
                H[np.ix_(idx, idx)] += prof.hessian.sum(axis=0) / noise_k**2
                grad[idx] += prof.gradient.sum(axis=0) / noise_k**2
        finite = np.isfinite(self.prior_sigma)
        inv_var = np.where(finite, 1.0 / np.where(finite, self.prior_sigma, 1.0) ** 2, 0.0)
        resid = g - self.prior_mean
        cost += 0.5 * float(inv_var @ (resid * resid))
        H[np.diag_indices(G)] += inv_var
        grad += inv_var * resid
        if self.contact_sigma_k is not None:
            # thermal contact: the regions' mean temperatures differ by N(0, σ_contact)
            for a in range(len(mean_t) - 1):
                r_c = (mean_t[a] - mean_t[a + 1]) / self.contact_sigma_k
                cost += 0.5 * r_c * r_c
                if derivs:
                    J_c = (mean_dt[a] - mean_dt[a + 1]) / self.contact_sigma_k
                    H += np.outer(J_c, J_c)
                    grad += J_c * r_c
        return cost, H, grad, profiles

    def solve(self, g0: FloatArray, noise_k: float, max_iter: int) -> tuple[FloatArray, int, bool]:
        """Levenberg–Marquardt on the profiled cost; returns the solution, iterations and convergence."""
        g = g0.copy()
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


def _newton_decrement(H: FloatArray, grad: FloatArray) -> float:
    """``½ gᵀ H⁻¹ g``: how much the cost (in units of χ²/2) could still fall."""
    try:
        return 0.5 * float(grad @ np.linalg.solve(H, grad))
    except np.linalg.LinAlgError:
        return math.inf


def _initial_ambient(views: _Views, prior: MaterialPrior, constants: PlanckConstants) -> float:
    """Median over pixels of the intercept of ``S = a + b·ε_prior(θ)``: the signal at zero emissivity."""
    eps = EmissivityTable.build(prior.n, prior.k).eps
    s = views.KW @ np.column_stack([eps, eps * eps])
    s_e, s_ee = s[:, 0], s[:, 1]
    s_ye = views.KWY @ eps
    with np.errstate(invalid="ignore", divide="ignore"):
        det = views.sW * s_ee - s_e * s_e
        intercept = views.mean_signal + (s_ee * views.sWY - s_e * s_ye) / det
    good = np.isfinite(intercept) & (views.m >= 3) & (det > 1e-12 * views.sW * s_ee)
    if not good.any():
        return math.nan
    return float(temperature_from_signal(np.median(intercept[good]), constants))


def estimate_ambient(
    apparent_k: npt.ArrayLike,
    theta_rad: npt.ArrayLike,
    labels: npt.ArrayLike,
    mask: npt.ArrayLike | None = None,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
    max_pixels: int = 20000,
) -> float:
    """A quick estimate of the reflected temperature: the starting point of the fits, kelvin.

    Metal pixels are used when there are any (dielectric ones otherwise): each pixel's signal is
    fitted as ``a + b·ε(θ)`` with the material's prior emissivity curve, and the median intercept
    (the signal the pixel would show at zero emissivity) is returned as a temperature.

    Parameters
    ----------
    apparent_k, theta_rad
        (F, ...) registered stack of apparent temperatures (kelvin) and viewing angles (radians).
    labels
        Material labels of the pixel shape.
    mask
        Optional boolean mask of the pixel shape.
    constants
        Camera signal constants.
    max_pixels
        Pixels used (evenly spaced).

    Returns
    -------
    float
        Kelvin; NaN when no labelled pixel has 3 views.
    """
    T, th, shape = check_stack(apparent_k, theta_rad)
    lab = np.asarray(labels).reshape(-1)
    inside = np.ones(lab.size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).reshape(-1)
    if lab.size != T.shape[1] or inside.size != T.shape[1]:
        raise ValueError(f"labels and mask must have the pixel shape {shape}")
    usable = inside & (np.isfinite(T).sum(axis=0) >= 3)
    for L in (METAL, DIELECTRIC):
        idx = _sample((lab == L) & usable, max_pixels)
        if idx.size:
            return _initial_ambient(_Views.of(T[:, idx], th[:, idx], constants), DEFAULT_PRIORS[L], constants)
    return math.nan


# ---------------------------------------------------------------------------------------- public API


def _sample(eligible: BoolArray, max_pixels: int) -> IntArray:
    idx = np.flatnonzero(eligible)
    if idx.size > max_pixels:
        idx = idx[np.linspace(0, idx.size - 1, max_pixels).round().astype(np.intp)]
    return idx


def _interior(labels: npt.NDArray[np.int8], mask: BoolArray, label: int, border_px: int) -> BoolArray:
    region = (labels == label) & mask
    if labels.ndim == 2 and border_px > 0:
        region = binary_erosion(region, iterations=border_px, border_value=0)
    return np.asarray(region, dtype=bool).reshape(-1)


def fit_constrained(
    apparent_k: npt.ArrayLike,
    theta_rad: npt.ArrayLike,
    labels: npt.ArrayLike,
    *,
    mask: npt.ArrayLike | None = None,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
    options: FitOptions | None = None,
    score: npt.ArrayLike | None = None,
    workers: int | None = None,
) -> EmissivityResult:
    """Correct the temperatures of labelled pixels with the constrained multi-view model.

    Parameters
    ----------
    apparent_k
        (F, H, W) or (F, P) registered apparent temperatures in kelvin (reflections removed); NaN
        where a pixel is not seen in a view.
    theta_rad
        Viewing angles in radians, same shape.
    labels
        ``METAL`` / ``DIELECTRIC`` / ``UNKNOWN`` of the pixel shape (from :func:`classify_materials`).
        Each material is one region with shared ``n, k``.
    mask
        Optional boolean mask of the pixels to correct (e.g. the plate); default: all.
    constants
        Camera signal constants.
    options
        Fit settings (:class:`FitOptions`).
    score
        Optional classification scores, passed through to the result.
    workers
        Threads for the per-pixel stage (``None``: one per CPU, at most 4).

    Returns
    -------
    EmissivityResult
        Corrected map, uncertainties and the shared parameters.

    Raises
    ------
    ValueError
        On inconsistent shapes.
    CalibrationError
        When no labelled pixel has enough views, or the reflected temperature cannot be started.
    """
    T, th, shape = check_stack(apparent_k, theta_rad)
    return _fit(T, th, shape, labels, mask, constants, options or FitOptions(), score, workers)


def _fit(
    T: FloatArray,
    th: FloatArray,
    shape: tuple[int, ...],
    labels: npt.ArrayLike,
    mask: npt.ArrayLike | None,
    constants: PlanckConstants,
    opts: FitOptions,
    score: npt.ArrayLike | None,
    workers: int | None,
) -> EmissivityResult:
    """:func:`fit_constrained` on a stack already checked and flattened by :func:`check_stack`."""
    lab = np.asarray(labels).astype(np.int8)
    if lab.shape != shape:
        raise ValueError(f"labels must have the pixel shape {shape}, got {lab.shape}")
    inside = np.ones(shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if inside.shape != shape:
        raise ValueError(f"mask must have the pixel shape {shape}, got {inside.shape}")
    n_views = np.isfinite(T).sum(axis=0)
    usable = (n_views >= 3) & inside.reshape(-1)
    flat_lab = lab.reshape(-1)

    region_labels = [L for L in (METAL, DIELECTRIC) if np.any((flat_lab == L) & usable)]
    if not region_labels:
        raise CalibrationError("emissivity fit: no metal or dielectric pixel with at least 3 views")
    priors = [opts.priors.get(L, DEFAULT_PRIORS[L]) for L in region_labels]
    views = []
    for L in region_labels:
        eligible = _interior(lab, inside, L, opts.border_px) & usable
        if not eligible.any():  # a region thinner than the border: use what there is
            eligible = (flat_lab == L) & usable
        idx = _sample(eligible, opts.max_sample_pixels)
        views.append(_Views.of(T[:, idx], th[:, idx], constants))

    G = 1 + 2 * len(region_labels)
    prior_mean = np.empty(G)
    prior_sigma = np.empty(G)
    if opts.ambient_k is not None:
        prior_mean[0], prior_sigma[0] = opts.ambient_k, opts.ambient_sigma_k
    else:
        # metal first when present: its intercept is the reflected temperature almost exactly
        prior_mean[0], prior_sigma[0] = _initial_ambient(views[0], priors[0], constants), math.inf
        if not math.isfinite(prior_mean[0]):
            raise CalibrationError("emissivity fit: cannot start the reflected temperature")
    for i, p in enumerate(priors):
        prior_mean[1 + 2 * i : 3 + 2 * i] = (math.log(p.n), math.log(p.k))
        prior_sigma[1 + 2 * i : 3 + 2 * i] = (p.sigma_log_n, p.sigma_log_k)

    problem = _Shared(views, prior_mean, prior_sigma, constants, opts.contact_sigma_k)
    # a first pass (noise assumed, mixed or misfit pixels still in) only needs to get close
    g, iters, _ = problem.solve(prior_mean.copy(), opts.netd_k, min(opts.max_iter, _FIRST_PASS_ITER))
    # measure the noise, drop sample pixels that fit badly (mixed, reflections), refit
    noise_k = _noise(problem, g)
    _, _, _, profiles = problem.evaluate(g, noise_k, False)
    kept = []
    for v, prof in zip(views, profiles, strict=True):
        chi2 = prof.rss / np.maximum(v.m - 1, 1)
        keep = chi2 <= opts.max_chi2 * np.median(chi2)
        kept.append(v.rows(keep))
        logger.debug("emissivity stage 1: keeping %d of %d sample pixels", keep.sum(), keep.size)
    problem = _Shared(kept, prior_mean, prior_sigma, constants, opts.contact_sigma_k)
    g, iters2, converged = problem.solve(g, noise_k, opts.max_iter)
    noise_k = _noise(problem, g)
    _, H, _, _ = problem.evaluate(g, noise_k, True)
    cov = np.asarray(np.linalg.pinv(H), dtype=np.float64)
    if not converged:
        logger.warning(
            "emissivity fit: the shared parameters did not converge in %d iterations", opts.max_iter
        )

    # stage 2: every usable labelled pixel, closed form with the shared parameters fixed. Chunks are
    # contiguous pixel ranges; each pixel reads the tables of its own region (stacked end to end).
    P = T.shape[1]
    T_amb = float(g[0])
    tables = problem.tables(g)
    region = np.full(P, -1, dtype=np.intp)
    covs = np.empty((len(region_labels), 3, 3))
    for i, L in enumerate(region_labels):
        region[(flat_lab == L) & usable] = i
        sub = np.array([0, 1 + 2 * i, 2 + 2 * i])
        covs[i] = cov[np.ix_(sub, sub)]
    stacked = _StackedTables(tables)
    corrected = np.full(P, np.nan)
    sigma = np.full(P, np.nan)
    sigma_noise = np.full(P, np.nan)
    rms = np.full(P, np.nan)

    def run(start: int) -> None:
        cols = slice(start, min(start + _CHUNK_PIXELS, P))
        reg = region[cols]
        use = reg >= 0
        if not use.any():
            return
        out = _correct_chunk(T[:, cols], th[:, cols], stacked, reg.clip(0), T_amb, covs, constants)
        for dst, src in zip((corrected, sigma, sigma_noise, rms), out, strict=True):
            dst[cols] = np.where(use, src, np.nan)

    run_chunks(run, range(0, P, _CHUNK_PIXELS), workers)
    materials = []
    for i, (L, table) in enumerate(zip(region_labels, tables, strict=True)):
        cov_q = covs[i, 1:, 1:]
        eps_n, sigma_eps_n = _normal_emissivity_with_sigma(table.n, table.k, cov_q)
        n_pixels = int(np.count_nonzero(region == i))
        materials.append(
            MaterialFit(L, table.n, table.k, cov_q, eps_n, sigma_eps_n, int(kept[i].m.size), n_pixels)
        )

    lab_out = flat_lab.copy()
    lab_out[~inside.reshape(-1)] = UNKNOWN
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_k = np.where(np.isfinite(T), T, 0.0).sum(axis=0) / n_views
    score_out = (
        np.full(shape, np.nan) if score is None else np.asarray(score, dtype=np.float64).reshape(shape)
    )
    return EmissivityResult(
        labels=lab_out.reshape(shape),
        score=score_out,
        corrected_k=corrected.reshape(shape),
        sigma_k=sigma.reshape(shape),
        sigma_noise_k=sigma_noise.reshape(shape),
        apparent_k=mean_k.reshape(shape),
        residual_rms_k=rms.reshape(shape),
        n_views=n_views.reshape(shape),
        materials=tuple(materials),
        ambient_k=T_amb,
        sigma_ambient_k=math.sqrt(max(float(cov[0, 0]), 0.0)),
        noise_k=noise_k,
        covariance=cov,
        iterations=iters + iters2,
        converged=converged,
    )


def _noise(problem: _Shared, g: FloatArray) -> float:
    """Residual noise in kelvin: √(RSS / degrees of freedom) over the stage-1 sample."""
    _, _, _, profiles = problem.evaluate(g, 1.0, False)
    rss = sum(float(p.rss.sum()) for p in profiles)
    n_obs = sum(int(v.m.sum()) for v in problem.views)
    n_par = sum(int(v.m.size) for v in problem.views) + g.size
    return max(math.sqrt(rss / max(n_obs - n_par, 1)), 1e-9)


@dataclass(frozen=True)
class _StackedTables:
    """Several regions' tables end to end, so that one gather serves pixels of any region."""

    eps: FloatArray
    eps_eps_ln_n: FloatArray  # ε · n ∂ε/∂n
    eps_eps_ln_k: FloatArray  # ε · k ∂ε/∂k

    def __init__(self, tables: list[EmissivityTable]) -> None:
        object.__setattr__(self, "eps", np.concatenate([t.eps for t in tables]))
        object.__setattr__(self, "eps_eps_ln_n", np.concatenate([t.eps * t.eps_ln_n for t in tables]))
        object.__setattr__(self, "eps_eps_ln_k", np.concatenate([t.eps * t.eps_ln_k for t in tables]))


def _correct_chunk(
    T: FloatArray,
    th: FloatArray,
    tables: _StackedTables,
    region: IntArray,
    T_amb: float,
    covs: FloatArray,
    constants: PlanckConstants,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Closed-form ``T_obj``, its standard deviation (total and noise-only) and the residual RMS (all K).

    With ``d = S − S_amb`` and weights ``W``: ``Δ = Σ W ε d / Σ W ε²``, ``RSS = Σ W d² − Δ Σ W ε d``.
    ``region`` (Q,) selects each pixel's table and its (3, 3) block of ``covs`` (shared parameters
    ``T_amb, ln n, ln k``).
    """
    valid = np.isfinite(T)
    S, W = _signal_and_weight(T, valid, constants)
    lookup = AngleLookup(th, offset=region * GRID_SIZE)
    eps = lookup(tables.eps)
    S_amb = float(signal_from_temperature(T_amb, constants))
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
                (1.0 - We.sum(axis=0) / A) * float(signal_derivative(T_amb, constants)),
                -delta * np.einsum("fq,fq->q", W, lookup(tables.eps_eps_ln_n)) / A,
                -delta * np.einsum("fq,fq->q", W, lookup(tables.eps_eps_ln_k)) / A,
            ],
            axis=1,
        )
        var_noise = rms * rms / A
        dS_dT = signal_derivative(t_obj, constants)
        sigma = np.sqrt(var_noise + np.einsum("qi,qij,qj->q", J, covs[region], J)) / dS_dT
        sigma_noise = np.sqrt(var_noise) / dS_dT
    bad = (m < 3) | ~np.isfinite(t_obj)
    for arr in (t_obj, sigma, sigma_noise):
        arr[bad] = np.nan
    return t_obj, sigma, sigma_noise, np.where(m >= 2, rms, np.nan)


def _signal_and_weight(
    T: FloatArray, valid: BoolArray, constants: PlanckConstants
) -> tuple[FloatArray, FloatArray]:
    """Signal ``S(T)`` and weight ``W = (dS/dT)⁻²`` (0 where not valid) from one exponential."""
    c = constants
    T0 = np.where(valid, T, 300.0)
    e = np.exp(c.B / T0)
    em = e - c.F
    S = c.R / em - c.O
    W = T0 * T0 * em * em / (c.R * c.B * e)  # 1 / (dS/dT)
    W *= W
    W[~valid] = 0.0
    return S, W


def _normal_emissivity_with_sigma(n: float, k: float, cov_q: FloatArray) -> tuple[float, float]:
    eps = float(normal_emissivity(n, k))
    denom = (n + 1.0) ** 2 + k * k
    d_n = (4.0 / denom - 8.0 * n * (n + 1.0) / denom**2) * n  # ∂ε_n/∂ln n
    d_k = (-8.0 * n * k / denom**2) * k  # ∂ε_n/∂ln k
    J = np.array([d_n, d_k])
    return eps, float(math.sqrt(max(J @ cov_q @ J, 0.0)))


def correct_emissivity(
    apparent_k: npt.ArrayLike,
    theta_rad: npt.ArrayLike,
    *,
    mask: npt.ArrayLike | None = None,
    labels: npt.ArrayLike | None = None,
    constants: PlanckConstants = DEFAULT_CONSTANTS,
    options: FitOptions | None = None,
    min_score: float = 5.0,
    hotter_than_ambient: bool = True,
    view_pixels: npt.ArrayLike | None = None,
    mixed_px: float = 2.0,
    workers: int | None = None,
) -> EmissivityResult:
    """Classify the pixels (unless ``labels`` are given), drop mixed views and correct the temperatures.

    Parameters
    ----------
    apparent_k, theta_rad, mask, constants, options
        As :func:`fit_constrained`.
    labels
        Known material labels; ``None`` to classify with :func:`classify_materials`.
    min_score, hotter_than_ambient
        Passed to :func:`classify_materials`.
    view_pixels
        (F, H, W, 2) where each reference pixel appears in each view (the registration, e.g.
        :func:`~thermomap.emissivity.viewing.reference_pixels_in_frames`). When given, views in which
        a pixel lies closer than ``mixed_px`` view pixels to another material (or the mask border)
        are left out of the fit: oblique views foreshorten the surface and mix materials at borders.
    mixed_px
        Distance in view pixels below which a view counts as mixed.
    workers
        Threads for the per-pixel work (``None``: one per CPU, at most 4).

    Returns
    -------
    EmissivityResult
    """
    opts = options or FitOptions()
    T, th, shape = check_stack(apparent_k, theta_rad)
    score: FloatArray | None = None
    if labels is None:
        cls = classify_checked(
            T,
            th,
            shape,
            netd_k=opts.netd_k,
            min_score=min_score,
            hotter_than_ambient=hotter_than_ambient,
            mask=mask,
            workers=workers,
        )
        labels, score = cls.labels, cls.score
    if view_pixels is not None:
        lab = np.asarray(labels)
        if len(shape) != 2 or lab.shape != shape:
            raise ValueError(
                f"view_pixels needs an (F, H, W) stack and (H, W) labels, got {shape}, {lab.shape}"
            )
        region = np.where(
            np.ones(shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool), lab, -1
        )
        mixed = ~(border_distance_in_views(region, view_pixels) >= mixed_px).reshape(T.shape)
        T[mixed] = np.nan
        th[mixed] = np.nan
    return _fit(T, th, shape, labels, mask, constants, opts, score, workers)
