"""Find a calibration plate in a whole LiDAR scan, without a hand-made crop box.

The pipeline uses the ring structure of a spinning LiDAR (a VLP-16: 16 rings 2° apart):

1. each ring, in azimuth order, is cut into straight pieces at range jumps, azimuth gaps and bends
   (:func:`~thermomap.detect.cloud_scan.scan_lines`);
2. pieces no longer than the plate's diagonal are grown, across adjacent rings, into planar patches
   (:func:`~thermomap.detect.cloud_patches.grow_patches`);
3. each patch crossed by at least ``min_rings`` rings gets a RANSAC plane refitted by least squares,
   and is kept if its outline fits inside the plate (at some in-plane rotation), covers enough of it,
   and its plane does not continue beyond it (floors, walls and table tops do);
4. the survivors are ranked by a score; two that score alike are reported as ambiguous.

Score (documented contract): ``score = coverage · size_match · planarity · ring_support · facing``, each
factor in (0, 1]:

- ``coverage = min(1, outline area / plate area)``;
- ``size_match = Π min(e, p) / max(e, p)`` over the sorted sides ``e`` of the outline's minimum-area
  rectangle and the sorted plate sides ``p`` (penalises too small and too large alike);
- ``planarity = 1 / (1 + (rms / distance_threshold_m)²)``;
- ``ring_support = rings / (rings + 2)`` (more rings, more evidence, with diminishing returns);
- ``facing = (1 + cos α) / 2``, α the angle between the plane's normal and the line of sight to the
  plate's centre: targets are presented towards the sensors, grazing planes are a poor match.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypedDict

import numpy as np
import numpy.typing as npt

from thermomap.detect.cloud_outline import RectangleFit
from thermomap.detect.cloud_patches import PatchOptions
from thermomap.detect.cloud_rectangles import (
    RectangleCriteria,
    Rejection,
    check_criteria,
    rectangle_candidates,
    size_match,
)
from thermomap.detect.cloud_scan import ScanLineOptions, ScanLines
from thermomap.detect.cloud_surface import Surface
from thermomap.errors import ThermomapError
from thermomap.geometry import Plane
from thermomap.types import PointCloud

if TYPE_CHECKING:
    from typing_extensions import Unpack  # typing.Unpack from Python 3.11 on

__all__ = [
    "AmbiguousTargetError",
    "PlateSearch",
    "PlateSearchArguments",
    "PlateSegment",
    "Rejection",
    "check_size",
    "find_plates",
    "segment_plate",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


class AmbiguousTargetError(ThermomapError):
    """Two or more candidates match the target equally well: picking one would be luck.

    Attributes
    ----------
    candidates
        The candidates that tie, best first (:class:`PlateSegment` or ``TrihedronSegment``).
    """

    def __init__(self, message: str, candidates: tuple[object, ...]) -> None:
        super().__init__(message)
        self.candidates = candidates


@dataclass(frozen=True, eq=False)
class PlateSegment:
    """The plate found in a scan.

    Attributes
    ----------
    plane
        Least-squares plane of ``inlier_points``, in the cloud's (LiDAR) frame. Its normal points away
        from the sensor (``distance >= 0``); the plate's front faces the sensor along ``-normal``.
    inlier_points
        (K, 3) the plate's points, metres.
    indices
        (K,) their indices in the input cloud.
    inner_points
        (K', 3) the points at least ``edge_margin_m`` inside the plate's sampled outline (the convex hull
        of ``inlier_points`` in the plane): the outline lies inside the plate, so these points are at
        least that far from its true edges, away from the mixed returns of the edges.
    inner_indices
        (K',) their indices in the input cloud.
    ring_count
        Number of rings crossing the plate.
    extent_m
        ``(short, long)`` sides of the minimum-area rectangle around the sampled outline, metres. The
        rings sample only part of the plate's height, so this is at most (about) the plate's size.
    fit_rms_m
        RMS distance of ``inlier_points`` from ``plane``, metres.
    coverage
        Sampled outline area over plate area.
    score
        See the module docstring.
    centre_m
        (3,) centroid of ``inlier_points``, metres.
    """

    plane: Plane
    inlier_points: FloatArray
    indices: IntArray
    inner_points: FloatArray
    inner_indices: IntArray
    ring_count: int
    extent_m: tuple[float, float]
    fit_rms_m: float
    coverage: float
    score: float
    centre_m: FloatArray


@dataclass(frozen=True, eq=False)
class PlateSearch:
    """Every plate candidate of a scan, best first, and the patches rejected on the way."""

    candidates: tuple[PlateSegment, ...]
    rejections: tuple[Rejection, ...]

    def summary(self) -> str:
        """One line: how many candidates, and the most common rejection reasons."""
        reasons: dict[str, int] = {}
        for r in self.rejections:
            key = r.reason.split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
        top = ", ".join(f"{n}× {k}" for k, n in sorted(reasons.items(), key=lambda kv: -kv[1])[:4])
        return f"{len(self.candidates)} candidate(s); rejected: {top or 'nothing'}"


class PlateSearchArguments(TypedDict, total=False):
    """The keyword arguments of :func:`find_plates` that :func:`segment_plate` passes on.

    Their defaults are :func:`find_plates`'s; see :func:`segment_plate` for their meaning.
    """

    max_range_m: float
    distance_threshold_m: float
    edge_margin_m: float
    size_tolerance_m: float
    min_coverage: float
    min_rings: int
    min_points: int
    continuation_fraction: float
    scan_options: ScanLineOptions | None
    patch_options: PatchOptions | None


def check_size(size_m: tuple[float, float] | float, name: str, count: int) -> tuple[float, ...]:
    """Return a target size as ``count`` positive finite floats; raise :class:`ValueError` otherwise."""
    values = np.atleast_1d(np.asarray(size_m, dtype=np.float64))
    if values.shape != (count,):
        raise ValueError(f"{name} must have shape ({count},), got {values.shape}")
    if not np.all(np.isfinite(values) & (values > 0.0)):
        raise ValueError(f"{name} must be positive and finite, got {tuple(values)}")
    return tuple(float(v) for v in values)


def find_plates(
    cloud: PointCloud,
    plate_size_m: tuple[float, float],
    *,
    rng: np.random.Generator,
    max_range_m: float = 8.0,
    distance_threshold_m: float = 0.03,
    edge_margin_m: float = 0.05,
    size_tolerance_m: float = 0.1,
    min_coverage: float = 0.3,
    min_rings: int = 3,
    min_points: int = 30,
    continuation_fraction: float = 0.05,
    scan_options: ScanLineOptions | None = None,
    patch_options: PatchOptions | None = None,
) -> PlateSearch:
    """Every plate-like surface of a scan, best first; see :func:`segment_plate` for the parameters."""
    w, h = check_size(plate_size_m, "plate_size_m", 2)
    criteria = check_criteria(
        RectangleCriteria(
            size_m=(w, h),
            threshold_m=distance_threshold_m,
            size_tolerance_m=size_tolerance_m,
            min_coverage=min_coverage,
            min_rings=min_rings,
            min_points=min_points,
            continuation_fraction=continuation_fraction,
        )
    )
    if not edge_margin_m >= 0.0:
        raise ValueError(f"edge_margin_m must be >= 0, got {edge_margin_m}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    scan, patches, results = rectangle_candidates(
        cloud,
        criteria,
        rng,
        max_range_m=max_range_m,
        min_seed_chord_m=0.5 * min(w, h),
        scan_options=scan_options,
        patch_options=patch_options,
    )
    candidates: list[PlateSegment] = []
    rejections: list[Rejection] = []
    for result in results:
        if isinstance(result, Rejection):
            rejections.append(result)
        else:
            surface, fit = result
            candidates.append(_segment(scan, surface, fit, criteria, edge_margin_m=edge_margin_m))
    candidates.sort(key=lambda c: -c.score)
    search = PlateSearch(tuple(candidates), tuple(rejections))
    logger.debug("find_plates: %d patches; %s", len(patches), search.summary())
    return search


def segment_plate(
    cloud: PointCloud,
    plate_size_m: tuple[float, float],
    *,
    rng: np.random.Generator,
    ambiguity_ratio: float = 0.8,
    **search: Unpack[PlateSearchArguments],
) -> PlateSegment | None:
    """Find the plate in a whole scan.

    Every parameter but ``ambiguity_ratio`` is passed on to :func:`find_plates`, whose defaults apply
    (:class:`PlateSearchArguments`).

    Parameters
    ----------
    cloud
        One scan in the LiDAR frame (sensor at the origin), metres, preferably with its ``ring`` field.
    plate_size_m
        ``(width, height)`` of the plate, metres (the order does not matter: any in-plane rotation is
        accepted).
    rng
        Random generator for RANSAC; the same seed gives the same result.
    max_range_m
        Points farther away are ignored, metres.
    distance_threshold_m
        Plane inlier threshold, metres: about twice the range noise (VLP-16: ~1.5 cm, plus ring-to-ring
        offsets of up to 2 cm). Also the bend tolerance of scan lines and the coplanarity tolerance.
    edge_margin_m
        Inner points lie at least this far inside the plate's sampled outline, metres.
    size_tolerance_m
        How far the sampled outline may overflow the plate (range noise, beam width), metres.
    min_coverage
        Least sampled outline area, as a fraction of the plate's area.
    min_rings, min_points
        Fewest rings crossing the plate, and fewest points on it.
    continuation_fraction
        A plane with more than this fraction of its points again (and at least 5 points) on the same
        plane within 0.3 m outside its outline is part of a larger surface, not the plate.
    ambiguity_ratio
        When the second-best candidate scores at least this fraction of the best, the result is
        ambiguous.
    scan_options, patch_options
        Low-level thresholds; by default derived from the arguments above.

    Returns
    -------
    The best candidate, or None when no surface of the scan matches the plate (the reasons are logged
    at DEBUG level; :func:`find_plates` returns them).

    Raises
    ------
    AmbiguousTargetError
        When two candidates score within ``ambiguity_ratio`` of each other; its ``candidates`` holds them.
    ValueError
        On invalid arguments.
    """
    if not 0.0 < ambiguity_ratio <= 1.0:
        raise ValueError(f"ambiguity_ratio must be in (0, 1], got {ambiguity_ratio}")
    found = find_plates(cloud, plate_size_m, rng=rng, **search)
    if not found.candidates:
        logger.debug("segment_plate: no plate found; %s", found.summary())
        return None
    best = found.candidates[0]
    ties = tuple(c for c in found.candidates[1:] if c.score >= ambiguity_ratio * best.score)
    if ties:
        where = "; ".join(
            f"score {c.score:.2f} at ({c.centre_m[0]:.2f}, {c.centre_m[1]:.2f}, {c.centre_m[2]:.2f}) m"
            for c in (best, *ties)
        )
        raise AmbiguousTargetError(f"{1 + len(ties)} plate candidates score alike: {where}", (best, *ties))
    return best


def _segment(
    scan: ScanLines, surface: Surface, fit: RectangleFit, criteria: RectangleCriteria, *, edge_margin_m: float
) -> PlateSegment:
    points = scan.points[surface.positions]
    centre = points.mean(axis=0)
    coverage = surface.area_m2 / criteria.area_m2
    planarity = 1.0 / (1.0 + (surface.rms_m / criteria.threshold_m) ** 2)
    ring_support = surface.ring_count / (surface.ring_count + 2.0)
    facing = (1.0 + abs(float(surface.plane.normal @ centre)) / float(np.linalg.norm(centre))) / 2.0
    inner = surface.inner(edge_margin_m)
    return PlateSegment(
        plane=surface.plane,
        inlier_points=points,
        indices=scan.index[surface.positions],
        inner_points=points[inner],
        inner_indices=scan.index[surface.positions[inner]],
        ring_count=surface.ring_count,
        extent_m=fit.extent_m,
        fit_rms_m=surface.rms_m,
        coverage=coverage,
        score=min(1.0, coverage) * size_match(fit, criteria.size_m) * planarity * ring_support * facing,
        centre_m=centre,
    )
