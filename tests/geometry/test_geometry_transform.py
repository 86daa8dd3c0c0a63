"""Rigid transforms: composition, inverse, SE(3) exp/log, interpolation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from thermomap.geometry.so3 import hat, so3_exp
from thermomap.geometry.transform import Transform, so3_left_jacobian, so3_left_jacobian_inverse

RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def random_transform(rng: np.random.Generator, max_angle: float = 3.0) -> Transform:
    axis = rng.normal(size=3)
    phi = axis / np.linalg.norm(axis) * rng.uniform(0.0, max_angle)
    return Transform(so3_exp(phi), rng.normal(scale=2.0, size=3))


def twist_matrix(xi: np.ndarray) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3] = hat(xi[3:])
    M[:3, 3] = xi[:3]
    return M


def test_composition_applies_right_to_left(rng: np.random.Generator) -> None:
    A, B = random_transform(rng), random_transform(rng)
    points = rng.normal(size=(20, 3))
    np.testing.assert_allclose((A @ B).apply(points), A.apply(B.apply(points)), atol=1e-12)
    np.testing.assert_allclose((A @ B).matrix, A.matrix @ B.matrix, atol=1e-12)


def test_inverse_and_identity(rng: np.random.Generator) -> None:
    A = random_transform(rng)
    points = rng.normal(size=(20, 3))
    assert (A @ A.inverse()).isclose(Transform.identity(), 1e-14, 1e-14)
    assert (A.inverse() @ A).isclose(Transform.identity(), 1e-14, 1e-14)
    np.testing.assert_allclose(A.inverse().apply(A.apply(points)), points, atol=1e-12)
    np.testing.assert_allclose(A.inverse().matrix, np.linalg.inv(A.matrix), atol=1e-12)
    np.testing.assert_array_equal(Transform.identity().apply(points), points)


def test_apply_shapes_and_directions(rng: np.random.Generator) -> None:
    T = random_transform(rng)
    p = rng.normal(size=3)
    assert T.apply(p).shape == (3,)
    np.testing.assert_allclose(T.apply(p), T.R @ p + T.t)
    np.testing.assert_allclose(T.apply_direction(p), T.R @ p)
    np.testing.assert_allclose(T.apply(p[None])[0], T.apply(p))
    with pytest.raises(ValueError, match=r"\(N, 3\) or \(3,\), got \(4,\)"):
        T.apply(np.zeros(4))
    with pytest.raises(ValueError, match="directions"):
        T.apply_direction(np.zeros((5, 2)))


def test_matrix_round_trip_and_validation(rng: np.random.Generator) -> None:
    T = random_transform(rng)
    back = Transform.from_matrix(T.matrix)
    np.testing.assert_array_equal(back.R, T.R)
    np.testing.assert_array_equal(back.t, T.t)
    M = T.matrix
    M[3, 0] = 0.5
    with pytest.raises(ValueError, match="bottom row"):
        Transform.from_matrix(M)
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        Transform.from_matrix(np.eye(3))
    with pytest.raises(ValueError, match="reflection"):
        Transform(-np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"t must have shape \(3,\)"):
        Transform(np.eye(3), np.zeros(2))


def test_transform_is_immutable(rng: np.random.Generator) -> None:
    R = so3_exp([0.1, 0.2, 0.3])
    T = Transform(R, np.zeros(3))
    R[0, 0] = 5.0  # the caller's array is copied
    assert T.R[0, 0] != 5.0
    with pytest.raises(ValueError, match="read-only"):
        T.t[0] = 1.0
    with pytest.raises(AttributeError):
        T.t = np.ones(3)  # type: ignore[misc]


def test_exp_matches_the_matrix_exponential(rng: np.random.Generator) -> None:
    for _ in range(50):
        xi = np.concatenate([rng.normal(size=3), rng.normal(size=3)])
        np.testing.assert_allclose(Transform.exp(xi).matrix, expm(twist_matrix(xi)), atol=1e-11)
    # The translation is J(phi) rho, not rho: a quarter turn about z with rho along x.
    T = Transform.exp([1.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(T.t, [2 / np.pi, 2 / np.pi, 0.0], atol=1e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-6, 1e-3, 0.2499, 0.25, 0.2501, 1.0, 3.0, np.pi - 1e-6])
def test_exp_log_round_trip(angle: float, rng: np.random.Generator) -> None:
    for _ in range(10):
        axis = rng.normal(size=3)
        xi = np.concatenate([rng.normal(size=3), angle * axis / np.linalg.norm(axis)])
        T = Transform.exp(xi)
        np.testing.assert_allclose(T.log(), xi, atol=1e-12)
        assert Transform.exp(T.log()).isclose(T, 1e-13, 1e-12)


def test_left_jacobian_and_its_inverse(rng: np.random.Generator) -> None:
    for angle in (0.0, 1e-8, 0.1, 0.2499, 0.2501, 1.0, 2.5, np.pi - 1e-4):
        axis = rng.normal(size=3)
        phi = angle * axis / np.linalg.norm(axis)
        J = so3_left_jacobian(phi)
        np.testing.assert_allclose(J @ so3_left_jacobian_inverse(phi), np.eye(3), atol=1e-12)
        # J = sum_k [phi]x^k / (k + 1)!, the closed form of the series.
        W = hat(phi)
        series = sum(np.linalg.matrix_power(W, k) / math.factorial(k + 1) for k in range(30))
        np.testing.assert_allclose(J, series, atol=1e-14)


def test_interpolation_endpoints_and_midpoint(rng: np.random.Generator) -> None:
    A, B = random_transform(rng, 1.5), random_transform(rng, 1.5)
    assert A.interpolate(B, 0.0).isclose(A, 1e-12, 1e-12)
    assert A.interpolate(B, 1.0).isclose(B, 1e-12, 1e-12)
    mid = A.interpolate(B, 0.5)
    first, second = A.inverse() @ mid, mid.inverse() @ B
    assert first.isclose(second, 1e-12, 1e-12)  # two equal steps along the geodesic
    assert mid.rotation_angle_to(A) == pytest.approx(0.5 * A.rotation_angle_to(B), abs=1e-12)
    # Pure translations interpolate linearly.
    C, D = Transform(np.eye(3), np.array([0.0, 0.0, 0.0])), Transform(np.eye(3), np.array([2.0, -4.0, 6.0]))
    np.testing.assert_allclose(C.interpolate(D, 0.25).t, [0.5, -1.0, 1.5], atol=1e-15)
    with pytest.raises(ValueError, match="alpha"):
        A.interpolate(B, float("nan"))


def test_distances_between_transforms() -> None:
    A = Transform(np.eye(3), np.array([1.0, 2.0, 3.0]))
    B = Transform(so3_exp([0.0, 0.3, 0.0]), np.array([1.0, 2.0, 7.0]))
    assert A.rotation_angle_to(B) == pytest.approx(0.3, abs=1e-15)
    assert A.translation_distance_to(B) == pytest.approx(4.0)
    assert not A.isclose(B)
    assert "Transform(t=" in repr(A)


def test_from_matrix_rejects_a_scaled_rotation_block() -> None:
    M = np.eye(4)
    M[:3, :3] *= 1.001
    with pytest.raises(ValueError, match="not orthonormal"):
        Transform.from_matrix(M)
