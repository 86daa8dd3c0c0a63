"""calib.dataset_solve on synthetic pairs with a known extrinsic: solve, degeneracy, covariance, ROS snippet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from thermomap.calib.dataset_solve import (
    PosePlanes,
    StaticTransform,
    calibrate_pairs,
    covariance_rotvec_translation,
    errors_to,
)
from thermomap.calib.uncertainty import translation_covariance
from thermomap.errors import CalibrationError, DegenerateError
from thermomap.geometry import Plane, Transform, rotation_from_quat_xyzw, so3_exp

R_NOMINAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


RNG_SEED = 21  # seeds the rng fixture of tests/conftest.py


def _truth(rng: np.random.Generator) -> Transform:
    return Transform(so3_exp(rng.normal(0, 0.05, 3)) @ R_NOMINAL, rng.normal(0, 0.05, 3))


def _plate_pair(
    name: str, T_cam_lidar: Transform, normal_lidar: np.ndarray, centre: np.ndarray, rng: np.random.Generator
) -> PosePlanes:
    """A 0.6 m plate in the LiDAR frame: 400 noisy points (1 cm), its exact camera plane."""
    n = normal_lidar / np.linalg.norm(normal_lidar)
    basis = np.linalg.svd(n[None, :])[2][1:]
    uv = rng.uniform(-0.3, 0.3, (400, 2))
    points = centre + uv @ basis + rng.normal(0, 0.01, (400, 1)) * n
    plane_cam = Plane(n, float(n @ centre)).transformed(T_cam_lidar)
    return PosePlanes(name, plane_cam.normal[None, :], np.array([plane_cam.distance]), (points,))


def _pairs(T: Transform, rng: np.random.Generator, count: int = 8, spread: float = 0.6) -> list[PosePlanes]:
    out = []
    for k in range(count):
        centre = np.array([rng.uniform(2.0, 3.5), rng.uniform(-1.0, 1.0), rng.uniform(-0.3, 0.5)])
        normal = -centre / np.linalg.norm(centre) + spread * rng.normal(0, 0.4, 3)
        out.append(_plate_pair(f"pose_{k}", T, normal, centre, rng))
    return out


def test_recovers_the_extrinsic_with_honest_sigma(rng: np.random.Generator) -> None:
    T = _truth(rng)
    calibration = calibrate_pairs(_pairs(T, rng), with_leave_one_out=True)
    rotation_deg, translation_m = errors_to(calibration.T_cam_lidar, T)
    assert rotation_deg < 0.2 and translation_m < 0.005
    assert rotation_deg < 4 * float(np.linalg.norm(calibration.result.std_rotation_deg))
    assert set(calibration.per_pair_rms_m) == {f"pose_{k}" for k in range(8)}
    assert all(0.007 < v < 0.013 for v in calibration.per_pair_rms_m.values())  # the 1 cm noise
    assert calibration.loo is not None and calibration.loo.pair_ids == calibration.pair_ids
    text = "\n".join(calibration.summary_lines())
    assert "uncertainty (1 σ)" in text and "leave-one-out" in text and "mm" in text


def test_parallel_plates_are_refused_naming_the_weak_direction(rng: np.random.Generator) -> None:
    T = _truth(rng)
    pairs = [
        _plate_pair(f"p{k}", T, np.array([-1.0, 0.0, 0.0]), np.array([1.5 + 0.5 * k, 0.0, 0.0]), rng)
        for k in range(4)
    ]
    with pytest.raises(DegenerateError) as info:
        calibrate_pairs(pairs)
    message = str(info.value)
    assert "\n" not in message and ("translation" in message or "rotation" in message)


def test_too_few_pairs_and_duplicates(rng: np.random.Generator) -> None:
    T = _truth(rng)
    pairs = _pairs(T, rng, count=3)
    with pytest.raises(CalibrationError, match="need at least 3"):
        calibrate_pairs(pairs[:2])
    with pytest.raises(CalibrationError, match="no calibration pairs"):
        calibrate_pairs([])
    with pytest.raises(ValueError, match="unique"):
        calibrate_pairs([pairs[0], pairs[0], pairs[1]])


def test_pose_planes_are_validated() -> None:
    pts = np.zeros((5, 3)) + np.arange(5)[:, None] * [1.0, 0.0, 0.0] + np.arange(5)[:, None] % 2 * [0, 1.0, 0]
    with pytest.raises(ValueError, match=r"normals_cam must have shape \(G, 3\)"):
        PosePlanes("a", np.zeros(3), np.zeros(1), (pts,))
    with pytest.raises(ValueError, match="one per plane"):
        PosePlanes("a", np.eye(3), np.zeros(3), (pts,))
    with pytest.raises(ValueError, match="at least 3 points"):
        PosePlanes("a", np.eye(3)[:1], np.zeros(1), (pts[:2],))


def test_covariance_in_the_file_convention(rng: np.random.Generator) -> None:
    T = _truth(rng)
    result = calibrate_pairs(_pairs(T, rng)).result
    cov = covariance_rotvec_translation(result)
    np.testing.assert_allclose(cov, cov.T)
    np.testing.assert_allclose(cov[:3, :3], result.covariance[3:, 3:], rtol=1e-12)
    np.testing.assert_allclose(
        cov[3:, 3:], translation_covariance(result.covariance, result.T_cam_lidar.t), rtol=1e-9
    )
    np.testing.assert_allclose(np.sqrt(np.diag(cov[3:, 3:])), result.std_translation_m, rtol=1e-6)


def test_static_transform_is_the_camera_pose_in_the_lidar_frame(rng: np.random.Generator) -> None:
    T_cam_lidar = _truth(rng)
    tf = StaticTransform.from_calibration(T_cam_lidar, "velodyne", "thermal_camera")
    R = rotation_from_quat_xyzw(tf.quat_xyzw)
    # The camera's optical centre, mapped into the camera frame, is its origin.
    np.testing.assert_allclose(T_cam_lidar.apply(tf.translation_m[None, :])[0], np.zeros(3), atol=1e-12)
    np.testing.assert_allclose(R, T_cam_lidar.inverse().R, atol=1e-9)
    words = tf.ros1_command().split()
    assert words[:3] == ["rosrun", "tf2_ros", "static_transform_publisher"]
    assert words[-2:] == ["velodyne", "thermal_camera"]
    np.testing.assert_allclose(np.array(words[3:6], dtype=float), tf.translation_m, atol=1e-6)
    assert "--frame-id velodyne --child-frame-id thermal_camera" in tf.ros2_command()
    assert "inverse" in tf.explanation() and tf.launch_xml().startswith("<launch>")
    assert math.isclose(float(np.linalg.norm(tf.quat_xyzw)), 1.0)
