"""Face correspondence between camera and LiDAR trihedron planes, on synthetic rigs with exact truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thermomap.detect.cloud_planes import AmbiguousTargetError
from thermomap.detect.faces import R_CAM_LIDAR_NOMINAL, match_faces
from thermomap.geometry import Plane, Transform, so3_exp

FACE_PLANES = [
    (np.array([0.0, 0.0, 1.0]), 0.0),
    (np.array([1.0, 0.0, 0.0]), 0.0),
    (np.array([0.0, 1.0, 0.0]), 0.0),
]


def _labelled(planes: list[Plane], up: np.ndarray) -> list[Plane]:
    """The documented order: face 0 the most upward sensor-facing normal, then right-handed."""
    m = [-p.normal for p in planes]
    first = int(np.argmax([float(v @ up) for v in m]))
    rest = [i for i in range(3) if i != first]
    if float(np.cross(m[rest[0]], m[rest[1]]) @ m[first]) < 0:
        rest.reverse()
    return [planes[first], planes[rest[0]], planes[rest[1]]]


def _rig(rng: np.random.Generator, mount_deg: float) -> tuple[Transform, list[Plane], list[Plane]]:
    """A true T_cam_lidar near the nominal mounting and one trihedron pose, planes labelled per sensor."""
    T_cam_lidar = Transform(
        so3_exp(rng.normal(0.0, math.radians(mount_deg), 3)) @ R_CAM_LIDAR_NOMINAL, rng.normal(0, 0.05, 3)
    )
    # trihedron 1.5-3.5 m ahead of the LiDAR, its diagonal pointing back at it, any spin about it
    ahead = np.array([rng.uniform(1.5, 3.5), rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5)])
    towards = -ahead / np.linalg.norm(ahead)
    diagonal = np.ones(3) / math.sqrt(3.0)
    axis = np.cross(diagonal, towards)
    R = so3_exp(towards * rng.uniform(-math.pi, math.pi)) @ so3_exp(
        axis / np.linalg.norm(axis) * math.acos(float(diagonal @ towards))
    )
    T_lidar_target = Transform(R, ahead)
    lidar = [Plane(*p).transformed(T_lidar_target) for p in FACE_PLANES]
    camera = [p.transformed(T_cam_lidar) for p in lidar]
    return (
        T_cam_lidar,
        _labelled(lidar, np.array([0.0, 0.0, 1.0])),
        _labelled(camera, np.array([0.0, -1.0, 0.0])),
    )


def _check(
    perm: tuple[int, int, int], T_cam_lidar: Transform, camera: list[Plane], lidar: list[Plane]
) -> None:
    for k in range(3):
        assert lidar[perm[k]].transformed(T_cam_lidar).angle_to(camera[k]) < 1e-9


def test_matches_with_the_nominal_prior() -> None:
    rng = np.random.default_rng(41)
    for _ in range(100):
        T, lidar, camera = _rig(rng, 5.0)
        # each side's order is its own; shuffle the LiDAR list on top of that
        order = rng.permutation(3)
        shuffled = [lidar[i] for i in order]
        perm, margin = match_faces(camera, shuffled)
        _check(perm, T, camera, shuffled)
        assert margin > math.radians(60.0)


def test_rough_mounting_needs_the_guess() -> None:
    """A camera mounted 100° off the nominal: the nominal prior fails, T_guess (20° off) fixes it."""
    rng = np.random.default_rng(42)
    wrong = 0
    for _ in range(50):
        T, lidar, camera = _rig(rng, 0.0)
        T = Transform(so3_exp(np.array([0.0, 0.0, math.radians(100.0)])) @ T.R, T.t)
        camera = _labelled([p.transformed(T) for p in lidar], np.array([0.0, -1.0, 0.0]))
        try:
            perm, _ = match_faces(camera, lidar)
            wrong += any(lidar[perm[k]].transformed(T).angle_to(camera[k]) > 1e-6 for k in range(3))
        except AmbiguousTargetError:
            wrong += 1
        guess = Transform(so3_exp(rng.normal(0.0, 1.0, 3) * math.radians(20.0) / math.sqrt(3)) @ T.R, T.t)
        perm, _ = match_faces(camera, lidar, guess)
        _check(perm, T, camera, lidar)
    assert wrong > 0  # the failure mode the docstring names is real


def test_prior_halfway_between_candidates_is_ambiguous() -> None:
    rng = np.random.default_rng(43)
    T, lidar, camera = _rig(rng, 0.0)
    # the candidates differ by 120° turns about the trihedron's diagonal (in the camera frame)
    diagonal = -np.sum([p.normal for p in camera], axis=0)
    diagonal /= np.linalg.norm(diagonal)
    halfway = Transform(so3_exp(diagonal * math.radians(60.0)) @ T.R, T.t)
    with pytest.raises(AmbiguousTargetError, match="ambiguous"):
        match_faces(camera, lidar, halfway)
    perm, margin = match_faces(camera, lidar, halfway, min_margin_rad=0.0)
    assert margin < math.radians(1.0)
    assert len(set(perm)) == 3


def test_bad_planes() -> None:
    rng = np.random.default_rng(44)
    _, lidar, camera = _rig(rng, 3.0)
    with pytest.raises(ValueError, match="three Plane"):
        match_faces(camera[:2], lidar)
    tilted = [lidar[0], lidar[1], Plane(lidar[2].normal + 0.5 * lidar[1].normal, lidar[2].distance)]
    with pytest.raises(ValueError, match="orthogonal"):
        match_faces(camera, tilted)
