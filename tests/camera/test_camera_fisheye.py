"""Fisheye (equidistant) camera, checked against cv2.fisheye."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from thermomap.camera import CameraModel, FisheyeCamera, Intrinsics, camera_from_intrinsics

# The acfr VLP-16 data set's camera (../shared/data/acfr-vlp16/camera_info.yaml).
ACFR_K = np.array([[1176.93, 0.0, 962.275], [0.0, 1177.72, 612.725], [0.0, 0.0, 1.0]])
ACFR_D = np.array([-0.0540096, -0.0784275, 0.0959641, -0.0515253])
ACFR = Intrinsics("fisheye", ACFR_K, ACFR_D, 1920, 1208)
TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


RNG_SEED = 1208  # seeds the rng fixture of tests/conftest.py


def opencv_project(intr: Intrinsics, points: np.ndarray) -> np.ndarray:
    uv, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intr.K, intr.dist)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def opencv_normalised(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    xy = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), intr.K, intr.dist, criteria=TIGHT)
    return np.asarray(xy, dtype=np.float64).reshape(-1, 2)


def random_directions(rng: np.random.Generator, n: int, max_incidence_rad: float) -> np.ndarray:
    """Unit vectors uniform over the cap of half-angle ``max_incidence_rad`` around +z."""
    cos_theta = rng.uniform(np.cos(max_incidence_rad), 1.0, n)
    azimuth = rng.uniform(-np.pi, np.pi, n)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    return np.column_stack([sin_theta * np.cos(azimuth), sin_theta * np.sin(azimuth), cos_theta])


def test_max_incidence_is_where_theta_d_stops_increasing() -> None:
    cam = FisheyeCamera(ACFR)
    theta_max = cam.max_incidence_rad
    k1, k2, k3, k4 = ACFR_D
    slope = 1 + 3 * k1 * theta_max**2 + 5 * k2 * theta_max**4 + 7 * k3 * theta_max**6 + 9 * k4 * theta_max**8
    assert slope == pytest.approx(0.0, abs=1e-12)
    assert 1.0 < theta_max < 1.3  # about 68 degrees
    assert (
        FisheyeCamera(Intrinsics("fisheye", ACFR_K, np.zeros(4), 1920, 1208)).max_incidence_rad == np.pi / 2
    )


def test_project_agrees_with_opencv(rng: np.random.Generator) -> None:
    cam = FisheyeCamera(ACFR)
    points = random_directions(rng, 5000, 0.999 * cam.max_incidence_rad) * rng.uniform(0.3, 30.0, (5000, 1))
    uv, valid = cam.project(points)
    assert valid.all()
    np.testing.assert_allclose(uv, opencv_project(ACFR, points), atol=1e-6, rtol=0)
    # The rays span more than the image: its corners are inside the valid field of view.
    assert cam.in_image(uv).mean() < 0.9


def test_project_without_distortion_up_to_ninety_degrees(rng: np.random.Generator) -> None:
    intr = Intrinsics("fisheye", ACFR_K, np.zeros(4), 1920, 1208)
    cam = FisheyeCamera(intr)
    points = random_directions(rng, 2000, np.deg2rad(89.9))
    uv, valid = cam.project(points)
    assert valid.all()
    np.testing.assert_allclose(uv, opencv_project(intr, points), atol=1e-6, rtol=0)
    theta = np.arccos(points[:, 2])
    np.testing.assert_allclose(
        np.hypot(*((uv - [962.275, 612.725]) / [1176.93, 1177.72]).T), theta, atol=1e-12
    )


def test_unproject_agrees_with_opencv(rng: np.random.Generator) -> None:
    cam = FisheyeCamera(ACFR)
    uv = rng.uniform([-0.5, -0.5], [1919.5, 1207.5], size=(5000, 2))
    rays = cam.unproject(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-15)
    assert np.all(rays[:, 2] > 0)
    np.testing.assert_allclose(rays[:, :2] / rays[:, 2:], opencv_normalised(ACFR, uv), atol=1e-12, rtol=1e-12)


def test_pixel_rays_round_trip_over_the_whole_grid() -> None:
    cam = FisheyeCamera(ACFR)
    rays = cam.pixel_rays()
    assert rays.shape == (1208, 1920, 3)
    assert np.isfinite(rays).all()
    uv, valid = cam.project(rays.reshape(-1, 3))
    assert valid.all()
    v, u = np.mgrid[0:1208, 0:1920]
    np.testing.assert_allclose(uv, np.column_stack([u.ravel(), v.ravel()]), atol=1e-6, rtol=0)


def test_invalid_points_and_pixels() -> None:
    cam = FisheyeCamera(ACFR)
    theta_max = cam.max_incidence_rad
    angles = np.array([0.0, 0.5 * theta_max, 0.999 * theta_max, 1.001 * theta_max, 0.5 * np.pi, 2.0, np.pi])
    points = np.column_stack([np.sin(angles), np.zeros_like(angles), np.cos(angles)]) * 4.0
    points = np.vstack([points, [np.nan, 0.0, 1.0]])
    uv, valid = cam.project(points)
    np.testing.assert_array_equal(valid, [True, True, True, False, False, False, False, False])
    assert np.isnan(uv[~valid]).all() and np.isfinite(uv[valid]).all()
    # A pixel further out than theta_d(theta_max) has no ray.
    k = np.array([1.0, *ACFR_D])
    theta_d_max = theta_max * np.polyval(k[::-1], theta_max**2)
    u_edge = 962.275 + 1176.93 * theta_d_max
    rays = cam.unproject(np.array([[u_edge + 5.0, 612.725], [u_edge - 5.0, 612.725]]))
    assert np.isnan(rays[0]).all() and np.isfinite(rays[1]).all()


def test_project_with_jacobian_matches_finite_differences(rng: np.random.Generator) -> None:
    K = ACFR_K.copy()
    K[0, 1] = 2.0  # skew, to exercise every term
    for intr in (ACFR, Intrinsics("fisheye", K, ACFR_D, 1920, 1208)):
        cam = FisheyeCamera(intr)
        points = random_directions(rng, 300, 0.98 * cam.max_incidence_rad) * rng.uniform(0.5, 10.0, (300, 1))
        points = np.vstack(
            [points, [[0.0, 0.0, 2.0], [1e-9, -2e-9, 1.0], [1e-4, 0.0, 3.0]]]
        )  # on and near the axis
        uv, valid, J = cam.project_with_jacobian(points)
        assert valid.all()
        np.testing.assert_array_equal(uv, cam.project(points)[0])
        step = 1e-6 * np.linalg.norm(points, axis=1)[:, None]
        numeric = np.stack(
            [
                (cam.project(points + step * e)[0] - cam.project(points - step * e)[0]) / (2 * step)
                for e in np.eye(3)
            ],
            axis=-1,
        )
        scale = np.abs(J).max(axis=(1, 2), keepdims=True)
        np.testing.assert_allclose(J / scale, numeric / scale, atol=1e-7)


def test_bad_input_and_factory() -> None:
    cam = camera_from_intrinsics(ACFR)
    assert isinstance(cam, FisheyeCamera) and isinstance(cam, CameraModel)
    with pytest.raises(ValueError, match=r"points_cam must have shape \(N, 3\)"):
        cam.project(np.zeros(3))
    with pytest.raises(ValueError, match=r"uv must have shape \(N, 2\)"):
        cam.unproject(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="FisheyeCamera needs a 'fisheye' model"):
        FisheyeCamera(Intrinsics("pinhole", ACFR_K, np.zeros(5)))
    with pytest.raises(ValueError, match="Intrinsics"):
        FisheyeCamera(ACFR_K)  # type: ignore[arg-type]


def test_empty_and_nan_inputs() -> None:
    cam = FisheyeCamera(ACFR)
    uv, valid, J = cam.project_with_jacobian(np.zeros((0, 3)))
    assert uv.shape == (0, 2) and valid.shape == (0,) and J.shape == (0, 2, 3)
    rays = cam.unproject(np.array([[np.nan, 10.0], [962.275, 612.725]]))
    assert np.isnan(rays[0]).all()
    np.testing.assert_allclose(rays[1], [0.0, 0.0, 1.0], atol=1e-15)
