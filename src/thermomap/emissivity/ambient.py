"""The starting reflected temperature of the emissivity fits, from each pixel's zero-emissivity intercept.

Every view of a pixel measures ``S = S_amb + ε(θ)·(S_obj − S_amb)``: a straight line in ``ε``
whose intercept at ``ε = 0`` is the ambient signal. With a material's prior emissivity curve the
intercept of each pixel is a linear least-squares fit over its views, and the median over pixels is
a robust start for the reflected temperature (metal pixels first when there are any: their
intercept is the reflected temperature almost exactly).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from thermomap.emissivity.classify import DIELECTRIC, METAL
from thermomap.emissivity.model import EmissivityTable
from thermomap.emissivity.options import DEFAULT_PRIORS, MaterialPrior
from thermomap.emissivity.profile import ViewSums
from thermomap.emissivity.stack import check_stack, sample_pixels
from thermomap.radiometry import DEFAULT_CONSTANTS, PlanckConstants, temperature_from_signal

__all__ = ["estimate_ambient", "initial_ambient"]


def initial_ambient(views: ViewSums, prior: MaterialPrior, constants: PlanckConstants) -> float:
    """Median over pixels of the intercept of ``S = a + b·ε_prior(θ)``: the signal at zero emissivity.

    Parameters
    ----------
    views
        The pixels' view sums.
    prior
        The material's prior: its median ``n, k`` give the emissivity curve.
    constants
        Camera signal constants.

    Returns
    -------
    float
        Kelvin; NaN when no pixel has 3 views and a curve that varies over them.
    """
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
        idx = sample_pixels((lab == L) & usable, max_pixels)
        if idx.size:
            return initial_ambient(
                ViewSums.of(T[:, idx], th[:, idx], constants), DEFAULT_PRIORS[L], constants
            )
    return math.nan
