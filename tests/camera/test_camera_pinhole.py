"""Pinhole camera with OpenCV radial-tangential distortion, checked against OpenCV itself."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from thermomap.camera import CameraModel, Intrinsics, PinholeCamera, camera_from_intrinsics

# The seed's Appendix A thermal camera (strong distortion; the image size is not stored there).
SEED_K = np.array(
    [[797.79318641666737, 0.0, 390.59562691094516], [0.0, 797.79318641666737, 283.46012164769610], [0, 0, 1]]
)
SEED_DIST = np.array(
    [
        -0.11367139173063034,
        -0.68754577114807203,
        9.9828733379039186e-04,
        6.7004617733327334e-03,
        1.8637294421462314,
    ]
)
# A milder 640×480 set whose radial factor stops increasing at r = 1.32 (about 53°).
MILD_K = np.array([[520.0, 0.0, 319.5], [0.0, 521.5, 239.5], [0.0, 0.0, 1.0]])
MILD_DIST = np.array([-0.25, 0.02, 1e-3, -5e-4, 0.0])

CASES = {
    "seed": Intrinsics("pinhole", SEED_K, SEED_DIST, 640, 480),
    "mild": Intrinsics("pinhole", MILD_K, MILD_DIST, 640, 480),
}
# How far beyond the image the test points reach, as a fraction of its size: the mild set's valid
# region (r_d < 0.825) ends just outside its image corners (r_d = 0.77).
OVERSCAN = {"seed": 0.1, "mild": 0.0}
TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


RNG_SEED = 2016  # seeds the rng fixture of tests/conftest.py


@pytest.fixture(params=sorted(CASES))
def case(request: pytest.FixtureRequest) -> str:
    name: str = request.param
    return name


@pytest.fixture
def intrinsics(case: str) -> Intrinsics:
    return CASES[case]


def opencv_project(intr: Intrinsics, points: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), intr.K, intr.dist)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def opencv_normalised(intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), intr.K, intr.dist, criteria=TIGHT)
    return np.asarray(xy, dtype=np.float64).reshape(-1, 2)


def points_covering_image(
    intr: Intrinsics, rng: np.random.Generator, n: int, overscan: float = 0.0
) -> np.ndarray:
    """3D points whose images cover the image plus ``overscan`` of its size on each side (via OpenCV)."""
    w, h = intr.width, intr.height
    uv = rng.uniform([-overscan * w, -overscan * h], [(1 + overscan) * w, (1 + overscan) * h], size=(n, 2))
    xy = opencv_normalised(intr, uv)
    depth = rng.uniform(0.3, 30.0, size=(n, 1))
    return np.hstack([xy, np.ones((n, 1))]) * depth


def test_project_agrees_with_opencv(case: str, intrinsics: Intrinsics, rng: np.random.Generator) -> None:
    cam = PinholeCamera(intrinsics)
    points = points_covering_image(intrinsics, rng, 5000, OVERSCAN[case])
    uv, valid = cam.project(points)
    assert uv.dtype == np.float64 and uv.shape == (5000, 2)
    assert valid.all()
    np.testing.assert_allclose(uv, opencv_project(intrinsics, points), atol=1e-6, rtol=0)


def test_unproject_agrees_with_opencv(intrinsics: Intrinsics, rng: np.random.Generator) -> None:
    cam = PinholeCamera(intrinsics)
    uv = rng.uniform([-0.5, -0.5], [intrinsics.width - 0.5, intrinsics.height - 0.5], size=(5000, 2))
    rays = cam.unproject(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-15)
    assert np.all(rays[:, 2] > 0)
    np.testing.assert_allclose(
        rays[:, :2] / rays[:, 2:], opencv_normalised(intrinsics, uv), atol=1e-12, rtol=0
    )


def test_pixel_rays_round_trip_over_the_whole_grid(intrinsics: Intrinsics) -> None:
    cam = PinholeCamera(intrinsics)
    rays = cam.pixel_rays()
    assert rays.shape == (480, 640, 3)
    assert np.isfinite(rays).all()
    uv, valid = cam.project(rays.reshape(-1, 3))
    assert valid.all()
    v, u = np.mgrid[0:480, 0:640]
    np.testing.assert_allclose(uv, np.column_stack([u.ravel(), v.ravel()]), atol=1e-6, rtol=0)
    # Row-major layout: rays[v, u] goes through pixel (u, v).
    np.testing.assert_allclose(cam.project(rays[100, 200][None])[0], [[200.0, 100.0]], atol=1e-6)


def test_points_behind_the_camera_or_nan_are_invalid(intrinsics: Intrinsics) -> None:
    cam = PinholeCamera(intrinsics)
    points = np.array(
        [[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [np.nan, 0.0, 1.0], [0.1, -0.1, 2.0]]
    )
    uv, valid = cam.project(points)
    np.testing.assert_array_equal(valid, [False, False, False, False, True])
    assert np.isnan(uv[:4]).all() and np.isfinite(uv[4]).all()
    _, _, J = cam.project_with_jacobian(points)
    assert np.isnan(J[:4]).all() and np.isfinite(J[4]).all()


def test_beyond_the_monotonic_radius_points_are_invalid() -> None:
    cam = PinholeCamera(CASES["mild"])
    r_max = cam.max_normalised_radius
    # r_max is where r (1 + k1 r^2 + k2 r^4) stops increasing.
    k1, k2 = MILD_DIST[0], MILD_DIST[1]
    assert 1 + 3 * k1 * r_max**2 + 5 * k2 * r_max**4 == pytest.approx(0.0, abs=1e-12)
    assert cam.max_incidence_rad == pytest.approx(np.arctan(r_max))
    radii = np.array([0.5, 0.99, 1.01, 1.5, 3.0]) * r_max
    points = np.column_stack([radii, np.zeros(5), np.ones(5)])
    uv, valid = cam.project(points)
    np.testing.assert_array_equal(valid, [True, True, False, False, False])
    assert np.isnan(uv[2:]).all()
    # OpenCV's answer there folds back towards the centre: a far-off-axis point lands on a central pixel.
    folded = opencv_project(CASES["mild"], points)
    assert folded[3, 0] < folded[1, 0]
    # Pixels whose distorted radius no point inside r_max reaches have no ray.
    r_d_max = r_max * (1 + k1 * r_max**2 + k2 * r_max**4)
    far = np.array([[319.5 + 520.0 * r_d_max * 1.05, 239.5], [319.5 + 520.0 * r_d_max * 0.95, 239.5]])
    rays = cam.unproject(far)
    assert np.isnan(rays[0]).all() and np.isfinite(rays[1]).all()


def test_project_with_jacobian_matches_finite_differences(
    intrinsics: Intrinsics, rng: np.random.Generator
) -> None:
    cam = PinholeCamera(intrinsics)
    points = points_covering_image(intrinsics, rng, 200)
    uv, valid, J = cam.project_with_jacobian(points)
    assert J.shape == (200, 2, 3) and valid.all()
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


def test_skewed_camera_round_trips(rng: np.random.Generator) -> None:
    K = MILD_K.copy()
    K[0, 1] = 3.0
    cam = PinholeCamera(Intrinsics("pinhole", K, MILD_DIST, 640, 480))
    uv = rng.uniform(0.0, 479.0, size=(1000, 2))
    back, valid = cam.project(cam.unproject(uv))
    assert valid.all()
    np.testing.assert_allclose(back, uv, atol=1e-9)
    points = np.hstack([rng.uniform(-0.5, 0.5, (50, 2)), np.ones((50, 1))]) * 3.0
    _, _, J = cam.project_with_jacobian(points)
    e = 1e-6
    numeric = np.stack(
        [(cam.project(points + e * d)[0] - cam.project(points - e * d)[0]) / (2 * e) for d in np.eye(3)],
        axis=-1,
    )
    np.testing.assert_allclose(J, numeric, atol=1e-5)


def test_without_distortion_it_is_the_plain_pinhole(rng: np.random.Generator) -> None:
    cam = PinholeCamera(Intrinsics("pinhole", MILD_K, np.zeros(5), 640, 480))
    assert cam.max_normalised_radius == np.inf
    points = rng.normal(size=(100, 3)) + np.array([0.0, 0.0, 5.0])
    uv, valid = cam.project(points)
    expected = (points @ MILD_K.T)[:, :2] / points[:, 2:]
    np.testing.assert_allclose(uv[valid], expected[valid], atol=1e-9)
    np.testing.assert_array_equal(valid, points[:, 2] > 0)


def test_in_image_uses_pixel_centres() -> None:
    cam = PinholeCamera(CASES["mild"])
    uv = np.array([[-0.5, -0.5], [-0.51, 0.0], [639.49, 479.49], [639.5, 0.0], [0.0, 479.5], [np.nan, 3.0]])
    np.testing.assert_array_equal(cam.in_image(uv), [True, False, True, False, False, False])
    np.testing.assert_array_equal(
        cam.in_image(np.array([[2.0, 2.0], [3.0, 3.0]]), margin_px=3.0), [False, True]
    )
    unknown = PinholeCamera(Intrinsics("pinhole", MILD_K, MILD_DIST))
    with pytest.raises(ValueError, match="image size is unknown"):
        unknown.in_image(uv)
    with pytest.raises(ValueError, match="image size is unknown"):
        unknown.pixel_rays()


def test_bad_input_raises() -> None:
    cam = PinholeCamera(CASES["mild"])
    with pytest.raises(ValueError, match=r"points_cam must have shape \(N, 3\), got \(4, 2\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"uv must have shape \(N, 2\), got \(3,\)"):
        cam.unproject(np.zeros(3))
    with pytest.raises(ValueError, match="PinholeCamera needs a 'pinhole' model"):
        PinholeCamera(Intrinsics("fisheye", MILD_K, np.zeros(4)))
    bad_K = MILD_K.copy()
    bad_K[1, 0] = 1.0
    with pytest.raises(ValueError, match="K must be"):
        PinholeCamera(Intrinsics("pinhole", bad_K, MILD_DIST))


def test_factory_and_protocol() -> None:
    cam = camera_from_intrinsics(CASES["seed"])
    assert isinstance(cam, PinholeCamera)
    assert isinstance(cam, CameraModel)
    assert cam.intrinsics is CASES["seed"]
    assert (cam.width, cam.height) == (640, 480)
    assert "PinholeCamera(640×480" in repr(cam)


def test_empty_and_nan_inputs(intrinsics: Intrinsics) -> None:
    cam = PinholeCamera(intrinsics)
    uv, valid = cam.project(np.zeros((0, 3)))
    assert uv.shape == (0, 2) and valid.shape == (0,)
    assert cam.unproject(np.zeros((0, 2))).shape == (0, 3)
    rays = cam.unproject(np.array([[np.nan, 10.0], [np.inf, 10.0], [300.0, 200.0]]))
    assert np.isnan(rays[:2]).all() and np.isfinite(rays[2]).all()
