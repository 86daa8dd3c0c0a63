"""SO(3) helpers: exp/log, projections, averaging, Euler angles and quaternions."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.geometry.so3 import (
    average_rotations,
    check_rotation,
    hat,
    nearest_rotation,
    quat_xyzw_from_rotation,
    rotation_angle,
    rotation_from_quat_xyzw,
    rotation_from_rpy,
    rpy_from_rotation,
    so3_exp,
    so3_log,
    vee,
)

RNG_SEED = 20240611  # seeds the rng fixture of tests/conftest.py


def random_unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    unit: np.ndarray = v / np.linalg.norm(v, axis=1, keepdims=True)
    return unit


def random_rotation_vectors(rng: np.random.Generator, n: int, max_angle: float = np.pi - 1e-3) -> np.ndarray:
    return random_unit(rng, n) * rng.uniform(0.0, max_angle, size=(n, 1))


def test_hat_is_the_cross_product_and_vee_inverts_it(rng: np.random.Generator) -> None:
    a, b = rng.normal(size=(2, 50, 3))
    W = hat(a)
    assert W.shape == (50, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", W, b), np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(W, -np.swapaxes(W, 1, 2))
    np.testing.assert_allclose(vee(W), a, atol=0)


def test_exp_gives_proper_rotations_and_log_inverts_it(rng: np.random.Generator) -> None:
    phi = random_rotation_vectors(rng, 500)
    R = so3_exp(phi)
    assert R.shape == (500, 3, 3)
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_allclose(so3_log(R), phi, atol=1e-13)
    # The axis is the fixed direction and the angle is |phi|.
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, phi), phi, atol=1e-13)


@pytest.mark.parametrize(
    "angle",
    [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.5 * np.pi, 0.75 * np.pi, np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9],
)
def test_exp_log_round_trip_near_singular_angles(angle: float, rng: np.random.Generator) -> None:
    axes = random_unit(rng, 20)
    phi = angle * axes
    R = so3_exp(phi)
    for Ri in R:
        check_rotation(Ri, atol=1e-14)
    back = so3_log(R)
    np.testing.assert_allclose(back, phi, atol=1e-14)
    np.testing.assert_allclose(so3_exp(back), R, atol=1e-14)


def test_exp_at_tiny_angles_is_the_first_order_expansion() -> None:
    phi = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(so3_exp(phi), np.eye(3) + hat(phi), atol=1e-17, rtol=0)
    np.testing.assert_allclose(so3_log(np.eye(3) + hat(phi)), phi, rtol=1e-7)


def test_log_at_exactly_pi_returns_a_valid_logarithm(rng: np.random.Generator) -> None:
    axes = random_unit(rng, 30)
    R = 2.0 * np.einsum("ni,nj->nij", axes, axes) - np.eye(3)  # rotations by pi
    phi = so3_log(R)
    np.testing.assert_allclose(np.linalg.norm(phi, axis=1), np.pi, atol=1e-14)
    np.testing.assert_allclose(np.abs(np.einsum("ni,ni->n", phi, axes)), np.pi, atol=1e-13)
    np.testing.assert_allclose(so3_exp(phi), R, atol=1e-14)


def test_log_of_a_mixed_batch_matches_single_calls(rng: np.random.Generator) -> None:
    phi = np.concatenate([random_rotation_vectors(rng, 5, 0.1), random_unit(rng, 5) * (np.pi - 1e-4)])
    R = so3_exp(phi).reshape(2, 5, 3, 3)
    batch = so3_log(R)
    assert batch.shape == (2, 5, 3)
    single = np.array([so3_log(Ri) for Ri in R.reshape(-1, 3, 3)]).reshape(2, 5, 3)
    np.testing.assert_array_equal(batch, single)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((3, 4)), [np.nan, 0.0, 0.0]])
def test_exp_rejects_bad_shapes_and_values(bad: object) -> None:
    with pytest.raises(ValueError, match="phi"):
        so3_exp(bad)  # type: ignore[arg-type]


def test_check_rotation_names_the_problem() -> None:
    R = so3_exp([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(check_rotation(R), R)
    with pytest.raises(ValueError, match=r"shape \(3, 3\), got \(3, 4\)"):
        check_rotation(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"T_cam_lidar.*not orthonormal"):
        check_rotation(1.01 * R, name="T_cam_lidar")
    with pytest.raises(ValueError, match="reflection"):
        check_rotation(-R)
    with pytest.raises(ValueError, match="finite"):
        check_rotation(np.full((3, 3), np.nan))
    check_rotation(R + 1e-8, atol=1e-6)


def test_nearest_rotation_projects_onto_so3(rng: np.random.Generator) -> None:
    R = so3_exp(random_rotation_vectors(rng, 100))
    np.testing.assert_allclose(nearest_rotation(R), R, atol=1e-14)
    noisy = R + 0.01 * rng.normal(size=R.shape)
    P = nearest_rotation(noisy)
    np.testing.assert_allclose(np.linalg.det(P), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(P, 1, 2) @ P, np.broadcast_to(np.eye(3), P.shape), atol=1e-12)
    # P is at least as close to the noisy matrix as the true rotation and as nearby rotations.
    dist = np.linalg.norm(P - noisy, axis=(1, 2))
    assert np.all(dist <= np.linalg.norm(R - noisy, axis=(1, 2)) + 1e-12)
    nearby = P @ so3_exp(1e-3 * random_unit(rng, 100))
    assert np.all(dist <= np.linalg.norm(nearby - noisy, axis=(1, 2)))


def test_nearest_rotation_of_a_reflection_is_a_proper_rotation() -> None:
    M = np.diag([1.0, 1.0, -1.0]) @ so3_exp([0.3, -0.2, 0.1])
    P = nearest_rotation(M)
    check_rotation(P, atol=1e-12)


def test_rotation_angle_is_the_geodesic_distance(rng: np.random.Generator) -> None:
    phi = random_rotation_vectors(rng, 50)
    R0 = so3_exp(random_rotation_vectors(rng, 50))
    angle = rotation_angle(R0, R0 @ so3_exp(phi))
    assert isinstance(angle, np.ndarray)
    np.testing.assert_allclose(angle, np.linalg.norm(phi, axis=1), atol=1e-12)
    assert rotation_angle(np.eye(3), so3_exp([0.0, 0.0, 0.25])) == pytest.approx(0.25, abs=1e-15)
    assert isinstance(rotation_angle(np.eye(3), np.eye(3)), float)


def naive_quaternion_mean(Rs: np.ndarray) -> np.ndarray:
    q = quat_xyzw_from_rotation(Rs).mean(axis=0)
    return rotation_from_quat_xyzw(q / np.linalg.norm(q))


def test_average_recovers_a_rotation_better_than_the_naive_normalised_mean(rng: np.random.Generator) -> None:
    # Near pi the sign of w flips between samples, which ruins the naive normalised quaternion mean.
    R_true = so3_exp(np.array([0.0, 0.6, 0.8]) * (np.pi - 0.02))
    errors_avg: list[float] = []
    errors_naive: list[float] = []
    for _ in range(10):
        samples = R_true @ so3_exp(0.05 * rng.normal(size=(200, 3)))
        errors_avg.append(float(rotation_angle(average_rotations(samples), R_true)))
        errors_naive.append(float(rotation_angle(naive_quaternion_mean(samples), R_true)))
    # Mean of 200 samples with 0.05 rad noise per axis: standard error ~0.05 * sqrt(3 / 200) = 6e-3 rad.
    assert max(errors_avg) < 0.015
    assert np.mean(errors_avg) < 0.5 * np.mean(errors_naive)


def test_average_is_the_geodesic_mean(rng: np.random.Generator) -> None:
    R0 = so3_exp([0.4, -1.0, 2.0])
    samples = R0 @ so3_exp(0.6 * rng.normal(size=(40, 3)))
    weights = rng.uniform(0.1, 2.0, size=40)
    R = average_rotations(samples, weights)
    check_rotation(R, atol=1e-12)
    # First-order optimality of sum_i w_i angle(R, R_i)^2: the weighted mean of the logs vanishes.
    gradient = np.einsum("n,ni->i", weights, so3_log(R.T @ samples))
    assert np.linalg.norm(gradient) < 1e-10
    # Large spread: the chordal start alone is not the geodesic mean.
    chordal = nearest_rotation(np.einsum("n,nij->ij", weights, samples))
    assert rotation_angle(chordal, R) > 1e-6


def test_average_ignores_zero_weights_and_is_exact_for_equal_samples(rng: np.random.Generator) -> None:
    R0 = so3_exp([1.0, 2.0, 0.5])
    np.testing.assert_allclose(average_rotations(np.stack([R0] * 5)), R0, atol=1e-14)
    samples = so3_exp(random_rotation_vectors(rng, 6, 0.3))
    weights = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        average_rotations(samples, weights), average_rotations(samples[:3]), atol=1e-12
    )


def test_average_rejects_bad_input() -> None:
    R = np.stack([np.eye(3)] * 3)
    with pytest.raises(ValueError, match="Rs"):
        average_rotations(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="at least one"):
        average_rotations(np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match=r"Rs\[1\]"):
        average_rotations(np.stack([np.eye(3), 2 * np.eye(3), np.eye(3)]))
    with pytest.raises(ValueError, match="weights"):
        average_rotations(R, [1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match=r"weights must have shape \(3,\)"):
        average_rotations(R, [1.0, 1.0])


def test_rpy_is_z_y_x_and_round_trips(rng: np.random.Generator) -> None:
    Rz = rotation_from_rpy(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(Rz @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    roll, pitch, yaw = 0.3, -0.4, 1.2
    Rx = so3_exp([roll, 0.0, 0.0])
    Ry = so3_exp([0.0, pitch, 0.0])
    Rzz = so3_exp([0.0, 0.0, yaw])
    np.testing.assert_allclose(rotation_from_rpy(roll, pitch, yaw), Rzz @ Ry @ Rx, atol=1e-15)

    rpy = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, 300),
            rng.uniform(-np.pi / 2, np.pi / 2, 300),
            rng.uniform(-np.pi, np.pi, 300),
        ]
    )
    R = rotation_from_rpy(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    assert R.shape == (300, 3, 3)
    np.testing.assert_allclose(rpy_from_rotation(R), rpy, atol=1e-9)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_rpy_at_gimbal_lock_still_reproduces_the_rotation(pitch: float) -> None:
    R = rotation_from_rpy(0.7, pitch, -0.4)
    rpy = rpy_from_rotation(R)
    assert rpy[0] == 0.0
    np.testing.assert_allclose(rotation_from_rpy(*rpy), R, atol=1e-12)


def test_quaternion_known_value_and_round_trip(rng: np.random.Generator) -> None:
    q = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    np.testing.assert_allclose(rotation_from_quat_xyzw(q), rotation_from_rpy(0.0, 0.0, np.pi / 2), atol=1e-15)
    # Include angles near pi so that every pivot of Shepperd's method is exercised.
    phi = np.concatenate([random_rotation_vectors(rng, 200), random_unit(rng, 50) * (np.pi - 1e-7)])
    R = so3_exp(phi)
    quats = quat_xyzw_from_rotation(R)
    assert np.all(quats[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-15)
    angle = np.linalg.norm(phi, axis=1, keepdims=True)
    expected = np.hstack([np.sin(angle / 2) * phi / angle, np.cos(angle / 2)])
    np.testing.assert_allclose(quats, expected, atol=1e-13)
    np.testing.assert_allclose(rotation_from_quat_xyzw(quats), R, atol=1e-14)
    np.testing.assert_allclose(rotation_from_quat_xyzw(-3.0 * quats), R, atol=1e-14)


def test_quaternion_rejects_zero_and_bad_shape() -> None:
    with pytest.raises(ValueError, match="zero"):
        rotation_from_quat_xyzw([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        rotation_from_quat_xyzw([0.0, 0.0, 1.0])
