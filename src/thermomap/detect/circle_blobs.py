"""Steps 1 and 2 of :func:`~thermomap.detect.circles.detect_circle_grids`: the response image and its blobs.

1. **Response.** Circles darker than their surround (``cold``) or brighter (``hot``) are isolated by a
   morphological black-hat / top-hat (a square 1.5 × ``max_diameter_px`` wide) minus its median; it is in
   the image's own units (counts or kelvin: the frame is never squeezed to 8 bits). The noise ``σ`` is the
   robust spread of neighbouring-pixel differences.
2. **Blobs.** The response is thresholded at ``min_contrast_sigmas · σ · 2^(i/2)``, ``i = 0, 1, ...``; a
   connected component is a candidate when its area matches the ellipse of its second moments. Of
   candidates of different levels lying in each other's ellipse the most elliptic wins, so circles merged
   with a neighbour at a low level (the trihedron's faces mirror each other's circles) are taken from the
   level where they separate.

Also here, as the lowest module that needs them: the detector's tuning (:class:`CircleGridOptions`) and
the validation of its input image (:func:`check_image`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["Blobs", "CircleGridOptions", "check_image", "find_blobs", "response_and_blobs"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class CircleGridOptions:
    """Tuning of :func:`~thermomap.detect.circles.detect_circle_grids`; defaults suit 640 × 480 thermal frames.

    Attributes
    ----------
    min_diameter_px, max_diameter_px
        Range of circle diameters (major axis of the imaged ellipse), pixels. ``max_diameter_px`` also
        sets the background filter's disk (1.5 × larger).
    min_contrast_sigmas
        Lowest threshold, in noise standard deviations of the response.
    max_levels
        Number of threshold levels (each √2 above the previous one).
    max_edge_rms_px
        Largest RMS distance of a circle's outline points from its fitted ellipse, pixels.
    lattice_tolerance
        Relative tolerance on the whitened neighbour distance, and the search radius around a predicted
        lattice site as a fraction of the local step.
    min_found_fraction
        Fewest circles of a grid that must be found (the others are NaN), as a fraction of the pattern.
    max_residual_fraction
        Largest RMS distance of the found centres from the grid's homography, as a fraction of the
        grid's step in pixels.
    """

    min_diameter_px: float = 3.0
    max_diameter_px: float = 40.0
    min_contrast_sigmas: float = 6.0
    max_levels: int = 10
    max_edge_rms_px: float = 0.8
    lattice_tolerance: float = 0.25
    min_found_fraction: float = 0.75
    max_residual_fraction: float = 0.06

    def __post_init__(self) -> None:
        if not 0 < self.min_diameter_px < self.max_diameter_px:
            raise ValueError(
                f"need 0 < min_diameter_px < max_diameter_px, got {self.min_diameter_px}, {self.max_diameter_px}"
            )
        if not self.min_contrast_sigmas > 0 or self.max_levels < 1:
            raise ValueError("min_contrast_sigmas must be > 0 and max_levels >= 1")
        if not 0 < self.min_found_fraction <= 1:
            raise ValueError(f"min_found_fraction must be in (0, 1], got {self.min_found_fraction}")


def check_image(image: npt.ArrayLike) -> FloatArray:
    """Return a single-channel image as a float64 ``(H, W)`` array.

    Raises
    ------
    ValueError
        When the image is not 2-D (a colour image must be converted first), is smaller than 8 × 8 or
        holds NaN or infinite values.
    """
    out = np.asarray(image)
    if out.ndim != 2:
        raise ValueError(f"image must have shape (H, W), got {out.shape}")
    if min(out.shape) < 8:
        raise ValueError(f"image must be at least 8 x 8 pixels, got {out.shape}")
    values = out.astype(np.float64)
    if not np.isfinite(values).all():
        raise ValueError("image must be finite (NaN pixels are not supported)")
    return values


@dataclass(frozen=True, eq=False)
class Blobs:
    """Elliptic blobs found in an image (thresholded components, not yet refined).

    Attributes
    ----------
    centres_uv
        (B, 2) centroids ``(u, v)``, pixels.
    covariances
        (B, 2, 2) second moments (a solid ellipse of semi-axes ``a, b`` has eigenvalues ``a²/4, b²/4``),
        pixels².
    contrast
        (B,) peak response inside each blob above the background, image units.
    fill
        (B,) area of the thresholded component over the area of its moment ellipse (1 for an ellipse).
    noise_sigma
        Noise standard deviation of the response, image units.
    """

    centres_uv: FloatArray
    covariances: FloatArray
    contrast: FloatArray
    fill: FloatArray
    noise_sigma: float

    def __len__(self) -> int:
        return int(self.centres_uv.shape[0])

    @property
    def semi_axes_px(self) -> FloatArray:
        """(B, 2) semi-axes (minor, major) of the ellipses, pixels."""
        return np.asarray(2.0 * np.sqrt(np.maximum(np.linalg.eigvalsh(self.covariances), 0.0)))


def _response(
    image: FloatArray, polarity: Literal["cold", "hot"], max_diameter_px: float
) -> npt.NDArray[np.float32]:
    """Step 1: black-hat (``cold``) or top-hat (``hot``) of ``image``, its median subtracted."""
    size = math.ceil(1.5 * max_diameter_px) | 1
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (size, size))  # separable, hence fast
    op = cv2.MORPH_BLACKHAT if polarity == "cold" else cv2.MORPH_TOPHAT
    response = np.asarray(cv2.morphologyEx(image.astype(np.float32), op, kernel), dtype=np.float32)
    # The black/top-hat of pure noise is positive: subtract its typical level.
    return np.asarray(response - np.float32(np.median(response[::3, ::3])), dtype=np.float32)


def _noise_sigma(image: FloatArray, integer_valued: bool) -> float:
    """Robust noise standard deviation of ``image``, at least the quantisation noise of integer counts."""
    diff = np.diff(image[::3], axis=1).ravel()  # every third row is plenty for a robust spread
    sigma = _MAD_TO_SIGMA * float(np.median(np.abs(diff - np.median(diff)))) / math.sqrt(2.0)
    floor = 1.0 / math.sqrt(12.0) if integer_valued else 1e-6 * max(float(np.ptp(image)), 1e-12)
    return max(sigma, floor)


def _component_moments(
    labels: npt.NDArray[np.int32], count: int, response: npt.NDArray[np.float32]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """Area (K,), centroid (K, 2), covariance (K, 2, 2) and peak response (K,) of the components, and
    their labels (K,)."""
    vs, us = np.nonzero(labels)
    lab = labels[vs, us]
    peak = np.full(count, -np.inf)
    np.maximum.at(peak, lab, response[vs, us].astype(np.float64))
    area = np.bincount(lab, minlength=count).astype(np.float64)
    uf, vf = us.astype(np.float64), vs.astype(np.float64)
    su = np.bincount(lab, uf, count)
    sv = np.bincount(lab, vf, count)
    suu = np.bincount(lab, uf * uf, count)
    svv = np.bincount(lab, vf * vf, count)
    suv = np.bincount(lab, uf * vf, count)
    keep = np.flatnonzero(area > 0)
    keep = keep[keep > 0]
    a = area[keep]
    mu = np.column_stack([su[keep] / a, sv[keep] / a])
    cov = np.empty((keep.size, 2, 2))
    pixel_var = 1.0 / 12.0  # a pixel is a unit square, not a point
    cov[:, 0, 0] = suu[keep] / a - mu[:, 0] ** 2 + pixel_var
    cov[:, 1, 1] = svv[keep] / a - mu[:, 1] ** 2 + pixel_var
    cov[:, 0, 1] = cov[:, 1, 0] = suv[keep] / a - mu[:, 0] * mu[:, 1]
    return a, mu, cov, peak[keep], keep


def _ellipse_frames(covariances: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Semi-axes (B, 2) and axis directions (B, 2, 2) (columns) of ellipses with ``covariances`` (B, 2, 2)."""
    lam, vec = np.linalg.eigh(covariances)
    return 2.0 * np.sqrt(np.maximum(lam, 1e-12)), vec


def find_blobs(
    image: npt.ArrayLike, polarity: Literal["cold", "hot"], options: CircleGridOptions | None = None
) -> Blobs:
    """Elliptic blobs of the given polarity (steps 1 and 2 of the module docstring).

    Parameters
    ----------
    image
        (H, W) single-channel image (counts, kelvin or 8-bit grey).
    polarity
        ``cold``: blobs darker than their surround; ``hot``: brighter.
    options
        Tuning; defaults to ``CircleGridOptions()``.

    Returns
    -------
    Blobs
        Centroids and second moments of thresholded components, one per blob (the level whose
        component is the most elliptic wins), not yet refined to sub-pixel.
    """
    opts = options or CircleGridOptions()
    if polarity not in ("cold", "hot"):
        raise ValueError(f"polarity must be 'cold' or 'hot', got {polarity!r}")
    return response_and_blobs(image, polarity, opts)[1]


def response_and_blobs(
    image: npt.ArrayLike, polarity: Literal["cold", "hot"], options: CircleGridOptions
) -> tuple[npt.NDArray[np.float32], Blobs]:
    """The response image (step 1) and its blobs (step 2) of a validated ``polarity``.

    Raises
    ------
    ValueError
        On an image that :func:`check_image` rejects.
    """
    raw = np.asarray(image)
    img = check_image(raw)
    response = _response(img, polarity, options.max_diameter_px)
    sigma = _noise_sigma(img, np.issubdtype(raw.dtype, np.integer))
    return response, _blobs_from_response(response, sigma, options)


def _blobs_from_response(
    response: npt.NDArray[np.float32], noise_sigma: float, options: CircleGridOptions
) -> Blobs:
    """Step 2 of the module docstring on a response whose background is already subtracted."""
    bias = 0.0
    height, width = response.shape
    top = float(response.max())
    min_area = math.pi * (options.min_diameter_px / 2) ** 2 * 0.5
    max_area = math.pi * (options.max_diameter_px / 2) ** 2 * 1.2
    found: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
    for level in range(options.max_levels):
        threshold = bias + options.min_contrast_sigmas * noise_sigma * 2.0 ** (level / 2)
        if threshold >= 0.9 * top:
            break
        mask = (response > threshold).astype(np.uint8)
        count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
        if count <= 1:
            continue
        area, mu, cov, peak, keep = _component_moments(labels, count, response)
        x0, y0 = stats[keep, cv2.CC_STAT_LEFT], stats[keep, cv2.CC_STAT_TOP]
        x1 = x0 + stats[keep, cv2.CC_STAT_WIDTH]
        y1 = y0 + stats[keep, cv2.CC_STAT_HEIGHT]
        axes, _ = _ellipse_frames(cov)
        fill = area / (np.pi * axes[:, 0] * axes[:, 1])
        cand = (
            (area >= min_area)
            & (area <= max_area)
            & (fill > 0.8)
            & (fill < 1.25)
            & (axes[:, 1] <= options.max_diameter_px / 2)
            & (axes[:, 0] >= 0.12 * axes[:, 1])
            & (x0 > 0)
            & (y0 > 0)
            & (x1 < width)
            & (y1 < height)
        )
        if not cand.any():
            continue
        found.append(
            (mu[cand], cov[cand], peak[cand] - bias, fill[cand], np.full(int(cand.sum()), float(level)))
        )
    if not found:
        return Blobs(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0), noise_sigma)
    mu, cov, peak, fill, levels = (np.concatenate(parts) for parts in zip(*found, strict=True))
    keep_idx = _suppress_duplicates(mu, cov, np.abs(np.log(fill)) + 0.002 * levels)
    return Blobs(mu[keep_idx], cov[keep_idx], peak[keep_idx], fill[keep_idx], noise_sigma)


def _suppress_duplicates(centres_uv: FloatArray, covariances: FloatArray, cost: FloatArray) -> IntArray:
    """Indices of the blobs kept when, of blobs whose centres lie in each other's ellipses, the cheapest wins."""
    inv = np.linalg.inv(covariances)
    du = centres_uv[None, :, 0] - centres_uv[:, None, 0]  # [i, j] = c_j − c_i
    dv = centres_uv[None, :, 1] - centres_uv[:, None, 1]
    mahalanobis2 = (
        inv[:, None, 0, 0] * du * du + 2 * inv[:, None, 0, 1] * du * dv + inv[:, None, 1, 1] * dv * dv
    )
    inside = mahalanobis2 < 4.0  # c_j inside ellipse i
    overlap = inside | inside.T
    order = np.argsort(cost, kind="stable")
    alive = np.ones(centres_uv.shape[0], dtype=np.bool_)
    kept: list[int] = []
    for i in order:  # one pass over blobs (a few hundred), not pixels
        if alive[i]:
            kept.append(int(i))
            alive &= ~overlap[i]
    return np.asarray(sorted(kept), dtype=np.intp)
