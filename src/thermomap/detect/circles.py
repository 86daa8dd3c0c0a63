"""Circle grids in thermal images: :func:`detect_circle_grids`, its result and the grids' ambiguity.

Pipeline of :func:`detect_circle_grids`, one module a step:

1. **Response** and 2. **blobs** (:mod:`thermomap.detect.circle_blobs`): a morphological black-hat /
   top-hat in the image's own units, thresholded at rising levels into elliptic blobs.
3. **Lattices** (:mod:`thermomap.detect.circle_lattice`): a grid grows from a blob and two perpendicular
   whitened neighbours, predicting each next site with a homography
   (:mod:`thermomap.detect.homography`) and probing the image where no blob is; the lattice is matched
   to the pattern's layout in lattice coordinates under the 8 lattice symmetries
   (:mod:`thermomap.detect.circle_layout`).
4. **Sub-pixel centres** (:mod:`thermomap.detect.circle_refine`): each circle's outline is found on
   radial rays and a circle of the shape the grid's homography predicts is fitted to it. Here, circles
   off the grid's homography by more than 4 robust sigmas (a plane's circles obey one to a few
   hundredths of a pixel) are dropped (NaN).

Why not ``cv2.findCirclesGrid`` per cluster: on the trihedron each face shows, interleaved with its own
grid, the mirror images of the other two faces' grids, as contrasted; spatial clusters then hold several
grids and OpenCV's grid finder fails or mixes them (``bench/bench_patterns.py`` measures it). OpenCV's
centres can still be used: :meth:`CircleGridDetection.from_centres`.

Ambiguity (contract): the pattern's own symmetries make several orderings of the same centres equally
valid (a symmetric ``n × n`` grid: 4 rotations and 4 mirrored orders). :class:`CircleGridDetection` keeps
them all in ``orderings`` with the ``winding`` each gives; the right one is decided by geometry
(:func:`thermomap.detect.trihedron_grids.trihedron_pose`), not here. A mirror image of a grid is a grid
too: it is reported like any other.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.detect.circle_blobs import Blobs, CircleGridOptions, response_and_blobs
from thermomap.detect.circle_lattice import Lattice, LatticeGrowth, lattice_seeds
from thermomap.detect.circle_layout import (
    lattice_placements,
    pattern_lattice,
    pattern_symmetries,
    symmetry_signs,
)
from thermomap.detect.circle_refine import refine_circles
from thermomap.detect.homography import apply_homography, fit_homography, homography_jacobians
from thermomap.detect.preprocess import PolarityChoice
from thermomap.targets import CircleGridPattern

__all__ = ["CircleGridDetection", "detect_circle_grids"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

_MAD_TO_SIGMA = 1.4826
# Grid circles farther than this many robust sigmas (and this many pixels) from the grid's homography
# are dropped.
_OUTLIER_SIGMAS = 4.0
_MIN_OUTLIER_PX = 0.3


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
        H = fit_homography(object_xy[ok], centres[ok])
        steps = np.linalg.norm(
            homography_jacobians(H, object_xy) * pattern.neighbour_distance_m, axis=1
        ).mean(axis=1)
        residual = float(
            np.sqrt(np.mean(np.sum((centres[ok] - apply_homography(H, object_xy[ok])) ** 2, axis=1)))
        )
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


def _windings(pattern: CircleGridPattern, centres_uv: FloatArray) -> npt.NDArray[np.int8]:
    """Winding of every ordering: the identity's (from the grid's homography) times each symmetry's sign."""
    object_xy = pattern.object_points()[:, :2]
    ok = np.isfinite(centres_uv).all(axis=1)
    H = fit_homography(object_xy[ok], centres_uv[ok])
    J = homography_jacobians(H, object_xy[ok].mean(axis=0, keepdims=True))[0]
    base = 1 if np.linalg.det(J) > 0 else -1
    return np.asarray(base * symmetry_signs(pattern), dtype=np.int8)


def _grid_from_lattice(
    lattice: Lattice,
    blobs: Blobs,
    response: npt.NDArray[np.float32],
    pattern: CircleGridPattern,
    pattern_sites: npt.NDArray[np.int64],
    symmetries: IntArray,
    polarity: Literal["cold", "hot"],
    options: CircleGridOptions,
) -> list[tuple[CircleGridDetection, IntArray]]:
    """Detections (with the blobs they used) for each best placement of a grown lattice on the pattern."""
    n_pattern = pattern.n_points
    need = math.ceil(options.min_found_fraction * n_pattern)
    count, placements = lattice_placements(lattice.sites, pattern_sites)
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
        detection = _refine_grid(start, response, object_xy, pattern, symmetries, blobs, polarity, options)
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
    options: CircleGridOptions,
) -> CircleGridDetection | None:
    """Step 4 on one placement: sub-pixel centres from ``start`` (NaN: predicted), outliers dropped.

    None when fewer than 4 circles remain or the centres are too far from the grid's homography.
    """
    centres = start.copy()
    rms = np.full(centres.shape[0], np.nan)
    for _ in range(2):
        ok = np.isfinite(centres).all(axis=1)
        if ok.sum() < 4:
            return None
        H = fit_homography(object_xy[ok], centres[ok])
        guess = np.where(ok[:, None], centres, apply_homography(H, object_xy))
        frames = homography_jacobians(H, object_xy) * (pattern.diameter_m / 2)
        refined, rms = refine_circles(response, guess, frames, blobs.noise_sigma, options.max_edge_rms_px)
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
    H = fit_homography(object_xy[ok], centres[ok])
    steps = np.linalg.norm(homography_jacobians(H, object_xy) * pattern.neighbour_distance_m, axis=1).mean(
        axis=1
    )
    step_px = float(np.median(steps))
    # A plane's circles obey a homography to within a few hundredths of a pixel, lens distortion
    # included; a circle far off it was found on a blob of another grid or has a biased outline.
    inlier = ok.copy()
    for _ in range(3):
        H = fit_homography(object_xy[inlier], centres[inlier])
        off = np.linalg.norm(centres - apply_homography(H, object_xy), axis=1)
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
    H = fit_homography(object_xy[ok], centres[ok])
    residual = float(
        np.sqrt(np.mean(np.sum((centres[ok] - apply_homography(H, object_xy[ok])) ** 2, axis=1)))
    )
    if residual > options.max_residual_fraction * step_px:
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
    options: CircleGridOptions,
) -> list[CircleGridDetection]:
    """Every grid of ``pattern`` made of circles of one ``polarity`` (steps 1 to 4)."""
    response, blobs = response_and_blobs(image, polarity, options)
    if len(blobs) < 4:
        return []
    pattern_sites = pattern_lattice(pattern)
    symmetries = pattern_symmetries(pattern)
    span = int(np.ptp(pattern_sites, axis=0).max()) + 2
    whitened_step = 4.0 * pattern.neighbour_distance_m / pattern.diameter_m
    available = np.ones(len(blobs), dtype=np.bool_)
    grown = np.zeros(len(blobs), dtype=np.bool_)
    detections: list[CircleGridDetection] = []
    radius_lattice = pattern.diameter_m / 2 / pattern.neighbour_distance_m

    def probe(guesses: FloatArray, frames: FloatArray) -> FloatArray:
        found, _ = refine_circles(response, guesses, frames, blobs.noise_sigma, options.max_edge_rms_px)
        return found

    growth = LatticeGrowth(blobs.centres_uv, span, options.lattice_tolerance, probe, radius_lattice)
    for seed in lattice_seeds(blobs, whitened_step, options.lattice_tolerance):
        # a seed inside a lattice grown before would grow the same lattice again
        if not available[list(seed)].all() or grown[seed[0]]:
            continue
        lattice = growth.grow(seed, available)
        if lattice.sites.shape[0] < 4:
            continue
        grown[lattice.used_blobs] = True
        results = _grid_from_lattice(
            lattice, blobs, response, pattern, pattern_sites, symmetries, polarity, options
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


def _same_grid(first: CircleGridDetection, second: CircleGridDetection) -> bool:
    """Whether two detections share most of their circles (the same grid found twice)."""
    ca, cb = first.centres_uv[first.found], second.centres_uv[second.found]
    near = np.linalg.norm(ca[:, None, :] - cb[None], axis=2).min(axis=1) < 0.3 * min(
        first.step_px, second.step_px
    )
    return bool(np.count_nonzero(near) >= 0.5 * min(ca.shape[0], cb.shape[0]))


def detect_circle_grids(
    image: npt.ArrayLike,
    pattern: CircleGridPattern,
    n_grids: int | None = 3,
    *,
    polarity: PolarityChoice = "auto",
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
        (:func:`~thermomap.detect.trihedron_grids.trihedron_pose`) pick.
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
