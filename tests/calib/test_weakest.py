"""The least determined parameter combination of a calibration (``calib.observability.weakest_combination``)."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.calib.observability import weakest_combination

R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _covariance(direction: np.ndarray, sigma: float, floor: float) -> np.ndarray:
    """A covariance of δ = (ρ, φ) with one large principal direction (``direction``) over a floor."""
    u = direction / np.linalg.norm(direction)
    return sigma**2 * np.outer(u, u) + floor**2 * np.eye(6)


def test_a_plain_translation_is_named_and_not_a_trade_off() -> None:
    points = np.column_stack([np.zeros(5), np.zeros(5), np.linspace(1.5, 2.5, 5)])  # median range 2 m
    cov = _covariance(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), 0.01, 1e-5)
    weak = weakest_combination(cov, points, R_CAM_LIDAR)
    assert weak.sigma_m == pytest.approx(0.01, rel=1e-6)
    assert abs(weak.translation_m[1]) == pytest.approx(0.01, rel=1e-6)
    assert weak.range_m == pytest.approx(2.0)
    assert weak.target_rms_m == pytest.approx(0.01, rel=1e-4) and not weak.is_trade_off
    text = weak.describe()
    assert "translation along the camera's y axis (down), i.e. the LiDAR's z axis (up)" in text
    assert "rotation about" not in text and "tells the two apart" not in text


def test_height_against_pitch_at_one_distance_is_a_trade_off() -> None:
    # Camera 1 cm down and pitched by 1 cm / 2 m: points 2 m ahead do not move (δ = ρ + φ × p).
    z0, s = 2.0, 0.01
    rho, phi = np.array([0.0, s, 0.0]), np.array([s / z0, 0.0, 0.0])
    direction = np.concatenate([rho, phi])
    points = np.column_stack([np.zeros(3), np.zeros(3), np.full(3, z0)])
    weak = weakest_combination(_covariance(direction, np.linalg.norm(direction), 1e-6), points)
    moved = weak.translation_m + np.cross(weak.rotation_rad, points[0])
    assert np.linalg.norm(moved) < 1e-4 and weak.target_rms_m < 1e-4
    # σ in metres at the targets: the 1 cm translation and the 1 cm the rotation makes at 2 m.
    assert weak.is_trade_off and weak.sigma_m == pytest.approx(np.hypot(s, s), rel=1e-3)
    text = weak.describe()
    assert "translation along the camera's y axis" in text and "rotation about the camera's x axis" in text
    assert "targets nearer and farther" in text


def test_sideways_against_roll_asks_for_targets_higher_and_lower() -> None:
    # Camera 1 cm to the right and rolled so that points 0.5 m below the axis (y = +0.5) stay put.
    y0, s = 0.5, 0.01
    rho, phi = np.array([s, 0.0, 0.0]), np.array([0.0, 0.0, s / y0])
    points = np.column_stack([np.zeros(3), np.full(3, y0), np.array([1.9, 2.0, 2.1])])
    weak = weakest_combination(_covariance(np.concatenate([rho, phi]), 0.01, 1e-6), points)
    assert weak.is_trade_off and weak.target_rms_m < 1e-3
    text = weak.describe()
    assert "rotation about the camera's z axis" in text and "targets higher and lower in the image" in text


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(ValueError, match="covariance"):
        weakest_combination(np.eye(5), np.ones((3, 3)))
    with pytest.raises(ValueError, match="at least one point"):
        weakest_combination(np.eye(6), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="centre"):
        weakest_combination(np.eye(6), np.zeros((4, 3)))
