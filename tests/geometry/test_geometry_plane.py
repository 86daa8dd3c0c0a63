"""Planes in Hesse normal form and their least-squares fit."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.geometry.plane import Plane
from thermomap.geometry.so3 import so3_exp
from thermomap.geometry.transform import Transform

RNG_SEED = 99  # seeds the rng fixture of tests/conftest.py


def points_on(plane: Plane, rng: np.random.Generator, n: int, half_size_m: float = 1.0) -> np.ndarray:
    """Uniform points in a square of the plane around its closest point to the origin."""
    helper = np.eye(3)[np.argmin(np.abs(plane.normal))]
    e1 = np.cross(plane.normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(plane.normal, e1)
    ab = rng.uniform(-half_size_m, half_size_m, size=(n, 2))
    points: np.ndarray = plane.point + ab[:, :1] * e1 + ab[:, 1:] * e2
    return points


def test_construction_normalises_and_orients_away_from_origin() -> None:
    plane = Plane(np.array([0.0, 0.0, -2.0]), -4.0)  # -2z = -4, i.e. z = 2
    np.testing.assert_allclose(plane.normal, [0.0, 0.0, 1.0])
    assert plane.distance == pytest.approx(2.0)
    np.testing.assert_allclose(plane.point, [0.0, 0.0, 2.0])
    through_origin = Plane(np.array([0.0, -1.0, 0.0]), -1e-15)
    np.testing.assert_array_equal(through_origin.normal, [0.0, -1.0, 0.0])
    assert through_origin.distance == 0.0
    with pytest.raises(ValueError, match="non-zero"):
        Plane(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match=r"normal must have shape \(3,\)"):
        Plane(np.ones(2), 1.0)
    with pytest.raises(ValueError, match="distance"):
        Plane(np.ones(3), float("inf"))


def test_from_points_recovers_a_known_plane(rng: np.random.Generator) -> None:
    normal = np.array([0.2, -0.5, 0.8])
    truth = Plane(normal, 3.0)
    sigma = 0.005
    pts = points_on(truth, rng, 2000) + sigma * rng.normal(size=(2000, 1)) * truth.normal
    fit = Plane.from_points(pts)
    assert fit.angle_to(truth) < 5 * sigma / np.sqrt(2000)  # ~ sigma / (extent * sqrt(N)) rad
    assert fit.distance == pytest.approx(truth.distance, abs=5 * sigma / np.sqrt(2000))
    assert fit.fit_rms(pts) == pytest.approx(sigma, rel=0.1)
    # Exact points give an exact plane.
    exact = Plane.from_points(points_on(truth, rng, 3))
    assert exact.angle_to(truth) < 1e-12
    assert exact.distance == pytest.approx(truth.distance, abs=1e-12)


def test_from_points_rejects_too_few_collinear_and_coincident_points() -> None:
    with pytest.raises(ValueError, match="at least 3"):
        Plane.from_points(np.zeros((2, 3)))
    line = np.outer(np.linspace(0.0, 1.0, 10), [1.0, 2.0, 3.0]) + np.array([0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="collinear"):
        Plane.from_points(line)
    with pytest.raises(ValueError, match="coincident"):
        Plane.from_points(np.ones((5, 3)))
    with pytest.raises(ValueError, match="finite"):
        Plane.from_points([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, np.nan, 0.0]])


def test_signed_distance_project_and_rms(rng: np.random.Generator) -> None:
    plane = Plane(np.array([0.0, 0.0, 1.0]), 1.0)
    pts = np.array([[0.0, 0.0, 3.0], [5.0, -2.0, 1.0], [1.0, 1.0, -1.0]])
    np.testing.assert_allclose(plane.signed_distance(pts), [2.0, 0.0, -2.0])
    np.testing.assert_allclose(plane.project(pts), [[0.0, 0.0, 1.0], [5.0, -2.0, 1.0], [1.0, 1.0, 1.0]])
    assert plane.fit_rms(pts) == pytest.approx(np.sqrt(8 / 3))
    tilted = Plane(rng.normal(size=3), 2.0)
    cloud = rng.normal(scale=3.0, size=(100, 3))
    projected = tilted.project(cloud)
    np.testing.assert_allclose(tilted.signed_distance(projected), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(cloud - projected, tilted.normal), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        plane.signed_distance(np.zeros((4, 2)))


def test_transformed_plane_contains_the_transformed_points(rng: np.random.Generator) -> None:
    plane_lidar = Plane(np.array([1.0, 0.2, -0.1]), 2.5)
    T_cam_lidar = Transform(so3_exp([1.2, -1.2, 1.2]), np.array([0.08, -0.06, 0.13]))
    pts_lidar = points_on(plane_lidar, rng, 50)
    plane_cam = plane_lidar.transformed(T_cam_lidar)
    np.testing.assert_allclose(plane_cam.signed_distance(T_cam_lidar.apply(pts_lidar)), 0.0, atol=1e-12)
    # Points off the plane keep their signed distance (up to the canonical sign).
    off = pts_lidar + 0.3 * plane_lidar.normal
    d_cam = plane_cam.signed_distance(T_cam_lidar.apply(off))
    np.testing.assert_allclose(np.abs(d_cam), 0.3, atol=1e-12)
    back = plane_cam.transformed(T_cam_lidar.inverse())
    np.testing.assert_allclose(back.normal, plane_lidar.normal, atol=1e-12)
    assert back.distance == pytest.approx(plane_lidar.distance, abs=1e-12)


def test_angle_between_planes() -> None:
    a = Plane(np.array([0.0, 0.0, 1.0]), 1.0)
    b = Plane(np.array([0.0, np.sin(0.2), -np.cos(0.2)]), 1.0)  # nearly opposite normal
    assert a.angle_to(b) == pytest.approx(np.pi - 0.2)
    assert a.angle_to(b, sign_agnostic=True) == pytest.approx(0.2)
    assert a.angle_to(a) == 0.0
    assert "Plane(normal=" in repr(a)
