"""Checkerboard detection in thermal images with model-based sub-pixel corners.

Detection runs in three steps:

1. **Search** (OpenCV). ``findChessboardCornersSB`` on the 8-bit stretch of the frame (see
   :mod:`thermomap.detect.preprocess`), first at half resolution (four times faster), then at full
   resolution and, with ``upsample`` > 1, on upsampled images (boards with squares of a few
   pixels); the classic ``findChessboardCorners`` (half, then full resolution, with its fast check)
   is the fallback. ``polarity="auto"`` tries the frame as it is (hot bright) and inverted.
2. **Refinement** (:func:`refine_corners`). Each corner is fitted, on the frame's own float values
   (no 8-bit quantisation, no interpolation), with the model of two blurred straight edges
   crossing at the corner, ``I = a0 + a1 E1 + a2 E2 + a3 E1 E2`` with ``Ei = erf(li / (√2 σ))``
   and ``li`` the signed distance to edge ``i``: four free quadrant levels, two edge angles, one
   blur ``σ`` and the corner. The fit uses the pixels along the two edges up to 3/4 of the way to
   the neighbouring corners (two strips of half-width ``half_width_px``), many more than a
   gradient window (``cornerSubPix``) of the same safe radius, which more than halves the corner
   error on blurred 10–20 px squares (0.02 px against 0.05–0.07 px on the simulator's frames).
   ``cornerSubPix`` runs first and brings the search's corners (off by up to a few pixels at half
   resolution, with SB's isolated ~0.5 px jumps on small squares) into the fit's basin, so no
   upsampled search is needed for accuracy; it is also the fallback of a corner whose fit fails.
3. **Order** (:func:`orient_corners`). OpenCV's order of a board is ambiguous under a 180° turn (and
   under 90° turns of a square board). The rule, in this order:

   * *colour*: when ``polarity`` is ``cold`` or ``hot`` and the turns give the board's top-left
     square different colours (``cols + rows`` odd, e.g. 5 × 6 inner corners), the order whose
     top-left square has the target's painted colour wins (exact for any pose);
   * *upright*: otherwise, the order whose rows run most nearly along ``+u`` (image right) wins,
     i.e. the board is taken as held within ±90° of upright, the first corner at the top-left.

   The corners then match :meth:`thermomap.targets.PlateTarget.object_points` (row-major,
   columns first, origin at the top-left inner corner).
4. **Checks** (:func:`grid_problem`). A grid OpenCV returns is trusted only when every corner lies
   inside the image with a margin, its outline is a convex quadrilateral, its rows and columns run
   monotonically, neighbouring squares have consistent sizes (no step of more than a factor 2 along
   a row or column, no corner off the line of its neighbours by a third of a square) and a
   homography maps the ideal grid onto it within half a square. A grid that fails is dropped (the
   reason goes to ``on_reject``); so is a search or refinement in which OpenCV raises.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
import numpy.typing as npt
from scipy.special import erf

from thermomap.detect.preprocess import ImageLike, PolarityChoice, PreparedImage, prepare
from thermomap.targets.patterns import Polarity

__all__ = [
    "CheckerboardDetection",
    "Orientation",
    "RefinedCorners",
    "check_inner_corners",
    "detect_checkerboard",
    "grid_problem",
    "orient_corners",
    "refine_corners",
    "square_sizes_px",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

_SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
_SQRT2 = float(np.sqrt(2.0))
_MIN_COLOUR_CONTRAST = 0.05  # of the stretched range: below it the square colours decide nothing


def check_inner_corners(inner_corners: tuple[int, int]) -> tuple[int, int]:
    """Validate ``(cols, rows)`` of inner corners: two integers ≥ 2, else ``ValueError``."""
    pair = tuple(inner_corners)
    if len(pair) != 2 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in pair):
        raise ValueError(f"inner_corners must be two integers (cols, rows), got {inner_corners!r}")
    cols, rows = int(pair[0]), int(pair[1])
    if cols < 2 or rows < 2:
        raise ValueError(f"inner_corners must be at least (2, 2), got ({cols}, {rows})")
    return cols, rows


def _check_corners(corners_uv: npt.ArrayLike, inner_corners: tuple[int, int]) -> FloatArray:
    cols, rows = inner_corners
    corners = np.asarray(corners_uv, dtype=np.float64).reshape(-1, 2) if np.size(corners_uv) else None
    if corners is None or corners.shape != (cols * rows, 2):
        got = np.shape(corners_uv)
        raise ValueError(
            f"corners_uv must have shape ({cols * rows}, 2) for {cols}x{rows} corners, got {got}"
        )
    if not np.isfinite(corners).all():
        raise ValueError("corners_uv must be finite")
    return corners


def square_sizes_px(corners_uv: npt.ArrayLike, inner_corners: tuple[int, int]) -> FloatArray:
    """(N,) distance in pixels from each corner to its nearest grid neighbour (row or column)."""
    cols, rows = check_inner_corners(inner_corners)
    grid = _check_corners(corners_uv, (cols, rows)).reshape(rows, cols, 2)
    along_row = np.linalg.norm(np.diff(grid, axis=1), axis=2)  # (rows, cols-1)
    along_col = np.linalg.norm(np.diff(grid, axis=0), axis=2)  # (rows-1, cols)
    nearest = np.full((rows, cols), np.inf)
    nearest[:, :-1] = np.minimum(nearest[:, :-1], along_row)
    nearest[:, 1:] = np.minimum(nearest[:, 1:], along_row)
    nearest[:-1, :] = np.minimum(nearest[:-1, :], along_col)
    nearest[1:, :] = np.minimum(nearest[1:, :], along_col)
    return nearest.reshape(-1)


# ---------------------------------------------------------------------------------------- refinement
@dataclass(frozen=True, eq=False)
class RefinedCorners:
    """Result of :func:`refine_corners`.

    Attributes
    ----------
    corners_uv
        (N, 2) refined corners, pixels ``(u, v)``.
    blur_sigma_px
        (N,) fitted edge blur σ in pixels (optics, pixel footprint and motion together); NaN
        where the fit failed.
    contrast
        (N,) fitted contrast between the painted and the base quadrants, in the image's units
        (positive); NaN where the fit failed.
    converged
        (N,) True where the model fit succeeded; elsewhere ``corners_uv`` holds the
        ``cornerSubPix`` result.
    """

    corners_uv: FloatArray
    blur_sigma_px: FloatArray
    contrast: FloatArray
    converged: npt.NDArray[np.bool_]


def _unit(vectors: FloatArray) -> FloatArray:
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return vectors / np.where(norm > 0, norm, 1.0)


def _edge_model(
    px: FloatArray,
    py: FloatArray,
    params: FloatArray,
) -> tuple[FloatArray, ...]:
    """Edge distances and erf profiles of the two-edge corner model for every window pixel."""
    cx, cy, th1, th2, sigma = (params[:, i : i + 1] for i in range(5))
    rx, ry = px - cx, py - cy
    c1, s1, c2, s2 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2)
    l1 = rx * c1 + ry * s1
    l2 = rx * c2 + ry * s2
    t1 = -rx * s1 + ry * c1
    t2 = -rx * s2 + ry * c2
    e1 = erf(l1 / (_SQRT2 * sigma))
    e2 = erf(l2 / (_SQRT2 * sigma))
    return l1, l2, t1, t2, e1, e2, c1, s1, c2, s2


def _strip_weights(
    l1: FloatArray, l2: FloatArray, t1: FloatArray, t2: FloatArray, reach: FloatArray, half_width: float
) -> FloatArray:
    taper1 = 0.5 * (1.0 - np.tanh((np.abs(t1) - reach) / 1.4))
    taper2 = 0.5 * (1.0 - np.tanh((np.abs(t2) - reach) / 1.4))
    return np.maximum(
        np.exp(-0.5 * (l1 / half_width) ** 2) * taper1, np.exp(-0.5 * (l2 / half_width) ** 2) * taper2
    )


def refine_corners(
    image: npt.ArrayLike,
    corners_uv: npt.ArrayLike,
    inner_corners: tuple[int, int],
    *,
    half_width_px: float = 2.0,
    max_reach_px: float = 9.0,
    max_iterations: int = 20,
) -> RefinedCorners:
    """Refine checkerboard corners by fitting the two-edge corner model (see the module docstring).

    Parameters
    ----------
    image
        (H, W) single-channel image in any units (counts, kelvin, a stretch); not quantised.
    corners_uv
        (cols·rows, 2) corners within a third of a square of the truth, row-major as OpenCV
        returns them; ``cornerSubPix`` refines them first.
    inner_corners
        ``(cols, rows)`` of the grid (gives each corner's edge directions and spacing).
    half_width_px
        Half-width (Gaussian σ) of the strips along the edges that the fit weighs, pixels.
    max_reach_px
        Longest reach of a strip along its edge, pixels (it is also capped at 3/4 of the distance
        to the neighbouring corner, so that no other edge enters the fit).
    max_iterations
        Gauss–Newton iterations at most.

    Returns
    -------
    RefinedCorners
        Corners in the input's order; a corner whose model fit fails (no contrast, a shift of
        more than a quarter of its square, an implausible blur) keeps the ``cornerSubPix`` result.
    """
    gray = np.asarray(image, dtype=np.float64)
    if gray.ndim != 2:
        raise ValueError(f"image must have shape (H, W), got {gray.shape}")
    cols, rows = check_inner_corners(inner_corners)
    coarse = _check_corners(corners_uv, (cols, rows))
    n = coarse.shape[0]
    # cornerSubPix first: it pulls corners in from a third of a square away (the search's corners
    # at half resolution can be off by several pixels), and it is the fallback of a failed fit.
    start = _subpix(gray, coarse, square_sizes_px(coarse, (cols, rows)))
    grid = start.reshape(rows, cols, 2)
    along_row = _unit(np.asarray(np.gradient(grid, axis=1)).reshape(-1, 2))
    along_col = _unit(np.asarray(np.gradient(grid, axis=0)).reshape(-1, 2))
    spacing = square_sizes_px(start, (cols, rows))
    reach = np.clip(0.75 * spacing, 2.0, max_reach_px)[:, None]
    height, width = gray.shape

    # Edge normals: edge 1 runs along the row direction, edge 2 along the column direction.
    params = np.column_stack(
        [
            start,
            np.arctan2(along_row[:, 0], -along_row[:, 1]),
            np.arctan2(along_col[:, 0], -along_col[:, 1]),
            np.full(n, 0.8),
        ]
    )
    # One pixel window per corner, padded to a common size (weights of the padding are zero).
    radius = int(np.ceil(reach.max()))
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    du, dv = (a.reshape(-1) for a in np.meshgrid(offsets, offsets))
    centre = np.rint(start)
    px = centre[:, 0:1] + du
    py = centre[:, 1:2] + dv
    l1, l2, t1, t2, *_ = _edge_model(px, py, params)
    keep = _strip_weights(l1, l2, t1, t2, reach, half_width_px) > 1e-2
    keep &= (px >= 0) & (px <= width - 1) & (py >= 0) & (py <= height - 1)
    m = max(int(keep.sum(axis=1).max()), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :m]
    px = np.take_along_axis(px, order, axis=1)
    py = np.take_along_axis(py, order, axis=1)
    inside = np.take_along_axis(keep, order, axis=1)
    values = gray[np.clip(py, 0, height - 1).astype(np.intp), np.clip(px, 0, width - 1).astype(np.intp)]

    damping = 1e-3
    alpha = np.zeros((n, 4))
    for _ in range(max_iterations):
        l1, l2, t1, t2, e1, e2, c1, s1, c2, s2 = _edge_model(px, py, params)
        weights = _strip_weights(l1, l2, t1, t2, reach, half_width_px) * inside
        basis = np.stack([np.ones_like(e1), e1, e2, e1 * e2], axis=2)  # (n, m, 4)
        weighted = basis * weights[:, :, None]
        normal = weighted.transpose(0, 2, 1) @ basis + 1e-12 * np.eye(4)
        alpha = np.linalg.solve(normal, (weighted.transpose(0, 2, 1) @ values[:, :, None]))[:, :, 0]
        residual = values - (basis @ alpha[:, :, None])[:, :, 0]
        sigma = params[:, 4:5]
        gauss = np.sqrt(2.0 / np.pi) / sigma
        d1 = (alpha[:, 1:2] + alpha[:, 3:4] * e2) * gauss * np.exp(-0.5 * (l1 / sigma) ** 2)
        d2 = (alpha[:, 2:3] + alpha[:, 3:4] * e1) * gauss * np.exp(-0.5 * (l2 / sigma) ** 2)
        jac = np.stack(
            [
                -(d1 * c1 + d2 * c2),
                -(d1 * s1 + d2 * s2),
                d1 * t1,
                d2 * t2,
                -(d1 * l1 + d2 * l2) / sigma,
                basis[:, :, 0],
                basis[:, :, 1],
                basis[:, :, 2],
                basis[:, :, 3],
            ],
            axis=2,
        )
        jw = jac * weights[:, :, None]
        hess = jw.transpose(0, 2, 1) @ jac
        diag = np.diagonal(hess, axis1=1, axis2=2)
        hess = hess + (damping * diag + 1e-12)[:, :, None] * np.eye(9)
        step = np.linalg.solve(hess, (jw.transpose(0, 2, 1) @ residual[:, :, None]))[:, :5, 0]
        step[:, :2] = np.clip(step[:, :2], -0.5, 0.5)
        step[:, 4] = np.clip(step[:, 4], -0.3, 0.3)
        params[:, :5] += step
        params[:, 4] = np.clip(params[:, 4], 0.2, 8.0)
        if np.abs(step[:, :2]).max() < 1e-3:
            break

    refined = params[:, :2].copy()
    sigma = params[:, 4].copy()
    contrast = np.abs(alpha[:, 3]) * 2.0  # quadrant levels differ by ±a3 about the mean: 2|a3|
    noise = np.sqrt(np.sum(weights * residual**2, axis=1) / np.maximum(np.sum(weights, axis=1), 1e-9))
    shift = np.linalg.norm(refined - start, axis=1)
    converged = (
        np.isfinite(refined).all(axis=1)
        & (shift <= np.maximum(1.0, 0.25 * spacing))
        & (sigma > 0.2)
        & (sigma < 0.4 * spacing)
        & (contrast > 6.0 * noise)
    )
    if not converged.all():
        refined[~converged] = start[~converged]
        logger.debug("model fit failed for %d of %d corners; cornerSubPix used", (~converged).sum(), n)
    sigma[~converged] = np.nan
    contrast[~converged] = np.nan
    return RefinedCorners(refined, sigma, contrast, converged)


def _subpix(gray: FloatArray, corners: FloatArray, spacing: FloatArray) -> FloatArray:
    if corners.shape[0] == 0:
        return corners
    half = max(2, round(0.3 * float(np.median(spacing))))
    image = np.asarray(gray, dtype=np.float32)
    points = corners.astype(np.float32).reshape(-1, 1, 2)
    out = cv2.cornerSubPix(image, points, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


# ---------------------------------------------------------------------------------------------- order
def _measured_polarity(unit: npt.NDArray[np.float32], grid: FloatArray) -> tuple[Polarity, float]:
    """Polarity of the squares of the board's top-left colour, and the colour contrast (stretched units)."""
    centres = 0.25 * (grid[:-1, :-1] + grid[1:, 1:] + grid[:-1, 1:] + grid[1:, :-1])
    rows, cols = centres.shape[:2]
    # Inner square (i, j) is square (i + 1, j + 1) of the board, whose top-left square is painted.
    painted = (np.add.outer(np.arange(rows), np.arange(cols)) % 2) == 0
    map_xy = centres.reshape(1, -1, 2).astype(np.float32)
    smooth = cv2.GaussianBlur(unit, (0, 0), 1.0)
    samples = cv2.remap(smooth, map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR).reshape(rows, cols)
    if painted.all() or not painted.any():  # a 2x2-corner board has one inner square: no comparison
        return "cold", 0.0
    difference = float(samples[~painted].mean() - samples[painted].mean())
    return ("cold" if difference > 0 else "hot"), abs(difference)


class Orientation(NamedTuple):
    """Result of :func:`orient_corners`.

    Attributes
    ----------
    corners_uv
        (N, 2) corners in the target's order.
    order
        (N,) index into the input: ``corners_uv = input[order]``.
    polarity
        Polarity of the squares of the board's top-left colour, in that order.
    rule
        ``"colour"`` or ``"upright"``: the rule that decided.
    """

    corners_uv: FloatArray
    order: npt.NDArray[np.intp]
    polarity: Polarity
    rule: str


def orient_corners(
    corners_uv: npt.ArrayLike,
    inner_corners: tuple[int, int],
    unit_image: npt.ArrayLike,
    polarity: PolarityChoice = "auto",
) -> Orientation:
    """Put detected corners in the target's order (rule in the module docstring).

    Parameters
    ----------
    corners_uv
        (cols·rows, 2) corners in any of the board's symmetric orders.
    inner_corners
        ``(cols, rows)``.
    unit_image
        (H, W) stretched image, hot bright (:attr:`PreparedImage.unit`), to read square colours.
    polarity
        The target's polarity, or ``auto`` (then only the upright rule applies).
    """
    cols, rows = check_inner_corners(inner_corners)
    corners = _check_corners(corners_uv, (cols, rows))
    unit = np.asarray(unit_image, dtype=np.float32)
    index = np.arange(cols * rows).reshape(rows, cols)
    candidates = [index, index[::-1, ::-1]]
    if cols == rows:
        candidates += [np.rot90(index, 1), np.rot90(index, 3)]
    measured = [_measured_polarity(unit, corners[c]) for c in candidates]
    rule = "upright"
    pool = list(range(len(candidates)))
    kinds = {m[0] for m in measured if m[1] >= _MIN_COLOUR_CONTRAST}
    if polarity in ("cold", "hot") and len(kinds) == 2:
        matching = [i for i in pool if measured[i][0] == polarity and measured[i][1] >= _MIN_COLOUR_CONTRAST]
        if matching:
            pool, rule = matching, "colour"
    rightness = []
    for i in pool:
        grid = corners[candidates[i]]
        direction = (grid[:, -1] - grid[:, 0]).sum(axis=0)
        rightness.append(direction[0] / max(float(np.linalg.norm(direction)), 1e-12))
    best = pool[int(np.argmax(rightness))]
    order = np.asarray(candidates[best].reshape(-1), dtype=np.intp)
    return Orientation(corners[order], order, measured[best][0], rule)


# ------------------------------------------------------------------------------------------- checks
def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], dtype=np.float64)


def grid_problem(
    corners_uv: npt.ArrayLike,
    inner_corners: tuple[int, int],
    image_size: tuple[int, int],
    *,
    margin_px: float = 2.0,
) -> str | None:
    """Why a detected grid cannot be the board (``None`` when it passes every check).

    Parameters
    ----------
    corners_uv
        (cols·rows, 2) corners, row-major in OpenCV's order (any of the board's symmetric orders).
    inner_corners
        ``(cols, rows)``.
    image_size
        ``(width, height)`` of the image, pixels.
    margin_px
        Least distance of every corner from the image border, pixels.

    Returns
    -------
    str or None
        ``"outside the image"``, ``"not convex"``, ``"rows or columns not monotonic"``,
        ``"inconsistent squares"`` or ``"off a homography"``.

    Examples
    --------
    >>> u, v = np.meshgrid(np.arange(3) * 10.0 + 20, np.arange(2) * 10.0 + 20)
    >>> grid = np.column_stack([u.ravel(), v.ravel()])
    >>> grid_problem(grid, (3, 2), (64, 48)) is None
    True
    >>> grid_problem(grid[[1, 0, 2, 3, 4, 5]], (3, 2), (64, 48))
    'rows or columns not monotonic'
    """
    cols, rows = check_inner_corners(inner_corners)
    corners = _check_corners(corners_uv, (cols, rows))
    width, height = image_size
    u, v = corners[:, 0], corners[:, 1]
    if (
        u.min() < margin_px - 0.5
        or v.min() < margin_px - 0.5
        or u.max() > width - 0.5 - margin_px
        or v.max() > height - 0.5 - margin_px
    ):
        return "outside the image"
    grid = corners.reshape(rows, cols, 2)
    outline = np.array([grid[0, 0], grid[0, -1], grid[-1, -1], grid[-1, 0]])
    edges = np.roll(outline, -1, axis=0) - outline
    turns = _cross(edges, np.roll(edges, -1, axis=0))
    if not (np.all(turns > 0) or np.all(turns < 0)):
        return "not convex"
    along_row = np.diff(grid, axis=1)  # (rows, cols-1, 2)
    along_col = np.diff(grid, axis=0)  # (rows-1, cols, 2)
    row_dir = along_row.reshape(-1, 2).mean(axis=0)
    col_dir = along_col.reshape(-1, 2).mean(axis=0)
    if (along_row @ row_dir <= 0).any() or (along_col @ col_dir <= 0).any():
        return "rows or columns not monotonic"
    step_row = np.linalg.norm(along_row, axis=2)
    step_col = np.linalg.norm(along_col, axis=2)
    if min(step_row.min(), step_col.min()) < 1.0:
        return "inconsistent squares"
    ratios = [step_row[:, 1:] / step_row[:, :-1], step_col[1:, :] / step_col[:-1, :]]
    if any(r.size and (r.max() > 2.0 or r.min() < 0.5) for r in ratios):
        return "inconsistent squares"
    bend_row = np.linalg.norm(grid[:, 2:] - 2 * grid[:, 1:-1] + grid[:, :-2], axis=2)
    bend_col = np.linalg.norm(grid[2:] - 2 * grid[1:-1] + grid[:-2], axis=2)
    if (bend_row.size and (bend_row > step_row[:, 1:] / 3).any()) or (
        bend_col.size and (bend_col > step_col[1:] / 3).any()
    ):
        return "inconsistent squares"
    ideal = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), axis=-1).reshape(-1, 2).astype(np.float64)
    H, _ = cv2.findHomography(ideal, corners, 0)
    if H is None or not np.isfinite(H).all():
        return "off a homography"
    mapped = cv2.perspectiveTransform(ideal.reshape(-1, 1, 2), H).reshape(-1, 2)
    residual = float(np.sqrt(np.mean(np.sum((mapped - corners) ** 2, axis=1))))
    if not residual <= 0.5 * float(np.median(np.concatenate([step_row.ravel(), step_col.ravel()]))):
        return "off a homography"
    return None


# ------------------------------------------------------------------------------------------ detection
@dataclass(frozen=True, eq=False)
class CheckerboardDetection:
    """A checkerboard found in an image.

    Attributes
    ----------
    corners_uv
        (cols·rows, 2) inner corners, pixels ``(u, v)``, in the order of
        :meth:`thermomap.targets.PlateTarget.object_points` (rule in the module docstring).
    inner_corners
        ``(cols, rows)``.
    polarity
        How the squares of the board's top-left colour look in this image: ``cold`` or ``hot``.
    orientation_rule
        ``"colour"`` or ``"upright"``: what fixed the order.
    method
        ``"sb"`` (``findChessboardCornersSB``) or ``"classic"`` (``findChessboardCorners``).
    search_scale
        Image scale at which the search succeeded (0.5, 1, 2, ...).
    blur_sigma_px
        Median fitted edge blur σ, pixels: the sharpness measure (a smeared frame has a larger σ).
    contrast
        Median fitted contrast between painted and base squares, in the frame's units.
    square_px
        Median distance between neighbouring corners, pixels.
    min_square_px
        Smallest distance between neighbouring corners, pixels (foreshortening shows here).
    refined
        (N,) True where the model fit refined the corner (else ``cornerSubPix``).
    image_size
        ``(width, height)`` of the image, pixels.
    """

    corners_uv: FloatArray
    inner_corners: tuple[int, int]
    polarity: Polarity
    orientation_rule: str
    method: str
    search_scale: float
    blur_sigma_px: float
    contrast: float
    square_px: float
    min_square_px: float
    refined: npt.NDArray[np.bool_]
    image_size: tuple[int, int]

    @property
    def n_corners(self) -> int:
        return int(self.corners_uv.shape[0])

    def grid(self) -> FloatArray:
        """(rows, cols, 2) view of :attr:`corners_uv`."""
        cols, rows = self.inner_corners
        return self.corners_uv.reshape(rows, cols, 2)


def _search_scales(width: int, upsample: float) -> list[float]:
    scales = [0.5] if width >= 400 else []
    scales.append(1.0)
    scale = 2.0
    while scale <= upsample + 1e-9:
        scales.append(scale)
        scale += 1.0
    return scales


def _resize(image: npt.NDArray[np.uint8], scale: float) -> npt.NDArray[np.uint8]:
    if scale == 1.0:
        return image
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
    return np.asarray(cv2.resize(image, None, fx=scale, fy=scale, interpolation=interpolation))


def _search(
    prepared: PreparedImage,
    inner_corners: tuple[int, int],
    polarities: list[Polarity],
    upsample: float,
    clahe: bool,
    fallback: bool,
) -> tuple[FloatArray, str, float] | None:
    width = prepared.gray.shape[1]
    pictures = {p: prepared.detection_u8(p, clahe=clahe) for p in polarities}
    for scale in _search_scales(width, upsample):
        for polarity in polarities:
            found, corners = cv2.findChessboardCornersSB(
                _resize(pictures[polarity], scale), inner_corners, flags=_SB_FLAGS
            )
            if found:
                uv = (np.asarray(corners, dtype=np.float64).reshape(-1, 2) + 0.5) / scale - 0.5
                return uv, "sb", scale
    if fallback:
        for scale in _search_scales(width, 1.0):
            for polarity in polarities:
                picture = _resize(pictures[polarity], scale)
                found, corners = cv2.findChessboardCorners(picture, inner_corners, flags=_CLASSIC_FLAGS)
                if found:
                    uv = (np.asarray(corners, dtype=np.float64).reshape(-1, 2) + 0.5) / scale - 0.5
                    return uv, "classic", scale
    return None


def detect_checkerboard(
    image: ImageLike,
    inner_corners: tuple[int, int],
    *,
    polarity: PolarityChoice = "auto",
    upsample: float = 1.0,
    clahe: bool = False,
    fallback: bool = True,
    refine: bool = True,
    prepared: PreparedImage | None = None,
    on_reject: Callable[[str], None] | None = None,
) -> CheckerboardDetection | None:
    """Find a checkerboard's inner corners with sub-pixel accuracy.

    Parameters
    ----------
    image
        A :class:`~thermomap.types.ThermalFrame` or an (H, W) / (H, W, 3) array of any dtype:
        ``mono16`` counts, kelvin, 8-bit grey or colour. It is not modified.
    inner_corners
        ``(cols, rows)`` of inner corners, as in ``target.yml``.
    polarity
        ``cold`` or ``hot``: how the target's painted squares look (decides the board's order when
        its colours can, see the module docstring); ``auto`` tries both for the search and orders
        by the upright rule.
    upsample
        Largest image scale the search tries: 1 (default) searches at half and full resolution;
        2 or 3 also on upsampled images, for boards with squares of under ~6 px, at several
        times the cost (the sub-pixel refinement does not need it).
    clahe
        Equalise the 8-bit search picture (CLAHE) for low-contrast boards.
    fallback
        Try the classic ``findChessboardCorners`` when ``findChessboardCornersSB`` fails.
    refine
        Fit the corner model (else only ``cornerSubPix``).
    prepared
        The output of :func:`~thermomap.detect.preprocess.prepare` for ``image``, if already made.
    on_reject
        Called with the reason when OpenCV returned a grid that fails the checks
        (:func:`grid_problem`) or raised: the detection is dropped, not silently wrong.

    Returns
    -------
    CheckerboardDetection or None
        ``None`` when no complete board is found (absent, cut by the image edge, too blurred) or
        the grid found fails the checks.

    Examples
    --------
    A 5 × 4 board with 20 px squares whose first inner corner is at pixel (19.5, 19.5):

    >>> import cv2, numpy as np
    >>> from thermomap.targets import CheckerboardPattern
    >>> board = CheckerboardPattern((5, 4), 1.0, (1.0, 1.0))
    >>> v, u = np.mgrid[0:120, 0:140]
    >>> painted = board.painted_mask((np.column_stack([u.ravel(), v.ravel()]) + 0.5) / 20.0)
    >>> counts = np.where(painted, 30000.0, 31000.0).reshape(120, 140).astype(np.float32)
    >>> frame = cv2.GaussianBlur(counts, (0, 0), 1.0).astype(np.uint16)
    >>> found = detect_checkerboard(frame, (5, 4), polarity="cold")
    >>> np.round(found.corners_uv[:2], 2).tolist(), found.orientation_rule
    ([[19.5, 19.5], [39.5, 19.5]], 'colour')
    """
    cols, rows = check_inner_corners(inner_corners)
    if polarity not in ("auto", "cold", "hot"):
        raise ValueError(f"polarity must be 'auto', 'cold' or 'hot', got {polarity!r}")
    if not upsample >= 1.0:
        raise ValueError(f"upsample must be >= 1, got {upsample}")
    polarities: list[Polarity] = ["cold", "hot"] if polarity == "auto" else [polarity]

    def rejected(reason: str) -> None:
        logger.debug("detected grid dropped: %s", reason)
        if on_reject is not None:
            on_reject(reason)

    try:
        work = prepared if prepared is not None else prepare(image)
        height, width = work.gray.shape
        found = _search(work, (cols, rows), polarities, upsample, clahe, fallback)
        if found is None:
            return None
        coarse, method, scale = found
        problem = grid_problem(coarse, (cols, rows), (width, height))
        if problem is not None:
            rejected(problem)
            return None
        if refine:
            result = refine_corners(work.gray, coarse, (cols, rows))
            corners, converged = result.corners_uv, result.converged
            blur = float(np.nanmedian(result.blur_sigma_px)) if converged.any() else float("nan")
            contrast = float(np.nanmedian(result.contrast)) if converged.any() else float("nan")
        else:
            spacing = square_sizes_px(coarse, (cols, rows))
            corners = _subpix(work.gray.astype(np.float64), coarse, spacing)
            converged = np.zeros(corners.shape[0], dtype=np.bool_)
            blur, contrast = float("nan"), float("nan")
    except cv2.error as err:
        rejected(f"OpenCV failed: {' '.join(str(err).split())[:120]}")
        return None
    problem = grid_problem(corners, (cols, rows), (width, height), margin_px=0.0)
    if problem is not None:
        rejected(problem)
        return None
    oriented = orient_corners(corners, (cols, rows), work.unit, polarity)
    spacing = square_sizes_px(oriented.corners_uv, (cols, rows))
    return CheckerboardDetection(
        corners_uv=oriented.corners_uv,
        inner_corners=(cols, rows),
        polarity=oriented.polarity,
        orientation_rule=oriented.rule,
        method=method,
        search_scale=scale,
        blur_sigma_px=blur,
        contrast=contrast,
        square_px=float(np.median(spacing)),
        min_square_px=float(spacing.min()),
        refined=converged[oriented.order],
        image_size=(width, height),
    )
