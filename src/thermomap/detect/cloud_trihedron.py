"""Find a calibration trihedron (three orthogonal square faces, concave corner) in a whole LiDAR scan.

Faces are found like plates (:mod:`thermomap.detect.cloud_planes`): ring pieces, cut at range jumps and
at the folds between faces, grown into planar patches, each kept when it fits inside a
``face_size_m`` square and its plane does not continue beyond it. Three faces form the trihedron when

- each pair of normals is within ``orthogonality_tol_rad`` of 90°;
- the corner (the intersection of the three planes) lies within ``corner_tol_m`` of each face's
  outline: the faces meet;
- the corner is concave and faces the sensor: each face's points lie on the sensor's side of the other
  two planes, by at least a quarter of the face size (a box's convex corner has them on the far side).

Face order (contract, the camera side must apply the same rule): with ``m`` the unit normals pointing
out of the concave side (towards the sensor), face 0 is the face whose ``m`` has the largest component
along ``up`` (default: the LiDAR's ``+z``); faces 1 and 2 are the other two ordered so that
``(m1 × m2) · m0 > 0``. The trihedron frame of ``thermomap.targets`` then has ``X = m1``, ``Y = m2``,
``Z = m0`` (face 0 spans X, Y; face 1 spans Y, Z; face 2 spans Z, X). The order is uncertain when the
two most upward faces have nearly the same ``m · up``: the result says so (``order_margin``,
``ambiguities``). Handedness makes the order of faces 1 and 2 robust; only the choice of face 0 can be
ambiguous.

Score (contract): ``score = (q0 q1 q2)^(1/3) · (1 + o) / 2`` with, per face,
``q = min(1, coverage) · planarity · ring_support`` (as for plates) and
``o = 1 − (worst pairwise deviation from 90°) / orthogonality_tol_rad``.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from thermomap.detect.cloud_outline import depth_inside
from thermomap.detect.cloud_patches import PatchOptions
from thermomap.detect.cloud_planes import AmbiguousTargetError, check_size
from thermomap.detect.cloud_rectangles import (
    RectangleCriteria,
    Rejection,
    check_criteria,
    rectangle_candidates,
)
from thermomap.detect.cloud_scan import ScanLineOptions, ScanLines
from thermomap.detect.cloud_surface import Surface
from thermomap.geometry import Plane, nearest_rotation
from thermomap.geometry.checks import check_vector
from thermomap.types import PointCloud

__all__ = ["TrihedronSegment", "segment_trihedron"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

# Two candidate planes this close in angle, and this close to the trihedron, make a face doubtful.
_PARALLEL_RAD = float(np.deg2rad(5.0))


@dataclass(frozen=True, eq=False)
class TrihedronSegment:
    """The trihedron found in a scan, faces in the documented order.

    Attributes
    ----------
    planes
        The three face planes (least squares on each face's points), LiDAR frame; normals away from
        the sensor (``distance >= 0``), so ``-plane.normal`` points out of the concave side.
    face_points
        Per face, (K_i, 3) inner points: at least ``edge_margin_m`` inside the face's sampled outline
        (away from the folds and the outer edges), metres.
    face_indices
        Per face, (K_i,) indices of ``face_points`` in the input cloud.
    corner_m
        (3,) intersection of the three planes, metres.
    axes
        (3, 3) ``R_lidar_trihedron``: columns ``X, Y, Z`` of the trihedron frame in the LiDAR frame
        (the nearest rotation to ``[m1, m2, m0]``).
    orthogonality_error_rad
        Largest deviation from 90° between two face normals.
    fit_rms_m
        Per face, RMS distance of its points from its plane, metres.
    ring_counts
        Per face, number of rings crossing it.
    order_margin
        ``m0 · up`` minus the largest ``m · up`` of the other faces: how clearly face 0 is the most
        upward face (0 means a tie).
    score
        See the module docstring.
    ambiguities
        One line per doubt: an uncertain face order, or a face with a nearly parallel plane close by.
    """

    planes: tuple[Plane, Plane, Plane]
    face_points: tuple[FloatArray, FloatArray, FloatArray]
    face_indices: tuple[IntArray, IntArray, IntArray]
    corner_m: FloatArray
    axes: FloatArray
    orthogonality_error_rad: float
    fit_rms_m: tuple[float, float, float]
    ring_counts: tuple[int, int, int]
    order_margin: float
    score: float
    ambiguities: tuple[str, ...]

    @property
    def inward_normals(self) -> FloatArray:
        """(3, 3) rows ``m0, m1, m2``: unit face normals pointing out of the concave side."""
        return -np.stack([p.normal for p in self.planes])


@dataclass(frozen=True, eq=False)
class _Face:
    surface: Surface
    quality: float


@dataclass(frozen=True, eq=False)
class _Triple:
    faces: tuple[int, int, int]
    corner: FloatArray
    orthogonality_error_rad: float
    score: float


def segment_trihedron(
    cloud: PointCloud,
    face_size_m: float,
    *,
    rng: np.random.Generator,
    up: npt.ArrayLike = (0.0, 0.0, 1.0),
    max_range_m: float = 8.0,
    distance_threshold_m: float = 0.03,
    edge_margin_m: float = 0.05,
    size_tolerance_m: float = 0.1,
    min_coverage: float = 0.2,
    min_rings: int = 2,
    min_points: int = 20,
    orthogonality_tol_rad: float = float(np.deg2rad(5.0)),
    corner_tol_m: float = 0.2,
    min_order_margin: float = 0.15,
    ambiguity_ratio: float = 0.8,
    scan_options: ScanLineOptions | None = None,
    patch_options: PatchOptions | None = None,
) -> TrihedronSegment | None:
    """Find the trihedron in a whole scan.

    Parameters
    ----------
    cloud
        One scan in the LiDAR frame (sensor at the origin), metres, preferably with its ``ring`` field.
    face_size_m
        Side of each square face, metres.
    rng
        Random generator for RANSAC; the same seed gives the same result.
    up
        (3,) the direction, in the cloud's frame, that decides face 0 (see the module docstring).
    max_range_m, distance_threshold_m, edge_margin_m, size_tolerance_m
        As for :func:`~thermomap.detect.cloud_planes.segment_plate`.
    min_coverage, min_rings, min_points
        Per face: least sampled area (fraction of the face), fewest rings, fewest points. A face seen
        obliquely from a few metres is crossed by few rings, hence the lower defaults than for a plate.
    orthogonality_tol_rad
        Largest accepted deviation from 90° between two faces.
    corner_tol_m
        Largest accepted distance between the corner and each face's sampled outline, metres (the rings
        rarely pass right through the corner).
    min_order_margin
        Below this ``order_margin`` the face order is reported as uncertain in ``ambiguities``.
    ambiguity_ratio
        A second trihedron (sharing no face with the best) scoring at least this fraction of the best
        makes the result ambiguous.
    scan_options, patch_options
        Low-level thresholds; by default derived from the arguments above.

    Returns
    -------
    The best trihedron, or None when no three faces of the scan form one.

    Raises
    ------
    AmbiguousTargetError
        When two distinct trihedra score alike; its ``candidates`` holds both.
    ValueError
        On invalid arguments.
    """
    (size,) = check_size(face_size_m, "face_size_m", 1)
    up_dir = check_vector(up, 3, "up")
    if not np.linalg.norm(up_dir) > 0.0:
        raise ValueError("up must be a non-zero vector")
    up_dir = up_dir / np.linalg.norm(up_dir)
    for name, value in (("orthogonality_tol_rad", orthogonality_tol_rad), ("corner_tol_m", corner_tol_m)):
        if not value > 0.0:
            raise ValueError(f"{name} must be > 0, got {value}")
    if not 0.0 < ambiguity_ratio <= 1.0:
        raise ValueError(f"ambiguity_ratio must be in (0, 1], got {ambiguity_ratio}")
    if not edge_margin_m >= 0.0:
        raise ValueError(f"edge_margin_m must be >= 0, got {edge_margin_m}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    criteria = check_criteria(
        RectangleCriteria(
            size_m=(size, size),
            threshold_m=distance_threshold_m,
            size_tolerance_m=size_tolerance_m,
            min_coverage=min_coverage,
            min_rings=min_rings,
            min_points=min_points,
        )
    )
    scan, _, results = rectangle_candidates(
        cloud,
        criteria,
        rng,
        max_range_m=max_range_m,
        min_seed_chord_m=0.4 * size,
        scan_options=scan_options,
        patch_options=patch_options,
    )
    faces: list[_Face] = []
    rejected = 0
    for result in results:
        if isinstance(result, Rejection):
            rejected += 1
            continue
        surface, _ = result
        planarity = 1.0 / (1.0 + (surface.rms_m / distance_threshold_m) ** 2)
        ring_support = surface.ring_count / (surface.ring_count + 2.0)
        faces.append(_Face(surface, min(1.0, surface.area_m2 / criteria.area_m2) * planarity * ring_support))

    triples = _triples(faces, size, orthogonality_tol_rad, corner_tol_m)
    logger.debug(
        "segment_trihedron: %d face candidates (%d patches rejected), %d trihedra",
        len(faces),
        rejected,
        len(triples),
    )
    if not triples:
        return None
    best = triples[0]
    found = _segment(scan, faces, best, up_dir, edge_margin_m, min_order_margin)
    rivals = [
        _segment(scan, faces, t, up_dir, edge_margin_m, min_order_margin)
        for t in triples[1:]
        if not set(t.faces) & set(best.faces) and t.score >= ambiguity_ratio * best.score
    ]
    if rivals:
        where = "; ".join(
            f"score {s.score:.2f}, corner ({s.corner_m[0]:.2f}, {s.corner_m[1]:.2f}, {s.corner_m[2]:.2f}) m"
            for s in (found, *rivals)
        )
        raise AmbiguousTargetError(f"{1 + len(rivals)} trihedra score alike: {where}", (found, *rivals))
    return found


def _triples(faces: list[_Face], size: float, tol_rad: float, corner_tol_m: float) -> list[_Triple]:
    """Every triple of faces forming a concave, sensor-facing corner, best score first."""
    if len(faces) < 3:
        return []
    normals = np.stack([f.surface.plane.normal for f in faces])
    cos_limit = np.sin(tol_rad)
    ortho = np.abs(normals @ normals.T) <= cos_limit
    out: list[_Triple] = []
    for i, j, k in itertools.combinations(range(len(faces)), 3):
        if not (ortho[i, j] and ortho[i, k] and ortho[j, k]):
            continue
        triple = (i, j, k)
        N = normals[list(triple)]
        d = np.array([faces[a].surface.plane.distance for a in triple])
        corner = np.linalg.solve(N, d)
        if not _concave(faces, triple, corner, 0.25 * size):
            continue
        if not all(_corner_gap(faces[a].surface, corner) <= corner_tol_m for a in triple):
            continue
        error = float(np.max(np.arcsin(np.clip(np.abs([N[0] @ N[1], N[0] @ N[2], N[1] @ N[2]]), 0.0, 1.0))))
        quality = float(np.prod([faces[a].quality for a in triple]) ** (1.0 / 3.0))
        out.append(_Triple(triple, corner, error, quality * (1.0 + (1.0 - error / tol_rad)) / 2.0))
    out.sort(key=lambda t: -t.score)
    return out


def _concave(faces: list[_Face], triple: tuple[int, int, int], corner: FloatArray, margin_m: float) -> bool:
    """Whether each face's points lie on the sensor's side of the other two planes (by ``margin_m``)."""
    for a in triple:
        centre = faces[a].surface.frame.origin
        for b in triple:
            # The plane normal points away from the sensor: the sensor's side is its negative side.
            if b != a and -(faces[b].surface.plane.normal @ (centre - corner)) < margin_m:
                return False
    return True


def _corner_gap(surface: Surface, corner: FloatArray) -> float:
    """In-plane distance of the corner outside the surface's outline (0 inside), metres."""
    depth = float(depth_inside(surface.frame.to_2d(corner[None, :]), surface.hull)[0])
    return max(0.0, -depth)


def _segment(
    scan: ScanLines,
    faces: list[_Face],
    triple: _Triple,
    up: FloatArray,
    edge_margin_m: float,
    min_order_margin: float,
) -> TrihedronSegment:
    surfaces = [faces[a].surface for a in triple.faces]
    inward = -np.stack([s.plane.normal for s in surfaces])
    height = inward @ up
    first = int(np.argmax(height))
    a, b = (k for k in range(3) if k != first)
    if np.cross(inward[a], inward[b]) @ inward[first] < 0.0:
        a, b = b, a
    order = (first, a, b)
    margin = float(height[first] - max(height[a], height[b]))
    notes: list[str] = []
    if margin < min_order_margin:
        notes.append(
            f"face order uncertain: the two most upward faces differ by only {margin:.3f} in m·up "
            f"(< {min_order_margin})"
        )
    notes += _parallel_neighbours(faces, triple, order)

    # A point on two faces (at a fold) belongs to the nearer plane.
    positions = [s.positions for s in surfaces]
    every = np.concatenate(positions)
    owner = np.repeat(np.arange(3), [p.size for p in positions])
    dist = np.abs(np.stack([s.plane.signed_distance(scan.points[every]) for s in surfaces]))
    nearest = np.argmin(dist, axis=0)
    keep = [surfaces[k].inner(edge_margin_m) & (nearest[owner == k] == k) for k in range(3)]
    points = tuple(scan.points[positions[k][keep[k]]] for k in order)
    indices = tuple(scan.index[positions[k][keep[k]]] for k in order)
    axes = nearest_rotation(np.stack((inward[a], inward[b], inward[first]), axis=1))
    return TrihedronSegment(
        planes=(surfaces[order[0]].plane, surfaces[order[1]].plane, surfaces[order[2]].plane),
        face_points=(points[0], points[1], points[2]),
        face_indices=(indices[0], indices[1], indices[2]),
        corner_m=triple.corner,
        axes=axes,
        orthogonality_error_rad=triple.orthogonality_error_rad,
        fit_rms_m=(surfaces[order[0]].rms_m, surfaces[order[1]].rms_m, surfaces[order[2]].rms_m),
        ring_counts=(
            surfaces[order[0]].ring_count,
            surfaces[order[1]].ring_count,
            surfaces[order[2]].ring_count,
        ),
        order_margin=margin,
        score=triple.score,
        ambiguities=tuple(notes),
    )


def _parallel_neighbours(faces: list[_Face], triple: _Triple, order: tuple[int, int, int]) -> list[str]:
    """Notes on candidate planes (not in the triple) nearly parallel to a face and close to the corner."""
    notes = []
    for position, k in enumerate(order):
        face = faces[triple.faces[k]].surface
        for other_id, other in enumerate(faces):
            if other_id in triple.faces:
                continue
            plane = other.surface.plane
            near = np.linalg.norm(other.surface.frame.origin - triple.corner) < 2.0 * face.radius_m + 0.5
            if near and face.plane.angle_to(plane, sign_agnostic=True) < _PARALLEL_RAD:
                offset = abs(float(face.plane.signed_distance(other.surface.frame.origin[None, :])[0]))
                notes.append(f"face {position} has a nearly parallel plane {offset:.2f} m from it")
    return notes
