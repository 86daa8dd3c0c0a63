"""Metal / dielectric classification of surface pixels from how their signal changes with viewing angle.

For a surface hotter than the ambient it reflects, the apparent signal of a pixel is
``S = S_amb + ε(θ)·(S_obj − S_amb)``: it follows the emissivity. A dielectric's emissivity is high
along the normal and falls towards grazing, so its signal *falls* as the viewing angle grows; a
metal's is low along the normal and rises towards grazing, so its signal *rises* (seed, Fig. 4 and
Section 5.2). The signs flip for a surface colder than its surroundings.

Two rules are offered:

- :func:`classify_paper`, the seed's rule: sort the views by angle, add up the consecutive
  differences of the signal (which telescopes to last minus first), metal when the sum is positive.
- :func:`classify_materials`, a robust version: per pixel, least-squares fits of the apparent
  temperature against two physical templates, ``c + β·h_metal(θ)`` and ``c − β·h_dielectric(θ)``
  (the relative emissivity change of a typical metal and dielectric, zero along the normal), using
  every view; the slope's signal-to-noise ratio (noise measured from the residuals, never below the
  camera's NETD) is the score, and pixels whose evidence is weaker than ``min_score`` are UNKNOWN.
  On images, undecided pixels take the pooled evidence of their neighbourhood, and a majority vote
  over the label image removes isolated errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import uniform_filter

from thermomap.emissivity.model import AngleLookup, EmissivityTable
from thermomap.emissivity.stack import check_stack, run_chunks

__all__ = [
    "DEFAULT_MAJORITY_SIZE",
    "DEFAULT_POOL_SIZE",
    "DIELECTRIC",
    "METAL",
    "UNKNOWN",
    "Classification",
    "classify_checked",
    "classify_materials",
    "classify_paper",
    "majority_filter",
    "template_fits",
]

FloatArray = npt.NDArray[np.float64]
LabelArray = npt.NDArray[np.int8]
BoolArray = npt.NDArray[np.bool_]

UNKNOWN = 0
DIELECTRIC = 1
METAL = 2
LABEL_NAMES = {UNKNOWN: "unknown", DIELECTRIC: "dielectric", METAL: "metal"}

# Templates: a typical LWIR metal (ε_n ≈ 0.04) and dielectric (ε_n ≈ 0.96). Only their shapes matter.
TEMPLATE_METAL_NK = (20.0, 35.0)
TEMPLATE_DIELECTRIC_NK = (1.5, 0.1)
DEFAULT_POOL_SIZE = 3  # window of the evidence pooling of undecided pixels (see classify_materials)
DEFAULT_MAJORITY_SIZE = 3  # window of the majority vote
_MIN_VIEWS = 3
_T_REF_K = 300.0


@dataclass(frozen=True)
class Classification:
    """Per-pixel material labels.

    Attributes
    ----------
    labels
        ``METAL``, ``DIELECTRIC`` or ``UNKNOWN`` (int8), of the pixel shape.
    score
        Signed evidence in units of its standard error: > 0 metal, < 0 dielectric.
    noise_k
        Per-pixel residual RMS of the template fit in kelvin (NaN where it could not be fitted).
    intercept_k
        Per-pixel intercept of the better template fit, kelvin: for a metal, an estimate of the
        apparent temperature along the normal.
    """

    labels: LabelArray
    score: FloatArray
    noise_k: FloatArray
    intercept_k: FloatArray


def classify_paper(apparent_k: npt.ArrayLike, theta_rad: npt.ArrayLike) -> LabelArray:
    """The seed's rule: sum of consecutive signal differences over increasing angle, > 0 is metal.

    Parameters
    ----------
    apparent_k, theta_rad
        (F, P) or (F, H, W) stack of apparent temperatures (kelvin) and viewing angles (radians);
        the sign of a difference is the same in signal and in apparent temperature.

    Returns
    -------
    numpy.ndarray
        Labels of the pixel shape: ``METAL`` or ``DIELECTRIC``; ``UNKNOWN`` where fewer than two
        views are valid or the sum is exactly zero.
    """
    T, th, shape = check_stack(apparent_k, theta_rad)
    order = np.argsort(np.where(np.isnan(th), np.inf, th), axis=0, kind="stable")
    T_sorted = np.take_along_axis(T, order, axis=0)
    valid = np.isfinite(T_sorted)
    # consecutive differences between valid views only: compact the valid views to the front
    rank = np.argsort(~valid, axis=0, kind="stable")
    compact = np.take_along_axis(T_sorted, rank, axis=0)
    total = np.nansum(np.diff(compact, axis=0), axis=0)
    labels = np.where(total > 0, METAL, DIELECTRIC).astype(np.int8)
    labels[(valid.sum(axis=0) < 2) | (total == 0)] = UNKNOWN
    return labels.reshape(shape)


def template_fits(
    apparent_k: FloatArray, templates: list[FloatArray], valid: BoolArray
) -> list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:
    """Least-squares fits ``T_f = c + β·h_f`` per pixel over its valid views, one per template.

    Parameters
    ----------
    apparent_k
        (F, P) apparent temperatures in kelvin (any value where not valid).
    templates
        (F, P) template values ``h`` at each view, one array per template (any value where not valid).
    valid
        (F, P) views to use.

    Returns
    -------
    list of (c, beta, sigma_beta_unit, rms)
        Per template, (P,) intercept and slope in kelvin, the slope's standard error for unit noise
        and the residual RMS (``√(RSS / (F_valid − 2))``); NaN where fewer than 3 views are valid or
        the template does not vary over them.
    """
    v = valid.astype(np.float64)
    m = v.sum(axis=0)
    y = np.where(valid, apparent_k - _T_REF_K, 0.0)  # centred: the sums keep their precision
    sy = y.sum(axis=0)
    syy = np.einsum("fp,fp->p", y, y)
    out = []
    with np.errstate(invalid="ignore", divide="ignore"):
        Syy = syy - sy * sy / m
        for template in templates:
            h = template * v
            sh = h.sum(axis=0)
            Shh = np.einsum("fp,fp->p", h, h) - sh * sh / m
            Shy = np.einsum("fp,fp->p", h, y) - sh * sy / m
            beta = Shy / Shh
            c = (sy - beta * sh) / m + _T_REF_K
            rms = np.sqrt(np.maximum(Syy - beta * Shy, 0.0) / (m - 2.0))
            sigma_unit = 1.0 / np.sqrt(Shh)
            bad = (m < _MIN_VIEWS) | ~(Shh > 1e-12 * np.maximum(m, 1.0))
            for arr in (c, beta, sigma_unit, rms):
                arr[bad] = np.nan
            out.append((c, beta, sigma_unit, rms))
    return out


def _templates() -> tuple[FloatArray, FloatArray]:
    """Tabulated templates: relative emissivity change of a typical metal and dielectric, both >= 0."""
    metal = EmissivityTable.build(*TEMPLATE_METAL_NK).eps
    dielectric = EmissivityTable.build(*TEMPLATE_DIELECTRIC_NK).eps
    return metal / metal[0] - 1.0, 1.0 - dielectric / dielectric[0]


def classify_materials(
    apparent_k: npt.ArrayLike,
    theta_rad: npt.ArrayLike,
    *,
    netd_k: float = 0.0,
    min_score: float = 5.0,
    hotter_than_ambient: bool = True,
    mask: npt.ArrayLike | None = None,
    pool_size: int = DEFAULT_POOL_SIZE,
    majority_size: int = DEFAULT_MAJORITY_SIZE,
    workers: int | None = None,
) -> Classification:
    """Classify every pixel as metal, dielectric or unknown from its angular signal change.

    Parameters
    ----------
    apparent_k
        (F, P) or (F, H, W) registered apparent temperatures in kelvin; NaN where not seen.
    theta_rad
        Viewing angles in radians, same shape (from :mod:`thermomap.emissivity.viewing`).
    netd_k
        The camera's temporal noise in kelvin, a floor for the measured per-pixel noise
        (0: trust the residuals alone).
    min_score
        Evidence (slope over its standard error) needed to decide; weaker pixels are UNKNOWN.
    hotter_than_ambient
        The surface is hotter than what it reflects (the seed's assumption); ``False`` flips the signs.
    mask
        Optional boolean mask of the pixel shape: pixels outside are UNKNOWN with NaN score, and
        take no part in the majority vote.
    pool_size
        On (F, H, W) stacks, a pixel whose own evidence is too weak is decided by the pooled evidence
        ``Σ z / √count`` of the undecided pixels in the ``pool_size × pool_size`` window around it
        (1: no pooling). Decided pixels keep their label and do not vote, so borders stay sharp.
    majority_size
        Side of the square window of the majority vote on (F, H, W) stacks (1: no vote).
        A pixel takes the label held by more than half of the (masked) pixels in its window.
    workers
        Threads working on chunks of pixels (``None``: one per CPU, at most 4).

    Returns
    -------
    Classification
        Labels, signed scores, residual noise and intercepts, all of the pixel shape.

    Raises
    ------
    ValueError
        On inconsistent shapes, a negative ``netd_k`` or a non-positive ``min_score``.
    """
    T, th, shape = check_stack(apparent_k, theta_rad)
    return classify_checked(
        T,
        th,
        shape,
        netd_k=netd_k,
        min_score=min_score,
        hotter_than_ambient=hotter_than_ambient,
        mask=mask,
        pool_size=pool_size,
        majority_size=majority_size,
        workers=workers,
    )


def classify_checked(
    apparent_k: FloatArray,
    theta_rad: FloatArray,
    pixel_shape: tuple[int, ...],
    *,
    netd_k: float,
    min_score: float,
    hotter_than_ambient: bool,
    mask: npt.ArrayLike | None,
    pool_size: int,
    majority_size: int,
    workers: int | None,
) -> Classification:
    """:func:`classify_materials` on a stack already checked and flattened by :func:`check_stack`.

    ``apparent_k`` and ``theta_rad`` are (F, P), ``pixel_shape`` is ``(P,)`` or ``(H, W)``; the
    settings are those of :func:`classify_materials` (which holds their defaults).
    """
    if not (np.isfinite(netd_k) and netd_k >= 0):
        raise ValueError(f"netd_k must be >= 0, got {netd_k}")
    if not (np.isfinite(min_score) and min_score > 0):
        raise ValueError(f"min_score must be > 0, got {min_score}")
    inside = _check_mask(mask, pixel_shape).reshape(-1)
    sign = 1.0 if hotter_than_ambient else -1.0
    tables = list(_templates())
    P = apparent_k.shape[1]
    score = np.full(P, np.nan)
    rms = np.full(P, np.nan)
    intercept = np.full(P, np.nan)

    def run(cols: slice) -> None:
        lookup = AngleLookup(theta_rad[:, cols])
        (c_m, b_m, s_m, r_m), (c_d, b_d, s_d, r_d) = template_fits(
            apparent_k[:, cols], [lookup(table) for table in tables], lookup.valid
        )
        use_metal = ~(r_d < r_m)
        # both templates grow towards grazing: a rising signal (β > 0) is metal evidence
        with np.errstate(invalid="ignore", divide="ignore"):
            z_m = sign * b_m / (s_m * np.fmax(r_m, netd_k))
            z_d = sign * b_d / (s_d * np.fmax(r_d, netd_k))
        score[cols] = np.where(use_metal, z_m, z_d)
        rms[cols] = np.where(use_metal, r_m, r_d)
        intercept[cols] = np.where(use_metal, c_m, c_d)

    run_chunks(run, P, workers)
    outside = ~inside
    score[outside] = np.nan
    rms[outside] = np.nan
    intercept[outside] = np.nan

    labels = np.full(P, UNKNOWN, dtype=np.int8)
    labels[score >= min_score] = METAL
    labels[score <= -min_score] = DIELECTRIC
    labels_img = labels.reshape(pixel_shape)
    if len(pixel_shape) == 2 and pool_size > 1:
        # undecided pixels pool the evidence of the undecided pixels around them (independent noise
        # adds in quadrature); decided pixels, e.g. the strong dielectric across a border, do not vote
        weak = (labels_img == UNKNOWN) & inside.reshape(pixel_shape) & np.isfinite(score.reshape(pixel_shape))
        z = np.where(weak, score.reshape(pixel_shape), 0.0)
        area = float(pool_size * pool_size)
        n_weak = uniform_filter(weak.astype(np.float64), pool_size, mode="constant") * area
        with np.errstate(invalid="ignore", divide="ignore"):
            pooled = uniform_filter(z, pool_size, mode="constant") * area / np.sqrt(n_weak)
        labels_img[weak & (pooled >= min_score)] = METAL
        labels_img[weak & (pooled <= -min_score)] = DIELECTRIC
    if len(pixel_shape) == 2 and majority_size > 1:
        labels_img = majority_filter(labels_img, majority_size, inside.reshape(pixel_shape))
    return Classification(
        labels_img, score.reshape(pixel_shape), rms.reshape(pixel_shape), intercept.reshape(pixel_shape)
    )


def majority_filter(labels: npt.ArrayLike, size: int = 3, mask: npt.ArrayLike | None = None) -> LabelArray:
    """Give each pixel the label held by more than half of the pixels in its window.

    Parameters
    ----------
    labels
        (H, W) image of ``METAL`` / ``DIELECTRIC`` / ``UNKNOWN``.
    size
        Odd window side in pixels.
    mask
        Optional (H, W) boolean mask; pixels outside neither vote nor change.

    Returns
    -------
    numpy.ndarray
        (H, W) int8 labels. A pixel without a majority keeps its label; an UNKNOWN pixel whose
        window is mostly of one class takes it. Windows are clipped at the image and mask borders.

    Raises
    ------
    ValueError
        If ``labels`` is not 2-D or ``size`` is not a positive odd number.
    """
    lab = np.asarray(labels)
    if lab.ndim != 2:
        raise ValueError(f"labels must have shape (H, W), got {lab.shape}")
    if size < 1 or size % 2 == 0:
        raise ValueError(f"size must be a positive odd number, got {size}")
    inside = _check_mask(mask, lab.shape)
    voters = uniform_filter(inside.astype(np.float64), size, mode="constant")
    out = lab.astype(np.int8, copy=True)
    for value in (METAL, DIELECTRIC):
        share = uniform_filter(((lab == value) & inside).astype(np.float64), size, mode="constant")
        out[(share > 0.5 * voters + 1e-9) & inside] = value
    return out


def _check_mask(mask: npt.ArrayLike | None, shape: tuple[int, ...]) -> BoolArray:
    if mask is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(mask)
    if m.shape != shape:
        raise ValueError(f"mask must have the pixel shape {shape}, got {m.shape}")
    return m.astype(bool)
