"""The cloud side of a pair: every surface of a scan that could be the target, and how to compare them.

A whole scan often holds more than one target-like surface (a table's side is the size of a plate), and
the segmentation's own ranking can pick the wrong one. Acquisition therefore keeps every candidate of a
scan (:func:`search_cloud`) and decides later, with two pieces of evidence the cloud alone lacks: time
(the target is still while the camera sees it still, the furniture is still all the time) and the
camera's view of the target (:func:`~thermomap.acquisition.pattern.view_agreement`).
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from thermomap.detect.cloud_planes import AmbiguousTargetError, PlateSegment, find_plates
from thermomap.detect.cloud_trihedron import TrihedronSegment, segment_trihedron
from thermomap.geometry import Plane
from thermomap.targets import PlateTarget, Target, TrihedronTarget
from thermomap.types import PointCloud, ring_numbers

__all__ = [
    "CandidateMatch",
    "CloudCandidate",
    "CloudSearch",
    "MatchTolerance",
    "PlatePoints",
    "match_candidates",
    "scan_rings",
    "search_cloud",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
RingArray = npt.NDArray[np.uint16]
PlatePoints = Literal["inliers", "inner"]

# Fewer inner points than this and a plate keeps all its inliers instead.
_MIN_INNER_POINTS = 30


@dataclass(frozen=True, eq=False)
class CloudCandidate:
    """One surface of a scan that may be the target.

    Attributes
    ----------
    kind
        ``"plate"`` or ``"trihedron"``.
    planes
        The target's planes in the LiDAR frame (one for a plate, the faces 0, 1, 2 of a trihedron in the
        segmentation's documented order), normals away from the sensor.
    points
        Per plane, the (K, 3) LiDAR points kept for calibration, metres.
    indices
        Per plane, the (K,) indices of ``points`` in the scan.
    centre_m
        (3,) the plate's point centroid, or the trihedron's corner, LiDAR frame, metres.
    score
        The segmentation's score (higher is better).
    notes
        The segmentation's doubts (uncertain face order, nearly parallel planes).
    rings
        Per plane, the (K,) ``ring`` field of the scan at ``indices`` (uint16 laser numbers), or None when
        the scan has no ``ring`` field.
    """

    kind: Literal["plate", "trihedron"]
    planes: tuple[Plane, ...]
    points: tuple[FloatArray, ...]
    indices: tuple[npt.NDArray[np.intp], ...]
    centre_m: FloatArray
    score: float
    notes: tuple[str, ...] = ()
    rings: tuple[RingArray, ...] | None = None

    @property
    def num_points(self) -> int:
        return int(sum(p.shape[0] for p in self.points))

    @property
    def centroids_m(self) -> FloatArray:
        """(G, 3) centroid of every plane's points, metres."""
        return np.stack([p.mean(axis=0) for p in self.points])

    def describe(self) -> str:
        """A short human-readable location: ``plate at (x, y, z) m``."""
        x, y, z = self.centre_m
        where = "corner" if self.kind == "trihedron" else "centre"
        return f"{self.kind} {where} at ({x:.2f}, {y:.2f}, {z:.2f}) m"


@dataclass(frozen=True, eq=False)
class CloudSearch:
    """The candidates of one scan, best segmentation score first, and why there are none if so."""

    candidates: tuple[CloudCandidate, ...]
    reason: str = ""

    @property
    def found(self) -> bool:
        return bool(self.candidates)


def scan_rings(cloud: PointCloud) -> RingArray | None:
    """The scan's (N,) ``ring`` field as uint16 laser numbers, or None when it has none or it does not fit.

    The segmentation already refuses a ``ring`` field that is not (N,) whole numbers >= 0; numbers above
    65535 (no such LiDAR) are logged and dropped, as is a field of another length.
    """
    field = cloud.fields.get("ring")
    if field is None:
        return None
    try:
        ring = ring_numbers(field, len(cloud))
    except ValueError as err:
        logger.warning("ignoring the scan's ring field: %s", err)
        return None
    if ring.size and ring.max() > 65535:
        logger.warning("ignoring the scan's ring field: not laser numbers in [0, 65535]")
        return None
    return ring.astype(np.uint16)


def _take_rings(
    rings: RingArray | None, indices: tuple[npt.NDArray[np.intp], ...]
) -> tuple[RingArray, ...] | None:
    return None if rings is None else tuple(rings[i] for i in indices)


def _plate_candidate(seg: PlateSegment, plate_points: PlatePoints, rings: RingArray | None) -> CloudCandidate:
    inner = plate_points == "inner" and seg.inner_points.shape[0] >= _MIN_INNER_POINTS
    points = seg.inner_points if inner else seg.inlier_points
    indices = (np.asarray(seg.inner_indices if inner else seg.indices),)
    return CloudCandidate(
        "plate",
        (seg.plane,),
        (np.asarray(points),),
        indices,
        np.asarray(seg.centre_m),
        seg.score,
        rings=_take_rings(rings, indices),
    )


def _trihedron_candidate(seg: TrihedronSegment, rings: RingArray | None) -> CloudCandidate:
    indices = tuple(np.asarray(i) for i in seg.face_indices)
    return CloudCandidate(
        "trihedron",
        tuple(seg.planes),
        tuple(np.asarray(p) for p in seg.face_points),
        indices,
        np.asarray(seg.corner_m),
        seg.score,
        tuple(seg.ambiguities),
        _take_rings(rings, indices),
    )


def search_cloud(
    cloud: PointCloud,
    target: Target,
    *,
    rng: np.random.Generator,
    max_candidates: int = 4,
    plate_points: PlatePoints = "inliers",
    max_range_m: float = 8.0,
    corner_tol_m: float = 0.4,
) -> CloudSearch:
    """Every target-like surface of a whole scan (no crop box).

    Parameters
    ----------
    cloud
        One scan, LiDAR frame, metres (with its ``ring`` field when it has one).
    target
        A :class:`~thermomap.targets.PlateTarget` or :class:`~thermomap.targets.TrihedronTarget`.
    rng
        Random generator for the segmentation's RANSAC.
    max_candidates
        Keep at most this many candidates (the best-scoring).
    plate_points
        Which plate points to keep: ``"inliers"`` (every point on the plate) or ``"inner"`` (those at least
        the segmentation's edge margin inside the sampled outline, away from mixed edge returns; all
        inliers when fewer than 30 are inside).
    max_range_m
        Points farther away are ignored, metres.
    corner_tol_m
        Trihedron: largest distance of the corner from each face's sampled outline, metres. Wider than the
        segmentation's default (0.2 m): a face crossed by a few rings far from the corner (seen from below or
        above) has its sampled outline that far from the corner; the camera's view rejects wrong corners.

    Returns
    -------
    CloudSearch
        Each candidate carries the scan's ``ring`` of its points when the scan has that field.
        Plates: every candidate of :func:`~thermomap.detect.cloud_planes.find_plates`. Trihedra: the one
        of :func:`~thermomap.detect.cloud_trihedron.segment_trihedron`, or the rivals it found ambiguous.

    Raises
    ------
    ValueError
        On a target of another type or invalid arguments.
    """
    if max_candidates < 1:
        raise ValueError(f"max_candidates must be >= 1, got {max_candidates}")
    if plate_points not in ("inliers", "inner"):
        raise ValueError(f"plate_points must be 'inliers' or 'inner', got {plate_points!r}")
    if isinstance(target, PlateTarget):
        search = find_plates(cloud, target.plate_size_m, rng=rng, max_range_m=max_range_m)
        rings = scan_rings(cloud)
        found = tuple(_plate_candidate(c, plate_points, rings) for c in search.candidates[:max_candidates])
        return CloudSearch(found, "" if found else f"no plate-sized surface ({search.summary()})")
    if isinstance(target, TrihedronTarget):
        try:
            seg = segment_trihedron(
                cloud, target.face_size_m, rng=rng, max_range_m=max_range_m, corner_tol_m=corner_tol_m
            )
        except AmbiguousTargetError as err:
            rivals = [c for c in err.candidates if isinstance(c, TrihedronSegment)]
            rings = scan_rings(cloud)
            return CloudSearch(tuple(_trihedron_candidate(c, rings) for c in rivals[:max_candidates]))
        if seg is None:
            return CloudSearch((), "no three orthogonal target faces meeting in a concave corner")
        return CloudSearch((_trihedron_candidate(seg, scan_rings(cloud)),))
    raise ValueError(f"acquisition needs a plate or trihedron target, got {type(target).__name__}")


@dataclass(frozen=True)
class MatchTolerance:
    """How far one scan's target may differ from another's and still be the same, unmoved, target.

    Attributes
    ----------
    angle_deg
        Largest angle between corresponding planes, degrees. Per-scan plane fits on a few hundred
        VLP-16 points scatter by ~0.5°.
    offset_m
        Largest distance of one scan's plane centroids from the other's planes, metres.
    shift_m
        Largest shift of the centre (plate centroid, trihedron corner), metres: a target sliding in its
        own plane keeps its plane but moves its centroid.
    """

    angle_deg: float = 2.0
    offset_m: float = 0.015
    shift_m: float = 0.04

    def __post_init__(self) -> None:
        for name in ("angle_deg", "offset_m", "shift_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class CandidateMatch:
    """How two candidates compare.

    Attributes
    ----------
    permutation
        ``permutation[j]`` is the plane of the second candidate matching plane ``j`` of the first.
    angle_deg, offset_m, shift_m
        The largest plane angle, centroid-to-plane offset and centre shift (see :class:`MatchTolerance`).
    """

    permutation: tuple[int, ...]
    angle_deg: float
    offset_m: float
    shift_m: float

    def within(self, tol: MatchTolerance) -> bool:
        return (
            self.angle_deg <= tol.angle_deg and self.offset_m <= tol.offset_m and self.shift_m <= tol.shift_m
        )

    def cost(self, tol: MatchTolerance) -> float:
        """Sum of the three measures in units of their tolerances."""
        return self.angle_deg / tol.angle_deg + self.offset_m / tol.offset_m + self.shift_m / tol.shift_m


def match_candidates(a: CloudCandidate, b: CloudCandidate) -> CandidateMatch | None:
    """Compare two candidates plane by plane (``None`` for different kinds or plane counts).

    Trihedron faces are paired by the permutation whose normals agree best, so a face order that flips
    between scans (the segmentation's "uncertain face order") does not matter.
    """
    if a.kind != b.kind or len(a.planes) != len(b.planes):
        return None
    Na = np.stack([p.normal for p in a.planes])
    Nb = np.stack([p.normal for p in b.planes])
    cos = Na @ Nb.T
    perms = list(itertools.permutations(range(len(b.planes))))
    best = max(perms, key=lambda perm: float(sum(cos[j, perm[j]] for j in range(len(perm)))))
    angle = max(
        math.degrees(math.acos(min(1.0, max(-1.0, float(cos[j, best[j]]))))) for j in range(len(best))
    )
    ca, cb = a.centroids_m, b.centroids_m
    offsets = [abs(float(a.planes[j].normal @ cb[best[j]] - a.planes[j].distance)) for j in range(len(best))]
    offsets += [
        abs(float(b.planes[best[j]].normal @ ca[j] - b.planes[best[j]].distance)) for j in range(len(best))
    ]
    shift = float(np.linalg.norm(a.centre_m - b.centre_m))
    return CandidateMatch(tuple(int(k) for k in best), angle, max(offsets), shift)


def permute(candidate: CloudCandidate, permutation: Sequence[int]) -> CloudCandidate:
    """The candidate with its planes reordered: plane ``j`` of the result is plane ``permutation[j]``."""
    order = [int(k) for k in permutation]
    return CloudCandidate(
        candidate.kind,
        tuple(candidate.planes[k] for k in order),
        tuple(candidate.points[k] for k in order),
        tuple(candidate.indices[k] for k in order),
        candidate.centre_m,
        candidate.score,
        candidate.notes,
        None if candidate.rings is None else tuple(candidate.rings[k] for k in order),
    )
