"""Settings of the constrained emissivity fit: log-normal material priors and :class:`FitOptions`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from thermomap.emissivity.classify import DIELECTRIC, METAL

__all__ = [
    "DEFAULT_CONTACT_SIGMA_K",
    "DEFAULT_PRIORS",
    "TENSION_SIGMAS",
    "WELL_DETERMINED_NOISE_RATIO",
    "WELL_DETERMINED_SIGMA_K",
    "FitOptions",
    "MaterialPrior",
]

DEFAULT_CONTACT_SIGMA_K = 1.0
"""Thermal-contact prior of a ``marked_plate`` run, kelvin: tape on a heated plate is one body, its
mean temperature within about a kelvin of the plate's (the emissivity stage's default)."""
WELL_DETERMINED_SIGMA_K = 1.0
"""A region whose corrected temperatures have a median σ above this (kelvin) is poorly determined."""
WELL_DETERMINED_NOISE_RATIO = 3.0
"""A fit whose residual noise exceeds this many times the camera's NETD does not describe the views."""
TENSION_SIGMAS = 3.0
"""A fit that ends this many prior σ from a constraint it was given (contact, known ambient) contradicts it."""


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
    max_iter: int = 500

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
