"""Circle grids in thermal images: blobs, lattices, sub-pixel outlines, and the grids' ambiguity.

Pipeline of :func:`detect_circle_grids`:

1. **Response.** Circles darker than their surround (``cold``) or brighter (``hot``) are isolated by a
   morphological black-hat / top-hat (a square 1.5 × ``max_diameter_px`` wide) minus its median; it is in
   the image's own units (counts or kelvin: the frame is never squeezed to 8 bits). The noise ``σ`` is the
   robust spread of neighbouring-pixel differences.
2. **Blobs.** The response is thresholded at ``min_contrast_sigmas · σ · 2^(i/2)``, ``i = 0, 1, ...``; a
   connected component is a candidate when its area matches the ellipse of its second moments. Of
   candidates of different levels lying in each other's ellipse the most elliptic wins, so circles merged
   with a neighbour at a low level (the trihedron's faces mirror each other's circles) are taken from the
   level where they separate.
3. **Lattices.** In the frame where a blob's ellipse is a circle of radius 2 (its covariance whitened), a
   neighbour of the pattern lies at ``4 · neighbour distance / diameter`` (8 for 0.08 m / 0.04 m) whatever
   the perspective (to first order). A grid grows from a blob and two perpendicular whitened neighbours
   (the nearest pair: a diagonal pair spans every other circle, and is caught by the circles at its cell
   centres), predicting each next site with a homography of the sites found so far; where no blob is
   there, the image is probed for a circle of the predicted shape. The lattice is matched to the
   pattern's layout in lattice coordinates under the 8 lattice symmetries.
4. **Sub-pixel centres.** Each circle's outline is found on 32 radial rays (the outermost falling edge,
   at its gradient maximum) and a circle of the shape the grid's homography predicts is fitted to it
   (centre and scale free, Tukey-reweighted): only the outline counts, so a circle whose interior is
   unevenly bright (a mirror-like circle reflecting two different things) keeps its centre, and a
   touching neighbour does not pull it. Circles off the grid's homography by more than 4 robust sigmas
   (a plane's circles obey one to a few hundredths of a pixel) are dropped (NaN).

Why not ``cv2.findCirclesGrid`` per cluster: on the trihedron each face shows, interleaved with its own
grid, the mirror images of the other two faces' grids, as contrasted; spatial clusters then hold several
grids and OpenCV's grid finder fails or mixes them (``bench/bench_patterns.py`` measures it). OpenCV's
centres can still be used: :meth:`CircleGridDetection.from_centres`.

Ambiguity (contract): the pattern's own symmetries make several orderings of the same centres equally
valid (a symmetric ``n × n`` grid: 4 rotations and 4 mirrored orders). :class:`CircleGridDetection` keeps
them all in ``orderings`` with the ``winding`` each gives; the right one is decided by geometry
(:func:`thermomap.detect.target_pose.trihedron_pose`), not here. A mirror image of a grid is a grid too:
it is reported like any other.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.targets import CircleGridPattern

__all__ = [
    "CircleGridDetection",
    "CircleGridOptions",
    "PolarityOption",
    "check_image",
    "detect_circle_grids",
    "find_blobs",
    "pattern_symmetries",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

PolarityOption = Literal["auto", "cold", "hot"]

_RAYS = 32
_RAY_SAMPLES = 40
_RAY_START = 0.25  # along each ray, in units of the predicted ellipse's radius
_RAY_END = 2.0
_MAD_TO_SIGMA = 1.4826
# Grid circles farther than this many robust sigmas (and this many pixels) from the grid's homography
# are dropped.
_OUTLIER_SIGMAS = 4.0
_MIN_OUTLIER_PX = 0.3


@dataclass(frozen=True)
class CircleGridOptions:
    """Tuning of :func:`detect_circle_grids`; the defaults suit 640 × 480 thermal frames.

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
    image: FloatArray, polarity: Literal["cold", "hot"], diameter_px: float
) -> npt.NDArray[np.float32]:
    size = math.ceil(1.5 * diameter_px) | 1
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (size, size))  # separable, hence fast
    op = cv2.MORPH_BLACKHAT if polarity == "cold" else cv2.MORPH_TOPHAT
    response = np.asarray(cv2.morphologyEx(image.astype(np.float32), op, kernel), dtype=np.float32)
    # The black/top-hat of pure noise is positive: subtract its typical level.
    return np.asarray(response - np.float32(np.median(response[::3, ::3])), dtype=np.float32)


def _noise_sigma(image: FloatArray, integer: bool) -> float:
    diff = np.diff(image[::3], axis=1).ravel()  # every third row is plenty for a robust spread
    sigma = _MAD_TO_SIGMA * float(np.median(np.abs(diff - np.median(diff)))) / math.sqrt(2.0)
    floor = 1.0 / math.sqrt(12.0) if integer else 1e-6 * max(float(np.ptp(image)), 1e-12)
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


def _ellipse_frames(cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Semi-axes (B, 2) and axis directions (B, 2, 2) (columns) of ellipses with covariance ``cov``."""
    lam, vec = np.linalg.eigh(cov)
    return 2.0 * np.sqrt(np.maximum(lam, 1e-12)), vec


def _normalised_shapes(cov: FloatArray) -> FloatArray:
    """(B, 3) log-Euclidean coordinates of the shape (covariance scaled to unit determinant)."""
    lam, vec = np.linalg.eigh(cov)
    log_lam = np.log(np.maximum(lam, 1e-12))
    log_lam -= log_lam.mean(axis=1, keepdims=True)
    logm = np.einsum("bij,bj,bkj->bik", vec, log_lam, vec)
    return np.column_stack([logm[:, 0, 0], math.sqrt(2.0) * logm[:, 0, 1], logm[:, 1, 1]])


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
    raw = np.asarray(image)
    img = check_image(raw)
    response = _response(img, polarity, opts.max_diameter_px)
    sigma = _noise_sigma(img, np.issubdtype(raw.dtype, np.integer))
    return _blobs_from_response(response, sigma, opts)


def _blobs_from_response(response: npt.NDArray[np.float32], sigma: float, opts: CircleGridOptions) -> Blobs:
    """Steps 2 of the module docstring on a response whose background is already subtracted."""
    bias = 0.0
    height, width = response.shape
    top = float(response.max())
    min_area = math.pi * (opts.min_diameter_px / 2) ** 2 * 0.5
    max_area = math.pi * (opts.max_diameter_px / 2) ** 2 * 1.2
    found: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
    for level in range(opts.max_levels):
        threshold = bias + opts.min_contrast_sigmas * sigma * 2.0 ** (level / 2)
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
            & (axes[:, 1] <= opts.max_diameter_px / 2)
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
        return Blobs(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0), sigma)
    mu, cov, peak, fill, levels = (np.concatenate(parts) for parts in zip(*found, strict=True))
    keep_idx = _suppress_duplicates(mu, cov, np.abs(np.log(fill)) + 0.002 * levels)
    return Blobs(mu[keep_idx], cov[keep_idx], peak[keep_idx], fill[keep_idx], sigma)


def _suppress_duplicates(centres: FloatArray, cov: FloatArray, cost: FloatArray) -> IntArray:
    """Indices of the blobs kept when, of blobs whose centres lie in each other's ellipses, the cheapest wins."""
    inv = np.linalg.inv(cov)
    du = centres[None, :, 0] - centres[:, None, 0]  # [i, j] = c_j − c_i
    dv = centres[None, :, 1] - centres[:, None, 1]
    mahalanobis2 = (
        inv[:, None, 0, 0] * du * du + 2 * inv[:, None, 0, 1] * du * dv + inv[:, None, 1, 1] * dv * dv
    )
    inside = mahalanobis2 < 4.0  # c_j inside ellipse i
    overlap = inside | inside.T
    order = np.argsort(cost, kind="stable")
    alive = np.ones(centres.shape[0], dtype=np.bool_)
    kept: list[int] = []
    for i in order:  # one pass over blobs (a few hundred), not pixels
        if alive[i]:
            kept.append(int(i))
            alive &= ~overlap[i]
    return np.asarray(sorted(kept), dtype=np.intp)


# -- lattices -------------------------------------------------------------------------------------------

_D4 = np.array(
    [
        [[1, 0], [0, 1]],
        [[0, -1], [1, 0]],
        [[-1, 0], [0, -1]],
        [[0, 1], [-1, 0]],
        [[1, 0], [0, -1]],
        [[0, 1], [1, 0]],
        [[-1, 0], [0, 1]],
        [[0, -1], [-1, 0]],
    ],
    dtype=np.int64,
)
_STEPS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)
_KEY = 1 << 20


def pattern_lattice(pattern: CircleGridPattern) -> npt.NDArray[np.int64]:
    """(N, 2) integer coordinates of the pattern's circles on the square lattice of nearest neighbours.

    A symmetric grid's lattice is ``(column, row)``; an asymmetric grid's nearest neighbours lie along the
    diagonals, so its lattice axes are ``(s, s)`` and ``(−s, s)``: ``((x + y) / 2s, (y − x) / 2s)``.
    Rows follow :meth:`CircleGridPattern.object_points`.
    """
    cols, rows = pattern.grid
    grid_col, grid_row = np.meshgrid(np.arange(cols), np.arange(rows))
    col, row = grid_col.ravel(), grid_row.ravel()
    if pattern.kind == "circles_symmetric":
        return np.column_stack([col, row]).astype(np.int64)
    x = 2 * col + row % 2
    return np.column_stack([(x + row) // 2, (row - x) // 2]).astype(np.int64)


def _keys(points: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    return np.asarray((points[..., 0] + _KEY // 2) * _KEY + (points[..., 1] + _KEY // 2), dtype=np.int64)


def _placements(
    found: npt.NDArray[np.int64], lattice: npt.NDArray[np.int64]
) -> tuple[int, list[npt.NDArray[np.intp]]]:
    """Best placements of lattice sites ``found`` (n, 2) onto the pattern ``lattice`` (N, 2).

    A placement is one of the 8 lattice symmetries followed by a translation. Returns the largest number
    of found sites that land on pattern sites and, per placement reaching it, the (n,) pattern index of
    each found site (−1 off the pattern).
    """
    pattern_keys = _keys(lattice)
    order = np.argsort(pattern_keys)
    sorted_keys = pattern_keys[order]
    best = 0
    results: list[npt.NDArray[np.intp]] = []
    for g in _D4:
        moved = found @ g.T
        diffs = _keys(lattice[:, None, :] - moved[None, :, :]).ravel()
        values, counts = np.unique(diffs, return_counts=True)
        top = int(counts.max())
        if top < best:
            continue
        for key in values[counts == top]:
            t = np.array([key // _KEY - _KEY // 2, key % _KEY - _KEY // 2])
            k = _keys(moved + t)
            pos = np.clip(np.searchsorted(sorted_keys, k), 0, len(sorted_keys) - 1)
            index = np.where(sorted_keys[pos] == k, order[pos], -1).astype(np.intp)
            if top > best:
                best, results = top, []
            results.append(index)
    return best, results


def pattern_symmetries(pattern: CircleGridPattern) -> IntArray:
    """(K, N) permutations ``π`` that map the pattern onto itself, the identity first (read-only).

    If ``centres[a]`` images pattern point ``a``, so does ``centres[π[a]]`` under another homography (the
    pattern composed with its symmetry): these are the orderings a detection cannot tell apart.
    """
    return _symmetries(pattern)[0]


@functools.lru_cache(maxsize=32)
def _symmetries(pattern: CircleGridPattern) -> tuple[IntArray, npt.NDArray[np.int8]]:
    """The permutations of :func:`pattern_symmetries` and the sign of each one's determinant (−1: mirror)."""
    lattice = pattern_lattice(pattern)
    count, placements = _placements(lattice, lattice)
    perms = [np.argsort(p) for p in placements if count == lattice.shape[0]]
    identity = np.arange(lattice.shape[0])
    unique = {tuple(p.tolist()) for p in perms}
    rest = sorted(p for p in unique if p != tuple(identity.tolist()))
    out = np.asarray([identity.tolist(), *rest], dtype=np.intp)
    xy = pattern.object_points()[:, :2]
    A = np.column_stack([xy, np.ones(len(xy))])
    signs = np.empty(out.shape[0], dtype=np.int8)
    for k, perm in enumerate(out):  # the affine map taking each point to its image: exact
        coef, *_ = np.linalg.lstsq(A, xy[perm], rcond=None)
        signs[k] = 1 if np.linalg.det(coef[:2].T) > 0 else -1
    out.setflags(write=False)
    signs.setflags(write=False)
    return out, signs


def _fit_map(src: FloatArray, dst: FloatArray) -> FloatArray:
    """(3, 3) homography ``src → dst`` (normalised DLT); affine when fewer than 4 points or collinear."""
    n = src.shape[0]
    mean_s, mean_d = src.mean(axis=0), dst.mean(axis=0)
    scale_s = math.sqrt(2.0) / max(float(np.sqrt(np.mean(np.sum((src - mean_s) ** 2, axis=1)))), 1e-12)
    scale_d = math.sqrt(2.0) / max(float(np.sqrt(np.mean(np.sum((dst - mean_d) ** 2, axis=1)))), 1e-12)
    Ts = np.array([[scale_s, 0, -scale_s * mean_s[0]], [0, scale_s, -scale_s * mean_s[1]], [0, 0, 1]])
    Td = np.array([[scale_d, 0, -scale_d * mean_d[0]], [0, scale_d, -scale_d * mean_d[1]], [0, 0, 1]])
    a = (src - mean_s) * scale_s
    b = (dst - mean_d) * scale_d
    sv = np.linalg.svd(a, compute_uv=False) if n >= 2 else np.zeros(2)
    if n >= 5 and sv[1] > 1e-3 * max(sv[0], 1e-12):
        zeros, ones = np.zeros(n), np.ones(n)
        rows_u = np.column_stack([a, ones, zeros, zeros, zeros, -b[:, :1] * a, -b[:, 0]])
        rows_v = np.column_stack([zeros, zeros, zeros, a, ones, -b[:, 1:] * a, -b[:, 1]])
        _, _, vt = np.linalg.svd(np.vstack([rows_u, rows_v]))
        Hn = vt[-1].reshape(3, 3)
    else:
        A = np.column_stack([a, np.ones(n)])
        coef, *_ = np.linalg.lstsq(A, b, rcond=None)
        Hn = np.eye(3)
        Hn[:2, :] = coef.T
    H = np.linalg.inv(Td) @ Hn @ Ts
    return np.asarray(H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H)


def _row_median(values: FloatArray, mask: BoolArray) -> FloatArray:
    """Median of ``values`` over ``mask`` along the last axis (0 for an empty row), without masked arrays."""
    count = mask.sum(axis=-1)
    ordered = np.sort(np.where(mask, values, np.inf), axis=-1)
    lo = np.clip((count - 1) // 2, 0, None)[..., None]
    hi = np.clip(count // 2, 0, values.shape[-1] - 1)[..., None]
    med = 0.5 * (np.take_along_axis(ordered, lo, -1) + np.take_along_axis(ordered, hi, -1))[..., 0]
    return np.asarray(np.where(count > 0, med, 0.0))


def _apply(H: FloatArray, points: FloatArray) -> FloatArray:
    p = points @ H[:, :2].T + H[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(p[:, :2] / p[:, 2:3])


def _map_jacobians(H: FloatArray, points: FloatArray) -> FloatArray:
    """(N, 2, 2) derivatives of the homography at ``points`` (N, 2)."""
    p = points @ H[:, :2].T + H[:, 2]
    w = p[:, 2]
    J = (H[None, :2, :2] * w[:, None, None] - p[:, :2, None] * H[None, 2, :2][:, None, :]) / (w**2)[
        :, None, None
    ]
    return np.asarray(J)


@dataclass(frozen=True, eq=False)
class _Lattice:
    sites: npt.NDArray[np.int64]  # (n, 2) lattice coordinates
    blobs: IntArray  # (n,) blob indices, −1 for a circle found by probing the image at a predicted site
    centres: FloatArray  # (n, 2) pixels

    @property
    def used_blobs(self) -> IntArray:
        return np.asarray(self.blobs[self.blobs >= 0])


Probe = Callable[[FloatArray, FloatArray], FloatArray]
"""``probe(guesses (F, 2), frames (F, 2, 2)) -> (F, 2)`` circle centres near the guesses, NaN where none."""


def _seed_pairs(blobs: Blobs, rho_nb: float, tol: float) -> list[tuple[int, int, int]]:
    """Seeds (i, j, k): blob i and two whitened neighbours at the lattice distance, nearly perpendicular."""
    c = blobs.centres_uv
    n = c.shape[0]
    if n < 3:
        return []
    avg = 0.5 * (blobs.covariances[:, None] + blobs.covariances[None, :])
    inv = np.linalg.inv(avg)
    d = c[None, :, :] - c[:, None, :]
    whitened2 = np.einsum("ijk,ijkl,ijl->ij", d, inv, d)
    dist = np.sqrt(np.maximum(whitened2, 0.0))
    shapes = _normalised_shapes(blobs.covariances)
    shape_gap = np.linalg.norm(shapes[:, None] - shapes[None, :], axis=2)
    size = np.sqrt(np.linalg.det(blobs.covariances))
    size_ratio = np.abs(np.log(size[:, None] / size[None, :]))
    near = (np.abs(dist / rho_nb - 1.0) < tol) & (shape_gap < 0.5) & (size_ratio < math.log(2.0))
    np.fill_diagonal(near, False)
    # whitening of blob i: maps its ellipse to a circle, so lattice steps become orthogonal and equal
    lam, vec = np.linalg.eigh(blobs.covariances)
    white = np.einsum("bij,bj,bkj->bik", vec, 1.0 / np.sqrt(lam), vec)
    seeds: list[tuple[float, int, int, int]] = []
    for i in np.argsort(-blobs.contrast):
        nb = np.flatnonzero(near[i])
        if nb.size < 2:
            continue
        w = (white[i] @ d[i, nb].T).T
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        cos = np.abs(w @ w.T)
        a, b = np.nonzero(np.triu(cos < 0.3, 1))
        if a.size == 0:
            continue
        # the nearest perpendicular pair: lattice steps, not diagonals (√2 farther)
        best = int(np.argmin(dist[i, nb[a]] + dist[i, nb[b]]))
        seeds.append((-float(nb.size), int(i), int(nb[a[best]]), int(nb[b[best]])))
    seeds.sort(key=lambda s: s[0])
    return [(i, j, k) for _, i, j, k in seeds]


def _grow(
    seed: tuple[int, int, int],
    centres: FloatArray,
    available: BoolArray,
    span: int,
    tol: float,
    probe: Probe,
    radius_lattice: float,
) -> _Lattice:
    """Grow a lattice from a seed; regrow on the finer lattice if the seed's steps were diagonals."""
    lattice = _grow_once(seed, centres, available, span, tol, probe, radius_lattice)
    finer = _finer_seed(lattice, centres, available, tol)
    if finer is None:
        return lattice
    return _grow_once(finer, centres, available, span, tol, probe, radius_lattice)


def _finer_seed(
    lattice: _Lattice, centres: FloatArray, available: BoolArray, tol: float
) -> tuple[int, int, int] | None:
    """A seed on the lattice √2 finer when blobs sit at the centres of the lattice's cells, else None.

    Two diagonal steps of a square grid are perpendicular and of equal length too; the lattice they span
    holds every other circle, and the circles it misses sit at its cell centres.
    """
    S = lattice.sites
    if S.shape[0] < 4:
        return None
    keys = set(map(tuple, S.tolist()))
    corners = [(int(x), int(y)) for x, y in S.tolist() if {(x + 1, y), (x, y + 1), (x + 1, y + 1)} <= keys]
    free = available.copy()
    free[lattice.used_blobs] = False
    cand = np.flatnonzero(free)
    if not corners or cand.size == 0:
        return None
    H = _fit_map(S.astype(np.float64), lattice.centres)
    cells = np.array(corners, dtype=np.float64) + 0.5
    pred = _apply(H, cells)
    step = np.linalg.norm(
        _apply(H, cells + np.array([0.5, 0.5])) - pred, axis=1
    )  # half a diagonal = finer step
    dist = np.linalg.norm(pred[:, None, :] - centres[cand][None], axis=2)
    if np.mean(dist.min(axis=1) < tol * step) < 0.4 or lattice.blobs[0] < 0:
        return None
    o = S[0].astype(np.float64)
    targets = _apply(H, o + np.array([[0.5, 0.5], [0.5, -0.5]]))
    d2 = np.linalg.norm(targets[:, None, :] - centres[cand][None], axis=2)
    j, k = cand[np.argmin(d2, axis=1)]
    if np.min(d2, axis=1).max() > tol * float(np.median(step)) or j == k:
        return None
    return int(lattice.blobs[0]), int(j), int(k)


def _frontier(S: npt.NDArray[np.int64], failed: set[tuple[int, int]], span: int) -> npt.NDArray[np.int64]:
    """Empty 4-neighbours of the sites ``S`` not known to be empty, keeping the lattice within ``span``."""
    taken = set(map(tuple, S.tolist())) | failed
    lo, hi = S.min(axis=0), S.max(axis=0)
    out = sorted(
        {
            (x, y)
            for x, y in (S[:, None, :] + _STEPS[None]).reshape(-1, 2).tolist()
            if (x, y) not in taken
            and max(hi[0], x) - min(lo[0], x) < span
            and max(hi[1], y) - min(lo[1], y) < span
        }
    )
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _grow_once(
    seed: tuple[int, int, int],
    centres: FloatArray,
    available: BoolArray,
    span: int,
    tol: float,
    probe: Probe,
    radius_lattice: float,
) -> _Lattice:
    """Grow a lattice from a seed, predicting each next site with a map fitted to the sites found so far.

    A predicted site takes the nearest free blob within ``tol`` steps (half that once six sites pin the
    map down); failing that, the image is probed there for a circle of the predicted shape, which finds
    circles merged with a neighbour or too uneven to be a blob.
    """
    sites = [(0, 0), (1, 0), (0, 1)]
    members = list(seed)
    positions = [centres[i] for i in seed]
    failed: set[tuple[int, int]] = set()
    free = available.copy()
    free[list(seed)] = False
    while True:
        S = np.array(sites, dtype=np.int64)
        H = _fit_map(S.astype(np.float64), np.array(positions))
        frontier = _frontier(S, failed, span)
        if frontier.shape[0] == 0:
            break
        F = frontier.astype(np.float64)
        pred = _apply(H, F)
        J = _map_jacobians(H, F)
        step = np.linalg.svd(J, compute_uv=False)[:, 1]  # the shorter lattice step, pixels
        radius = tol * step if len(sites) < 6 else 0.5 * tol * step
        cand = np.flatnonzero(free)
        best = np.full(len(F), -1, dtype=np.intp)
        if cand.size:
            dist = np.linalg.norm(pred[:, None, :] - centres[cand][None, :, :], axis=2)
            nearest = np.argmin(dist, axis=1)
            hit = dist[np.arange(len(F)), nearest] < radius
            best[hit] = cand[nearest[hit]]
        probed = np.full((len(F), 2), np.nan)
        miss = best < 0
        if miss.any():
            probed[miss] = probe(pred[miss], J[miss] * radius_lattice)
            far = np.linalg.norm(probed - pred, axis=1) >= tol * step
            probed[far] = np.nan
        added = False
        for f in range(len(F)):
            site = (int(frontier[f, 0]), int(frontier[f, 1]))
            if best[f] >= 0 and free[best[f]]:
                sites.append(site)
                members.append(int(best[f]))
                positions.append(centres[best[f]])
                free[best[f]] = False
                added = True
            elif best[f] < 0 and np.isfinite(probed[f]).all():
                sites.append(site)
                members.append(-1)
                positions.append(probed[f])
                added = True
            elif best[f] < 0:
                failed.add(site)
        if not added:
            break
    return _Lattice(np.array(sites, dtype=np.int64), np.array(members, dtype=np.intp), np.array(positions))


# -- sub-pixel centres ----------------------------------------------------------------------------------


def _outer_edges(
    response: npt.NDArray[np.float32], centres: FloatArray, frames: FloatArray, noise_sigma: float
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """Outermost falling edge on radial rays of predicted ellipses.

    Parameters
    ----------
    centres
        (B, 2) ray origins, pixels.
    frames
        (B, 2, 2) maps of the unit circle onto the predicted ellipse (pixels).

    Returns
    -------
    radius
        (B, M) edge position along each ray, in units of the predicted ellipse.
    found
        (B, M) bool: an edge was found on the ray.
    unit
        (M, 2) ray directions in the unit-circle frame.
    """
    n = centres.shape[0]
    theta = np.linspace(0.0, 2 * np.pi, _RAYS, endpoint=False)
    unit = np.stack([np.cos(theta), np.sin(theta)], -1)
    rho = np.linspace(_RAY_START, _RAY_END, _RAY_SAMPLES)
    step = rho[1] - rho[0]
    dirs = np.einsum("bij,mj->bmi", frames, unit)  # (B, M, 2) pixels per unit radius
    pts = centres[:, None, None, :] + rho[None, None, :, None] * dirs[:, :, None, :]
    map_u = pts[..., 0].reshape(n * _RAYS, _RAY_SAMPLES).astype(np.float32)
    map_v = pts[..., 1].reshape(n * _RAYS, _RAY_SAMPLES).astype(np.float32)
    prof = cv2.remap(response, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(n, _RAYS, _RAY_SAMPLES).astype(np.float64)
    grad = -(prof[..., 2:] - prof[..., :-2]) / (2 * step)  # falling edges positive; grad[s-1] is at sample s
    # About one pixel either side of a sample, in samples along the rays (one width per call).
    px_per_rho = float(np.median(np.linalg.norm(dirs, axis=2)))
    width = int(np.clip(np.rint(1.0 / (step * max(px_per_rho, 1e-9))), 2, _RAY_SAMPLES // 4))
    idx = np.arange(2, _RAY_SAMPLES - 2)
    inner = prof[..., np.clip(idx - width, 0, None)]
    outer = prof[..., np.clip(idx + width, None, _RAY_SAMPLES - 1)]
    middle = prof[..., idx]
    g = grad[..., idx - 1]
    peak = (g >= grad[..., idx - 2]) & (g > grad[..., idx])
    drop = inner - outer
    # A falling edge of the outline: a gradient maximum halfway down a drop of several noise sigmas to
    # a level near the background (not to a dimmer part of the circle's own, mirror-like, interior).
    peak &= (drop > 5.0 * noise_sigma) & (outer < 0.5 * inner)
    peak &= np.abs(middle - 0.5 * (inner + outer)) < 0.3 * drop
    found = peak.any(axis=-1)
    last = (idx.size - 1) - np.argmax(peak[..., ::-1], axis=-1)
    s = idx[last]
    gc = np.take_along_axis(grad, (s - 1)[..., None], -1)[..., 0]
    gm = np.take_along_axis(grad, (s - 2)[..., None], -1)[..., 0]
    gp = np.take_along_axis(grad, s[..., None], -1)[..., 0]
    denom = gm - 2 * gc + gp
    safe = np.where(np.abs(denom) > 1e-12, denom, 1.0)
    offset = np.where(np.abs(denom) > 1e-12, 0.5 * (gm - gp) / safe, 0.0)
    radius = rho[s] + np.clip(offset, -0.5, 0.5) * step
    return radius, found, unit


def refine_circles(
    response: npt.NDArray[np.float32],
    centres_uv: FloatArray,
    frames: FloatArray,
    noise_sigma: float,
    max_edge_rms_px: float,
) -> tuple[FloatArray, FloatArray]:
    """Sub-pixel centres of circles whose imaged shape is predicted (step 3 of the module docstring).

    Each circle's outline is sampled on radial rays; a circle is fitted to the outermost falling edges in
    the frame where the predicted ellipse is the unit circle (centre and scale free, shape fixed), by
    iteratively reweighted least squares. Fixing the shape keeps the fit well posed when only part of
    the outline has contrast, and makes an uneven interior irrelevant.

    Parameters
    ----------
    response
        (H, W) response image: circles positive, background near 0.
    centres_uv
        (B, 2) first guesses, pixels.
    frames
        (B, 2, 2) maps of the unit circle onto each predicted ellipse, pixels.
    noise_sigma
        Noise standard deviation of ``response``.
    max_edge_rms_px
        Largest accepted RMS distance of the outline points from the fit, pixels.

    Returns
    -------
    centres_uv
        (B, 2) refined centres, NaN where the outline was not found or not elliptic.
    edge_rms_px
        (B,) RMS of the kept outline points about the fit, pixels (NaN where rejected).
    """
    n = centres_uv.shape[0]
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0)
    radius, found, unit = _outer_edges(response, centres_uv, frames, noise_sigma)
    px = np.linalg.norm(np.einsum("bij,mj->bmi", frames, unit), axis=2)  # pixels per unit, per ray
    # A circle of radius s centred at z (small) meets the ray along u at r ≈ s + z·u: linear in (s, z).
    # Robust fit by iteratively reweighted least squares (Tukey's biweight) from the median radius, so
    # rays running into a touching neighbour or stopping at a bright patch inside do not pull the centre.
    X = np.column_stack([np.ones(_RAYS), unit])
    beta = np.zeros((n, 3))
    beta[:, 0] = np.where(found.any(axis=1), _row_median(radius, found), 1.0)
    w = found.astype(np.float64)
    for _ in range(5):
        res = radius - beta @ X.T
        spread = _MAD_TO_SIGMA * _row_median(np.abs(res), found)
        scale = np.maximum(spread, 0.1 / np.maximum(px.mean(axis=1), 1e-9))
        t = res / (4.685 * scale[:, None])
        w = np.where(found & (np.abs(t) < 1.0), (1.0 - t * t) ** 2, 0.0)
        normal = np.einsum("bm,mi,mj->bij", w, X, X) + 1e-9 * np.eye(3)
        beta = np.linalg.solve(normal, np.einsum("bm,bm,mi->bi", w, radius, X)[..., None])[..., 0]
    res_px = (radius - beta @ X.T) * px
    inlier = found & (w > 0)
    count = inlier.sum(axis=1)
    rms = np.sqrt(np.sum(np.where(inlier, res_px**2, 0.0), axis=1) / np.maximum(count, 1))
    z, scale = beta[:, 1:], beta[:, 0]
    ok = (
        (count >= 0.5 * _RAYS)
        & (rms <= max_edge_rms_px)
        & (np.linalg.norm(z, axis=1) < 0.5)
        & (scale > 0.7)
        & (scale < 1.4)
    )
    refined = centres_uv + np.einsum("bij,bj->bi", frames, z)
    refined[~ok] = np.nan
    return refined, np.where(ok, rms, np.nan)


# -- grids ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CircleGridDetection:
    """One circle grid found in an image, with the orderings its pattern cannot tell apart.

    Attributes
    ----------
    centres_uv
        (N, 2) sub-pixel circle centres ``(u, v)`` in the order of the pattern's
        :meth:`~thermomap.targets.CircleGridPattern.object_points` for one of the valid orderings; NaN
        rows for circles that were not found.
    orderings
        (K, N) index arrays: ``centres_uv[orderings[k]]`` is an equally valid ordering (the pattern's
        symmetries; a symmetric 4 × 4 grid has K = 8: 4 rotations, 4 mirrored). Row 0 is the identity.
    windings
        (K,) +1 or −1 per ordering: the sign of the determinant of the pattern-plane → image map.
        −1 (the pattern's first → second axis turns counter-clockwise on screen) for a pattern seen from
        the side its normal ``first × second`` points to, e.g. a trihedron face from the front; +1 for a
        plate's ``x → y`` seen from the front, or a mirror image.
    polarity
        ``cold`` or ``hot``: how the circles appeared.
    edge_rms_px
        (N,) RMS distance of each circle's outline points from its fitted ellipse, pixels (NaN if missing).
    contrast
        (N,) each circle's peak response above the background, image units (NaN if missing).
    residual_px
        RMS distance of the found centres from the homography fitted to them, pixels: a grid's regularity
        (lens distortion adds to it).
    step_px
        Median distance between neighbouring circles, pixels.
    """

    centres_uv: FloatArray
    orderings: IntArray
    windings: npt.NDArray[np.int8]
    polarity: Literal["cold", "hot"]
    edge_rms_px: FloatArray
    contrast: FloatArray
    residual_px: float
    step_px: float

    @property
    def found(self) -> BoolArray:
        """(N,) bool: the circle was found."""
        return np.asarray(np.isfinite(self.centres_uv).all(axis=1))

    @property
    def n_found(self) -> int:
        """Number of circles found."""
        return int(np.count_nonzero(self.found))

    def ordered(self, k: int) -> FloatArray:
        """(N, 2) centres in ordering ``k``."""
        return np.asarray(self.centres_uv[self.orderings[k]])

    @classmethod
    def from_centres(
        cls, centres_uv: npt.ArrayLike, pattern: CircleGridPattern, polarity: Literal["cold", "hot"] = "cold"
    ) -> CircleGridDetection:
        """A detection from centres found elsewhere (e.g. ``cv2.findCirclesGrid``), in pattern order.

        Parameters
        ----------
        centres_uv
            (N, 2) pixels in the order of ``pattern.object_points()`` (NaN rows: not found; at least 4).

        Raises
        ------
        ValueError
            On a shape other than the pattern's (N, 2) or fewer than 4 finite centres.
        """
        centres = np.asarray(centres_uv, dtype=np.float64)
        if centres.shape != (pattern.n_points, 2):
            raise ValueError(f"centres_uv must have shape ({pattern.n_points}, 2), got {centres.shape}")
        ok = np.asarray(np.isfinite(centres).all(axis=1))
        if ok.sum() < 4:
            raise ValueError(f"need at least 4 finite centres, got {int(ok.sum())}")
        object_xy = pattern.object_points()[:, :2]
        H = _fit_map(object_xy[ok], centres[ok])
        steps = np.linalg.norm(_map_jacobians(H, object_xy) * pattern.neighbour_distance_m, axis=1).mean(
            axis=1
        )
        residual = float(np.sqrt(np.mean(np.sum((centres[ok] - _apply(H, object_xy[ok])) ** 2, axis=1))))
        symmetries = pattern_symmetries(pattern)
        nan = np.full(pattern.n_points, np.nan)
        return cls(
            centres_uv=np.where(ok[:, None], centres, np.nan),
            orderings=symmetries,
            windings=_windings(pattern, centres),
            polarity=polarity,
            edge_rms_px=nan,
            contrast=nan.copy(),
            residual_px=residual,
            step_px=float(np.median(steps)),
        )

    def orderings_with_winding(self, winding: int) -> IntArray:
        """Indices ``k`` of the orderings whose winding is ``winding`` (+1 or −1)."""
        if winding not in (1, -1):
            raise ValueError(f"winding must be +1 or -1, got {winding!r}")
        return np.flatnonzero(self.windings == winding)


def _windings(pattern: CircleGridPattern, centres: FloatArray) -> npt.NDArray[np.int8]:
    """Winding of every ordering: the identity's (from the grid's homography) times each symmetry's sign."""
    object_xy = pattern.object_points()[:, :2]
    ok = np.isfinite(centres).all(axis=1)
    H = _fit_map(object_xy[ok], centres[ok])
    J = _map_jacobians(H, object_xy[ok].mean(axis=0, keepdims=True))[0]
    base = 1 if np.linalg.det(J) > 0 else -1
    return np.asarray(base * _symmetries(pattern)[1], dtype=np.int8)


def _grid_from_lattice(
    lattice: _Lattice,
    blobs: Blobs,
    response: npt.NDArray[np.float32],
    pattern: CircleGridPattern,
    pattern_sites: npt.NDArray[np.int64],
    symmetries: IntArray,
    polarity: Literal["cold", "hot"],
    opts: CircleGridOptions,
) -> list[tuple[CircleGridDetection, IntArray]]:
    """Detections (with the blobs they used) for each best placement of a grown lattice on the pattern."""
    n_pattern = pattern.n_points
    need = math.ceil(opts.min_found_fraction * n_pattern)
    count, placements = _placements(lattice.sites, pattern_sites)
    if count < min(need, n_pattern) * 0.75 or count < 4:
        return []
    object_xy = pattern.object_points()[:, :2]
    out: list[tuple[CircleGridDetection, IntArray]] = []
    seen: set[tuple[tuple[int, ...], tuple[int, ...]]] = set()
    for index in placements:
        on = index >= 0
        start = np.full((n_pattern, 2), np.nan)
        start[index[on]] = lattice.centres[on]
        used = np.full(n_pattern, -1, dtype=np.intp)
        used[index[on]] = lattice.blobs[on]
        key = tuple(sorted(int(b) for b in lattice.blobs[on] if b >= 0))
        canonical = min(tuple(used[perm].tolist()) for perm in symmetries)
        if (key, canonical) in seen:  # a symmetry of the pattern: the same grid
            continue
        seen.add((key, canonical))
        detection = _refine_grid(start, response, object_xy, pattern, symmetries, blobs, polarity, opts)
        if detection is not None and detection.n_found >= need:
            blobs_on = lattice.blobs[on]
            out.append((detection, blobs_on[blobs_on >= 0]))
    return out


def _refine_grid(
    start: FloatArray,
    response: npt.NDArray[np.float32],
    object_xy: FloatArray,
    pattern: CircleGridPattern,
    symmetries: IntArray,
    blobs: Blobs,
    polarity: Literal["cold", "hot"],
    opts: CircleGridOptions,
) -> CircleGridDetection | None:
    centres = start.copy()
    rms = np.full(centres.shape[0], np.nan)
    for _ in range(2):
        ok = np.isfinite(centres).all(axis=1)
        if ok.sum() < 4:
            return None
        H = _fit_map(object_xy[ok], centres[ok])
        guess = np.where(ok[:, None], centres, _apply(H, object_xy))
        frames = _map_jacobians(H, object_xy) * (pattern.diameter_m / 2)
        refined, rms = refine_circles(response, guess, frames, blobs.noise_sigma, opts.max_edge_rms_px)
        inside = np.asarray(np.isfinite(refined).all(axis=1))
        inside[inside] = (
            (refined[inside, 0] >= 0)
            & (refined[inside, 1] >= 0)
            & (refined[inside, 0] <= response.shape[1] - 1)
            & (refined[inside, 1] <= response.shape[0] - 1)
        )
        refined[~inside] = np.nan
        centres = refined
    ok = np.isfinite(centres).all(axis=1)
    if ok.sum() < 4:
        return None
    H = _fit_map(object_xy[ok], centres[ok])
    steps = np.linalg.norm(_map_jacobians(H, object_xy) * pattern.neighbour_distance_m, axis=1).mean(axis=1)
    step_px = float(np.median(steps))
    # A plane's circles obey a homography to within a few hundredths of a pixel, lens distortion
    # included; a circle far off it was found on a blob of another grid or has a biased outline.
    inlier = ok.copy()
    for _ in range(3):
        H = _fit_map(object_xy[inlier], centres[inlier])
        off = np.linalg.norm(centres - _apply(H, object_xy), axis=1)
        spread = _MAD_TO_SIGMA * float(np.median(off[inlier]))
        new = ok & (off <= max(_OUTLIER_SIGMAS * spread, _MIN_OUTLIER_PX)) & (off <= 0.15 * step_px)
        if new.sum() < 4 or np.array_equal(new, inlier):
            break
        inlier = new
    bad = ok & ~inlier
    centres[bad] = np.nan
    rms[bad] = np.nan
    ok = inlier
    if ok.sum() < 4:
        return None
    H = _fit_map(object_xy[ok], centres[ok])
    residual = float(np.sqrt(np.mean(np.sum((centres[ok] - _apply(H, object_xy[ok])) ** 2, axis=1))))
    if residual > opts.max_residual_fraction * step_px:
        return None
    contrast = np.full(centres.shape[0], np.nan)
    if len(blobs):
        dist = np.linalg.norm(centres[:, None, :] - blobs.centres_uv[None], axis=2)
        nearest = np.argmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
        contrast = np.where(ok, blobs.contrast[nearest], np.nan)
    return CircleGridDetection(
        centres_uv=centres,
        orderings=symmetries,
        windings=_windings(pattern, centres),
        polarity=polarity,
        edge_rms_px=np.where(ok, rms, np.nan),
        contrast=contrast,
        residual_px=residual,
        step_px=step_px,
    )


def _detect_polarity(
    image: npt.ArrayLike,
    pattern: CircleGridPattern,
    polarity: Literal["cold", "hot"],
    opts: CircleGridOptions,
) -> list[CircleGridDetection]:
    raw = np.asarray(image)
    img = check_image(raw)
    response = _response(img, polarity, opts.max_diameter_px)
    sigma = _noise_sigma(img, np.issubdtype(raw.dtype, np.integer))
    blobs = _blobs_from_response(response, sigma, opts)
    if len(blobs) < 4:
        return []
    pattern_sites = pattern_lattice(pattern)
    symmetries = pattern_symmetries(pattern)
    span = int(np.ptp(pattern_sites, axis=0).max()) + 2
    rho_nb = 4.0 * pattern.neighbour_distance_m / pattern.diameter_m
    available = np.ones(len(blobs), dtype=np.bool_)
    grown = np.zeros(len(blobs), dtype=np.bool_)
    detections: list[CircleGridDetection] = []
    radius_lattice = pattern.diameter_m / 2 / pattern.neighbour_distance_m

    def probe(guesses: FloatArray, frames: FloatArray) -> FloatArray:
        found, _ = refine_circles(response, guesses, frames, blobs.noise_sigma, opts.max_edge_rms_px)
        return found

    for seed in _seed_pairs(blobs, rho_nb, opts.lattice_tolerance):
        # a seed inside a lattice grown before would grow the same lattice again
        if not available[list(seed)].all() or grown[seed[0]]:
            continue
        lattice = _grow(
            seed, blobs.centres_uv, available, span, opts.lattice_tolerance, probe, radius_lattice
        )
        if lattice.sites.shape[0] < 4:
            continue
        grown[lattice.used_blobs] = True
        results = _grid_from_lattice(
            lattice, blobs, response, pattern, pattern_sites, symmetries, polarity, opts
        )
        for detection, used in results:
            available[used] = False
            # blobs on the grid's circles are spent too, whichever lattice site they came from
            c = detection.centres_uv[detection.found]
            near = np.linalg.norm(blobs.centres_uv[:, None, :] - c[None], axis=2).min(axis=1)
            available[near < 0.3 * detection.step_px] = False
            if not any(_same_grid(detection, other) for other in detections):
                detections.append(detection)
    return detections


def _same_grid(a: CircleGridDetection, b: CircleGridDetection) -> bool:
    """Whether two detections share most of their circles (the same grid found twice)."""
    ca, cb = a.centres_uv[a.found], b.centres_uv[b.found]
    near = np.linalg.norm(ca[:, None, :] - cb[None], axis=2).min(axis=1) < 0.3 * min(a.step_px, b.step_px)
    return bool(np.count_nonzero(near) >= 0.5 * min(ca.shape[0], cb.shape[0]))


def detect_circle_grids(
    image: npt.ArrayLike,
    pattern: CircleGridPattern,
    n_grids: int | None = 3,
    *,
    polarity: PolarityOption = "auto",
    options: CircleGridOptions | None = None,
) -> list[CircleGridDetection]:
    """Find grids of ``pattern`` in one thermal image.

    Parameters
    ----------
    image
        (H, W) single-channel image: mono16 counts, kelvin or 8-bit grey (not normalised beforehand:
        the response is computed in the image's units).
    pattern
        The circle grid to look for (its size, spacing/diameter ratio and layout are used).
    n_grids
        Return at most this many grids, the best first (most circles found, then the most regular);
        ``None`` returns every grid found. A trihedron shows mirror images of its faces' grids in the
        other faces: ask for all of them (``None``) and let the geometry
        (:func:`~thermomap.detect.target_pose.trihedron_pose`) pick.
    polarity
        ``cold``: circles darker than their surround; ``hot``: brighter; ``auto``: the pattern's own
        polarity, then the other one if that finds no grid.
    options
        Tuning, see :class:`CircleGridOptions`.

    Returns
    -------
    list of CircleGridDetection
        Empty when no grid is found (no error).

    Raises
    ------
    ValueError
        On an image that is not 2-D and finite, an unknown polarity or ``n_grids < 1``.
    """
    opts = options or CircleGridOptions()
    if n_grids is not None and n_grids < 1:
        raise ValueError(f"n_grids must be >= 1 or None, got {n_grids}")
    if polarity not in ("auto", "cold", "hot"):
        raise ValueError(f"polarity must be 'auto', 'cold' or 'hot', got {polarity!r}")
    if polarity == "auto":
        tries: tuple[Literal["cold", "hot"], ...] = (
            (pattern.polarity, "hot") if pattern.polarity == "cold" else (pattern.polarity, "cold")
        )
    else:
        tries = (polarity,)
    best: list[CircleGridDetection] = []
    for pol in tries:
        best = _detect_polarity(image, pattern, pol, opts)
        if best:  # the other polarity only when this one finds nothing
            break
    best.sort(key=lambda g: (-g.n_found, g.residual_px))
    best = best if n_grids is None else best[:n_grids]
    logger.debug("detect_circle_grids: %d grids (%s)", len(best), [g.n_found for g in best])
    return best
