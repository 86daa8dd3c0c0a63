"""Both sides of a calibration pair put together: the face correspondence and the LiDAR points per plane.

Shared by the two ways of making pairs (:mod:`~thermomap.acquisition.static_poses` for a recording,
:mod:`~thermomap.acquisition.snapshots` for a folder of pairs): plane ``j`` of a pair is the camera's plane
``j`` (plate; trihedron faces 0, 1, 2) with the LiDAR points of the plane matched to it, each point with the
number of its scan and, when every scan has that field, its ``ring``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from thermomap.acquisition.candidates import CloudCandidate
from thermomap.acquisition.pattern import PatternView
from thermomap.detect.cloud_planes import AmbiguousTargetError
from thermomap.detect.faces import match_faces
from thermomap.geometry import Transform

__all__ = ["MIN_PLANE_POINTS", "PlanePoints", "face_correspondence", "plane_points"]

FloatArray = npt.NDArray[np.float64]

MIN_PLANE_POINTS = 10
"""A pair needs at least this many LiDAR points on each plane."""


class PlanePoints(NamedTuple):
    """The LiDAR side of a pair, per camera plane ``j``.

    Attributes
    ----------
    points_lidar
        The (K, 3) points of every scan on the matched LiDAR plane, metres, scan after scan.
    point_scan
        The (K,) cloud index each point came from.
    point_ring
        The (K,) ``ring`` of each point; None unless every candidate has its scan's rings.
    """

    points_lidar: tuple[FloatArray, ...]
    point_scan: tuple[npt.NDArray[np.int64], ...]
    point_ring: tuple[npt.NDArray[np.uint16], ...] | None


def face_correspondence(
    view: PatternView, candidate: CloudCandidate, T_guess: Transform | None
) -> tuple[tuple[int, ...], float] | str:
    """The LiDAR plane for each camera plane, and the margin in degrees; or why it is ambiguous.

    Parameters
    ----------
    view
        The camera's view of the target.
    candidate
        The LiDAR's.
    T_guess
        Rough ``T_cam_lidar`` for a trihedron (None: the nominal mounting of :mod:`thermomap.detect.faces`).

    Returns
    -------
    tuple of (tuple of int, float), or str
        ``permutation[j]``, the candidate's plane matched to camera plane ``j``, and the margin of the
        correspondence, degrees (``(0,)`` and inf for a plate); or the reason, ``"face correspondence …"``.
    """
    if len(candidate.planes) == 1:
        return (0,), math.inf
    try:
        found = match_faces(view.planes_cam, candidate.planes, T_guess)
    except AmbiguousTargetError as err:
        return f"face correspondence ambiguous: {err}"
    except ValueError as err:
        return f"face correspondence failed: {err}"
    return tuple(found.permutation), math.degrees(found.margin_rad)


def plane_points(
    candidates: Sequence[CloudCandidate], cloud_indices: Sequence[int], permutation: Sequence[int]
) -> PlanePoints:
    """The points of the candidates' planes ``permutation[j]``, concatenated scan after scan.

    Parameters
    ----------
    candidates
        The target in each scan of the pair, planes in one order.
    cloud_indices
        The cloud index of each candidate's scan.
    permutation
        ``permutation[j]``: the candidates' plane matched to camera plane ``j``.

    Returns
    -------
    PlanePoints
        Per camera plane, the points, their scans and their rings.
    """
    points = tuple(np.vstack([candidate.points[j] for candidate in candidates]) for j in permutation)
    point_scan = tuple(
        np.concatenate(
            [
                np.full(candidate.points[j].shape[0], cloud_index, np.int64)
                for candidate, cloud_index in zip(candidates, cloud_indices, strict=True)
            ]
        )
        for j in permutation
    )
    return PlanePoints(points, point_scan, _plane_rings(candidates, permutation))


def _plane_rings(
    candidates: Sequence[CloudCandidate], permutation: Sequence[int]
) -> tuple[npt.NDArray[np.uint16], ...] | None:
    """Per plane ``permutation[j]``, the rings of the candidates' points concatenated like their points; None
    unless every candidate has them."""
    rings = [candidate.rings for candidate in candidates]
    if any(r is None for r in rings):
        return None
    return tuple(np.concatenate([r[j] for r in rings if r is not None]) for j in permutation)
