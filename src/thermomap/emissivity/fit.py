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

This module holds the entry points and runs the two stages; the pieces live in :mod:`.options`
(settings and priors), :mod:`.profile` (view sums, ``T_obj`` profiled out), :mod:`.ambient` (the
starting ``T_amb``), :mod:`.shared` (stage 1), :mod:`.closed_form` (stage 2) and :mod:`.result`.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt
from scipy.ndimage import binary_erosion

from thermomap.emissivity.ambient import initial_ambient
from thermomap.emissivity.classify import (
    DEFAULT_MAJORITY_SIZE,
    DEFAULT_POOL_SIZE,
    DIELECTRIC,
    METAL,
    UNKNOWN,
    classify_checked,
)
from thermomap.emissivity.closed_form import correct_pixels, normal_emissivity_with_sigma
from thermomap.emissivity.options import DEFAULT_PRIORS, FitOptions
from thermomap.emissivity.profile import ViewSums
from thermomap.emissivity.result import EmissivityResult, MaterialFit
from thermomap.emissivity.shared import SharedProblem
from thermomap.emissivity.stack import check_stack, sample_pixels
from thermomap.emissivity.viewing import border_distance_in_views
from thermomap.errors import CalibrationError
from thermomap.radiometry import DEFAULT_CONSTANTS, PlanckConstants

__all__ = ["correct_emissivity", "fit_constrained"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_FIRST_PASS_ITER = 30
_START_ITER = 10  # iterations of each refit start before the lowest cost is chosen
# Metal (n, k) starts of the refit besides the first pass's point: oxidised (ε_n ≈ 0.1) and clean
# (ε_n ≈ 0.02) sheet; the profiled cost of a metal can have more than one valley.
_METAL_STARTS = ((3.0, 10.0), (60.0, 50.0))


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
    return _fit_checked(T, th, shape, labels, mask, constants, options or FitOptions(), score, workers)


def _fit_checked(
    apparent_k: FloatArray,
    theta_rad: FloatArray,
    pixel_shape: tuple[int, ...],
    labels: npt.ArrayLike,
    mask: npt.ArrayLike | None,
    constants: PlanckConstants,
    options: FitOptions,
    score: npt.ArrayLike | None,
    workers: int | None,
) -> EmissivityResult:
    """:func:`fit_constrained` on a stack already checked and flattened by :func:`check_stack`."""
    lab = np.asarray(labels).astype(np.int8)
    if lab.shape != pixel_shape:
        raise ValueError(f"labels must have the pixel shape {pixel_shape}, got {lab.shape}")
    inside = np.ones(pixel_shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if inside.shape != pixel_shape:
        raise ValueError(f"mask must have the pixel shape {pixel_shape}, got {inside.shape}")
    n_views = np.isfinite(apparent_k).sum(axis=0)
    usable = (n_views >= 3) & inside.reshape(-1)
    flat_lab = lab.reshape(-1)

    region_labels = [L for L in (METAL, DIELECTRIC) if np.any((flat_lab == L) & usable)]
    if not region_labels:
        raise CalibrationError("emissivity fit: no metal or dielectric pixel with at least 3 views")
    priors = [options.priors.get(L, DEFAULT_PRIORS[L]) for L in region_labels]
    views = []
    for L in region_labels:
        eligible = _interior(lab, inside, L, options.border_px) & usable
        if not eligible.any():  # a region thinner than the border: use what there is
            eligible = (flat_lab == L) & usable
        idx = sample_pixels(eligible, options.max_sample_pixels)
        views.append(ViewSums.of(apparent_k[:, idx], theta_rad[:, idx], constants))

    # stage 1: the shared parameters g = (T_amb, ln n, ln k per region) on the samples
    G = 1 + 2 * len(region_labels)
    prior_mean = np.empty(G)
    prior_sigma = np.empty(G)
    if options.ambient_k is not None:
        prior_mean[0], prior_sigma[0] = options.ambient_k, options.ambient_sigma_k
    else:
        # metal first when present: its intercept is the reflected temperature almost exactly
        prior_mean[0], prior_sigma[0] = initial_ambient(views[0], priors[0], constants), math.inf
        if not math.isfinite(prior_mean[0]):
            raise CalibrationError(
                "emissivity fit: the views do not determine the reflected temperature (too narrow a range "
                "of viewing angles?); more oblique views or a known ambient (--ambient-k) would"
            )
    for i, p in enumerate(priors):
        prior_mean[1 + 2 * i : 3 + 2 * i] = (math.log(p.n), math.log(p.k))
        prior_sigma[1 + 2 * i : 3 + 2 * i] = (p.sigma_log_n, p.sigma_log_k)

    problem = SharedProblem(views, prior_mean, prior_sigma, constants, options.contact_sigma_k)
    # a first pass (noise assumed, mixed or misfit pixels still in) only needs to get close
    g, iters, _ = problem.solve(prior_mean.copy(), options.netd_k, min(options.max_iter, _FIRST_PASS_ITER))
    # measure the noise, drop sample pixels that fit badly (mixed, reflections), refit
    noise_k = problem.residual_noise_k(g)
    _, _, _, profiles = problem.evaluate(g, noise_k, False)
    kept = []
    for v, prof in zip(views, profiles, strict=True):
        chi2 = prof.rss / np.maximum(v.m - 1, 1)
        keep = chi2 <= options.max_chi2 * np.median(chi2)
        kept.append(v.rows(keep))
        logger.debug("emissivity stage 1: keeping %d of %d sample pixels", keep.sum(), keep.size)
    problem = SharedProblem(kept, prior_mean, prior_sigma, constants, options.contact_sigma_k)
    # the profiled cost of a metal can have more than one valley: a short pass from the first pass's
    # point and from other metals' n, k on the trimmed sample; the lowest cost goes on
    g_best, best_cost = g, math.inf
    for start in _starts(g, region_labels):
        g_s, iters_s, _ = problem.solve(start, noise_k, min(options.max_iter, _START_ITER))
        cost_s = problem.evaluate(g_s, noise_k, False)[0]
        iters += iters_s
        if cost_s < best_cost:
            g_best, best_cost = g_s, cost_s
    g, iters2, converged = problem.solve(g_best, noise_k, options.max_iter)
    noise_k = problem.residual_noise_k(g)
    _, H, _, _ = problem.evaluate(g, noise_k, True)
    cov = np.asarray(np.linalg.pinv(H), dtype=np.float64)
    if not converged:
        logger.warning(
            "emissivity fit: the shared parameters did not converge in %d iterations", options.max_iter
        )

    # stage 2: every usable labelled pixel, closed form with the shared parameters fixed. Chunks are
    # contiguous pixel ranges; each pixel reads the tables of its own region (stacked end to end).
    P = apparent_k.shape[1]
    T_amb = float(g[0])
    tables = problem.tables(g)
    region = np.full(P, -1, dtype=np.intp)
    covs = np.empty((len(region_labels), 3, 3))
    for i, L in enumerate(region_labels):
        region[(flat_lab == L) & usable] = i
        sub = np.array([0, 1 + 2 * i, 2 + 2 * i])
        covs[i] = cov[np.ix_(sub, sub)]
    corrected, sigma, sigma_noise, rms = correct_pixels(
        apparent_k, theta_rad, region, tables, T_amb, covs, constants, workers
    )
    materials = []
    for i, (L, table) in enumerate(zip(region_labels, tables, strict=True)):
        cov_q = covs[i, 1:, 1:]
        eps_n, sigma_eps_n = normal_emissivity_with_sigma(table.n, table.k, cov_q)
        n_pixels = int(np.count_nonzero(region == i))
        materials.append(
            MaterialFit(L, table.n, table.k, cov_q, eps_n, sigma_eps_n, int(kept[i].m.size), n_pixels)
        )

    lab_out = flat_lab.copy()
    lab_out[~inside.reshape(-1)] = UNKNOWN
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_k = np.where(np.isfinite(apparent_k), apparent_k, 0.0).sum(axis=0) / n_views
    score_out = (
        np.full(pixel_shape, np.nan)
        if score is None
        else np.asarray(score, dtype=np.float64).reshape(pixel_shape)
    )
    return EmissivityResult(
        labels=lab_out.reshape(pixel_shape),
        score=score_out,
        corrected_k=corrected.reshape(pixel_shape),
        sigma_k=sigma.reshape(pixel_shape),
        sigma_noise_k=sigma_noise.reshape(pixel_shape),
        apparent_k=mean_k.reshape(pixel_shape),
        residual_rms_k=rms.reshape(pixel_shape),
        n_views=n_views.reshape(pixel_shape),
        materials=tuple(materials),
        ambient_k=T_amb,
        sigma_ambient_k=math.sqrt(max(float(cov[0, 0]), 0.0)),
        noise_k=noise_k,
        covariance=cov,
        iterations=iters + iters2,
        converged=converged,
    )


def _starts(g: FloatArray, region_labels: list[int]) -> list[FloatArray]:
    """Starting points of the refit: ``g``, then ``g`` with the metal at :data:`_METAL_STARTS`."""
    starts = [g.copy()]
    if region_labels and region_labels[0] == METAL:
        for n0, k0 in _METAL_STARTS:
            start = g.copy()
            start[1:3] = (math.log(n0), math.log(k0))
            starts.append(start)
    return starts


def _interior(labels: npt.NDArray[np.int8], mask: BoolArray, label: int, border_px: int) -> BoolArray:
    """(P,) pixels of ``label`` inside ``mask``, eroded by ``border_px`` on (H, W) images."""
    region = (labels == label) & mask
    if labels.ndim == 2 and border_px > 0:
        region = binary_erosion(region, iterations=border_px, border_value=0)
    return np.asarray(region, dtype=bool).reshape(-1)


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
            pool_size=DEFAULT_POOL_SIZE,
            majority_size=DEFAULT_MAJORITY_SIZE,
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
    return _fit_checked(T, th, shape, labels, mask, constants, opts, score, workers)
