"""Which trihedron face seen by the camera is which face seen by the LiDAR, without the extrinsic.

Rule (contract)
---------------
Both sides label the faces by the same geometric rule (:mod:`thermomap.detect.cloud_trihedron` and
:func:`thermomap.detect.trihedron_grids.trihedron_pose`): face 0 is the most "upward" face, faces 1 and 2
follow so that the three sensor-facing normals ``m0, m1, m2`` form a right-handed frame
(``(m1 × m2) · m0 > 0``). Handedness is seen the same way by both sensors, whatever their mounting, so
of the six ways to pair the faces only the three cyclic shifts that keep it can be right (the other
three would need a mirror). "Upward" is where the two sensors may disagree (each uses its own "up"),
and it is the only thing the image cannot settle on its own, since the trihedron looks the same after
a 120° turn about its diagonal.

:func:`match_faces` therefore decides among the three cyclic shifts with a rotation prior: for each
shift the rotation ``R`` taking the LiDAR normals onto the camera normals is fitted (exact up to noise
for every shift, the faces being orthogonal), and the shift whose ``R`` is closest to the prior wins.
The prior is ``T_guess`` when given, else the nominal mounting (the camera looks along the LiDAR's
``x``, its ``y`` is the LiDAR's ``−z``): ``R_cam_lidar = [[0, −1, 0], [0, 0, −1], [1, 0, 0]]``.
The three candidate rotations are 120° apart (about the trihedron's diagonal), so a prior within a few
tens of degrees of the truth is enough; the margin is the angle between the second-best candidate and
the prior minus that of the best.

Failure modes
-------------
- The prior is more than ~60° off (a camera mounted upside down or sideways, and no ``T_guess``): the
  wrong shift wins, with a margin that can look large. Give ``T_guess``.
- The prior is ~60° off, halfway between two shifts: the margin is small and the match is refused
  (:class:`~thermomap.detect.cloud_planes.AmbiguousTargetError`).
- Planes that are not three nearly orthogonal planes: ``ValueError``.

The LiDAR planes may come in any order: of the six pairings, handedness keeps the three whose normal
triples turn the same way as the camera's.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from thermomap.detect.cloud_planes import AmbiguousTargetError
from thermomap.geometry import Plane, Transform, nearest_rotation, rotation_angle

__all__ = ["R_CAM_LIDAR_NOMINAL", "FaceMatch", "match_faces"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

R_CAM_LIDAR_NOMINAL: FloatArray = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""Nominal mounting: camera optical axis along the LiDAR's ``x``, camera ``y`` along the LiDAR's ``−z``."""

# Faces of a trihedron are orthogonal; farther than this from it the pair is not one trihedron.
_MAX_ORTHOGONALITY_ERROR_RAD = math.radians(15.0)


class FaceMatch(NamedTuple):
    """The face correspondence.

    Attributes
    ----------
    permutation
        ``permutation[k]`` is the index of the LiDAR plane matched to camera face ``k``.
    margin_rad
        Angle from the prior of the second-best candidate rotation minus that of the best, radians.
    """

    permutation: tuple[int, int, int]
    margin_rad: float


def _normals(planes: Sequence[Plane], name: str) -> FloatArray:
    if len(planes) != 3 or not all(isinstance(p, Plane) for p in planes):
        raise ValueError(f"{name} must be three Plane objects, got {len(planes)} items")
    N = np.stack([p.normal for p in planes])
    gram = np.abs(N @ N.T - np.eye(3))
    worst = float(np.arcsin(np.clip(gram.max(), 0.0, 1.0)))
    if worst > _MAX_ORTHOGONALITY_ERROR_RAD:
        raise ValueError(
            f"{name} are not three orthogonal planes: two normals are {math.degrees(worst):.1f}° from 90°"
        )
    return N


def match_faces(
    camera_planes: Sequence[Plane],
    lidar_planes: Sequence[Plane],
    T_guess: Transform | None = None,
    *,
    min_margin_rad: float = math.radians(20.0),
) -> FaceMatch:
    """Match the camera's three trihedron planes to the LiDAR's (see the module docstring for the rule).

    Parameters
    ----------
    camera_planes
        The faces 0, 1, 2 in the camera frame (e.g. ``TargetPose.planes_cam``), Hesse form.
    lidar_planes
        The three faces in the LiDAR frame (e.g. ``TrihedronSegment.planes``), Hesse form, any order.
    T_guess
        A rough ``T_cam_lidar``; only its rotation is used. Default: the nominal mounting.
    min_margin_rad
        Smallest accepted margin, radians.

    Returns
    -------
    FaceMatch
        The permutation and its margin.

    Raises
    ------
    ValueError
        When either side is not three nearly orthogonal planes.
    AmbiguousTargetError
        When the margin is below ``min_margin_rad``.
    """
    Nc = _normals(camera_planes, "camera_planes")
    Nl = _normals(lidar_planes, "lidar_planes")
    prior = R_CAM_LIDAR_NOMINAL if T_guess is None else T_guess.R
    hand_c = np.sign(np.linalg.det(Nc))
    scored: list[tuple[float, tuple[int, int, int]]] = []
    for perm in itertools.permutations(range(3)):
        P = Nl[list(perm)]
        if np.sign(np.linalg.det(P)) != hand_c:  # a mirror would be needed
            continue
        R = nearest_rotation(Nc.T @ P)  # minimises Σ |n_c,k − R n_l,perm[k]|²
        scored.append((float(rotation_angle(R, prior)), (perm[0], perm[1], perm[2])))
    scored.sort()
    best_angle, best = scored[0]
    margin = scored[1][0] - best_angle
    logger.debug(
        "match_faces: %s at %.1f° from the prior, margin %.1f°",
        best,
        math.degrees(best_angle),
        math.degrees(margin),
    )
    if margin < min_margin_rad:
        raise AmbiguousTargetError(
            f"face match ambiguous: the two best correspondences are {math.degrees(best_angle):.1f}° and "
            f"{math.degrees(scored[1][0]):.1f}° from the rotation prior (margin {math.degrees(margin):.1f}° < "
            f"{math.degrees(min_margin_rad):.1f}°); give a better T_guess",
            tuple(p for _, p in scored[:2]),
        )
    return FaceMatch(best, margin)
