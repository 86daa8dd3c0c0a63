"""Comparing target candidates between scans, and with the camera's view, on synthetic geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thermomap.acquisition.candidates import (
    CloudCandidate,
    MatchTolerance,
    match_candidates,
    permute,
    search_cloud,
)
from thermomap.acquisition.pattern import PatternView, view_agreement
from thermomap.detect.target_pose import TargetPose
from thermomap.geometry import Plane, Transform, so3_exp
from thermomap.targets import CheckerboardPattern, PlateTarget, TrihedronTarget
from thermomap.targets.patterns import CircleGridPattern
from thermomap.types import PointCloud

Array = np.ndarray


RNG_SEED = 5  # seeds the rng fixture of tests/conftest.py


def _square(T: Transform, size: float, rng: np.random.Generator, n: int = 300, noise: float = 0.01) -> Array:
    local = np.column_stack([rng.uniform(0, size, n), rng.uniform(0, size, n), rng.normal(0, noise, n)])
    return T.apply(local)


def _trihedron(T_lidar_tri: Transform, rng: np.random.Generator) -> CloudCandidate:
    target = TrihedronTarget(0.6, CircleGridPattern("circles_symmetric", (4, 4), 0.08, 0.04, (0.14, 0.14)))
    planes, points = [], []
    for face in range(3):
        T_face = T_lidar_tri @ Transform.from_matrix(target.face_transform(face))
        pts = _square(T_face, 0.6, rng)
        points.append(pts)
        planes.append(Plane.from_points(pts))
    return CloudCandidate(
        "trihedron", tuple(planes), tuple(points), tuple(np.arange(300) for _ in range(3)), T_lidar_tri.t, 0.9
    )


def _plate(T: Transform, rng: np.random.Generator) -> CloudCandidate:
    pts = _square(T, 0.6, rng)
    return CloudCandidate(
        "plate", (Plane.from_points(pts),), (pts,), (np.arange(pts.shape[0]),), pts.mean(axis=0), 0.5
    )


def _pose(rng: np.random.Generator) -> Transform:
    return Transform(so3_exp(rng.normal(0, 0.5, 3)), np.array([2.5, 0.3, 0.2]))


def test_the_same_target_rescanned_matches_and_a_moved_one_does_not(rng: np.random.Generator) -> None:
    T = _pose(rng)
    tol = MatchTolerance()
    a, b = _plate(T, rng), _plate(T, rng)
    same = match_candidates(a, b)
    assert same is not None and same.within(tol) and same.permutation == (0,)
    for step in (
        Transform(np.eye(3), np.array([0.03, 0.0, 0.0])),
        Transform(so3_exp([0.0, 0.08, 0.0]), np.zeros(3)),
    ):
        moved = match_candidates(a, _plate(step @ T, rng))
        assert moved is not None and not moved.within(tol)
    # A slide within its own plane keeps the plane but moves the centre.
    slide = T @ Transform(np.eye(3), np.array([0.08, 0.0, 0.0]))
    slid = match_candidates(a, _plate(slide, rng))
    assert slid is not None and slid.angle_deg < tol.angle_deg and slid.shift_m > tol.shift_m


def test_trihedron_faces_are_paired_whatever_their_order(rng: np.random.Generator) -> None:
    T = _pose(rng)
    a, b = _trihedron(T, rng), _trihedron(T, rng)
    for perm in [(0, 1, 2), (1, 2, 0), (2, 1, 0)]:
        shuffled = permute(b, perm)
        found = match_candidates(a, shuffled)
        assert found is not None and found.within(MatchTolerance())
        aligned = permute(shuffled, found.permutation)
        for pa, pb in zip(a.planes, aligned.planes, strict=True):
            assert pa.angle_to(pb, sign_agnostic=True) < math.radians(2)
    assert match_candidates(a, _plate(T, rng)) is None


def test_tolerances_are_checked() -> None:
    with pytest.raises(ValueError, match="angle_deg"):
        MatchTolerance(angle_deg=0.0)


def _view(T_cam_target: Transform, planes: tuple[Plane, ...], centres: Array) -> PatternView:
    pose = TargetPose(
        T_cam_target, 0.1, planes, (1e-4,) * len(planes), (1e-4,) * len(planes), np.eye(6), (0,), 4
    )
    return PatternView(
        pose,
        np.zeros((4, 2)),
        np.zeros((4, 3)),
        np.zeros(4, np.intp),
        (0, 0, 10, 10),
        T_cam_target.t,
        centres,
    )


def test_the_camera_agrees_with_the_target_and_not_with_a_look_alike(rng: np.random.Generator) -> None:
    # Camera 10 cm above the LiDAR, looking along its x axis.
    R_cam_lidar = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T_cam_lidar = Transform(R_cam_lidar, -R_cam_lidar @ np.array([0.0, 0.0, 0.1]))
    T_plate = _pose(rng)
    plate = _plate(T_plate, rng)
    cam_plane = plate.planes[0].transformed(T_cam_lidar)
    centre_cam = T_cam_lidar.apply(plate.centre_m[None, :])
    view = _view(T_cam_lidar @ T_plate, (cam_plane,), centre_cam)
    good = view_agreement(view, plate)
    assert good.within(0.5, 10.0) and good.distance_m < 0.11 and good.incidence_deg < 3.0
    # A table's side 2 m further away, seen edge-on: far in distance and in angle.
    table = _plate(Transform(so3_exp([0.0, 0.0, 1.2]), np.array([4.2, -2.8, -0.4])), rng)
    bad = view_agreement(view, table)
    assert not bad.within(0.5, 10.0)


def test_search_cloud_arguments(rng: np.random.Generator) -> None:
    cloud = PointCloud(rng.normal(size=(100, 3)))
    plate = PlateTarget((0.56, 0.7), CheckerboardPattern((7, 9), 0.06, (0.1, 0.08)))
    found = search_cloud(cloud, plate, rng=rng)
    assert not found.found and "no plate-sized surface" in found.reason
    with pytest.raises(ValueError, match="plate_points"):
        search_cloud(cloud, plate, rng=rng, plate_points="edges")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_candidates"):
        search_cloud(cloud, plate, rng=rng, max_candidates=0)
