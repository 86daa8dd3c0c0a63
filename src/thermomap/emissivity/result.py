"""What the constrained emissivity fit returns: per-material constants and the corrected map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.emissivity.classify import LABEL_NAMES

__all__ = ["EmissivityResult", "MaterialFit"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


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
