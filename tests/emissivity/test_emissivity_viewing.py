from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import FisheyeCamera, Intrinsics
from thermomap.emissivity import (
    border_distance_in_views,
    plate_plane,
    plate_points,
    reference_pixels_in_frames,
    resample_to_reference,
    viewing_angles,
    viewing_angles_from_homographies,
    viewing_angles_from_poses,
)
from thermomap.geometry import Plane
from thermomap.testing.emissivity_plate import pinhole, turning_plate_poses

Array = npt.NDArray[np.float64]


def test_frontal_plane_angles_are_the_ray_angles_from_the_axis() -> None:
    camera = pinhole(64, 48)
    theta = viewing_angles(Plane(np.array([0.0, 0.0, 1.0]), 2.0), camera)
    assert theta.shape == (48, 64)
    v, u = np.mgrid[0:48, 0:64]
    K = camera.intrinsics.K
    expected = np.arctan(np.hypot((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]))
    np.testing.assert_allclose(theta, expected, atol=1e-12)
    # the (normal, distance) form and a normal pointing either way give the same angles
    np.testing.assert_allclose(viewing_angles(((0.0, 0.0, -3.0), -2.0), camera), theta, atol=1e-12)


def test_tilted_plane_angle_at_the_principal_point_is_the_tilt() -> None:
    camera = pinhole(64, 48)
    tilt = np.radians(35.0)
    plane = Plane(np.array([np.sin(tilt), 0.0, np.cos(tilt)]), 1.5)
    uv = np.array([[camera.intrinsics.cx, camera.intrinsics.cy], [0.0, 0.0]])
    theta = viewing_angles(plane, camera, uv)
    assert theta[0] == pytest.approx(tilt, abs=1e-12)
    ray = camera.unproject(uv[1:])[0]
    assert theta[1] == pytest.approx(np.arccos(ray @ plane.normal), abs=1e-12)


def test_rays_that_miss_the_plane_get_nan() -> None:
    camera = pinhole(64, 48)
    # a plane containing the optical axis direction: half the rays run away from it
    plane = Plane(np.array([1.0, 0.0, 0.0]), 0.5)
    theta = viewing_angles(plane, camera)
    assert np.all(np.isnan(theta[:, :31])) and np.all(np.isfinite(theta[:, 33:]))
    assert np.all(np.isnan(viewing_angles(Plane(np.array([0.0, 0.0, 1.0]), 0.0), camera)))


def test_plate_points_round_trip_through_the_pose() -> None:
    camera = pinhole(64, 48)
    T = turning_plate_poses(3, 50.0)[2]
    X = plate_points(camera, T)
    np.testing.assert_array_equal(X[..., 2][np.isfinite(X[..., 0])], 0.0)
    p_cam = X.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
    uv, valid = camera.project(p_cam)
    v, u = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(uv[valid], np.column_stack([u.ravel(), v.ravel()])[valid], atol=1e-9)
    plane = plate_plane(T)
    assert plane.normal @ T[:3, 2] == pytest.approx(1.0) or plane.normal @ T[:3, 2] == pytest.approx(-1.0)
    np.testing.assert_allclose(plane.signed_distance(p_cam[valid]), 0.0, atol=1e-12)


def test_pose_stack_angles_agree_with_per_frame_planes() -> None:
    camera = pinhole(48, 36)
    poses = turning_plate_poses(5, 60.0)
    theta = viewing_angles_from_poses(camera, poses)
    uv = reference_pixels_in_frames(camera, poses)
    assert theta.shape == (5, 36, 48) and uv.shape == (5, 36, 48, 2)
    v, u = np.mgrid[0:36, 0:48]
    np.testing.assert_allclose(uv[0], np.stack([u, v], axis=-1), atol=1e-9)  # the reference maps to itself
    np.testing.assert_allclose(theta[0], viewing_angles(plate_plane(poses[0]), camera), atol=1e-12)
    for f in range(1, 5):
        seen = np.isfinite(uv[f, ..., 0])
        direct = viewing_angles(plate_plane(poses[f]), camera, uv[f][seen])
        np.testing.assert_allclose(theta[f][seen], direct, atol=1e-9)
    # the central pixel sees the plate centre, at the turning angle
    np.testing.assert_allclose(theta[:, 18, 24], np.radians(np.linspace(0, 60, 5)), atol=np.radians(1.0))


def test_homography_registration_gives_the_pose_angles() -> None:
    camera = pinhole(48, 36)
    poses = turning_plate_poses(4, 45.0)
    K = camera.intrinsics.K

    def plate_homography(T: Array) -> Array:
        return K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])

    H0_inv = np.linalg.inv(plate_homography(poses[0]))
    H = np.stack([plate_homography(T) @ H0_inv for T in poses])
    theta_h = viewing_angles_from_homographies(camera, [plate_plane(T) for T in poses], H)
    theta_p = viewing_angles_from_poses(camera, poses)
    seen = np.isfinite(theta_h)
    assert seen.mean() > 0.5
    np.testing.assert_allclose(theta_h[seen], theta_p[seen], atol=1e-9)
    with pytest.raises(ValueError, match="one plane per homography"):
        viewing_angles_from_homographies(camera, [plate_plane(poses[0])], H)


def test_fisheye_pose_angles_use_the_3d_points() -> None:
    K = np.array([[120.0, 0.0, 31.5], [0.0, 120.0, 23.5], [0.0, 0.0, 1.0]])
    camera = FisheyeCamera(Intrinsics("fisheye", K, np.array([0.05, -0.01, 0.0, 0.0]), 64, 48))
    T = np.eye(4)
    T[:3, 3] = (-0.2, -0.15, 1.0)
    theta = viewing_angles_from_poses(camera, T[None])
    rays = camera.pixel_rays()
    np.testing.assert_allclose(theta[0], np.arccos(rays[..., 2]), atol=1e-9)


def test_resampling_onto_the_reference_grid(rng: np.random.Generator) -> None:
    images = rng.normal(size=(2, 20, 30))
    v, u = np.mgrid[0:10, 0:12].astype(np.float64)
    pixels = np.stack([np.stack([u + 3.0, v + 2.0], -1), np.stack([u + 0.5, v + 0.25], -1)])
    pixels[1, 0, 0] = np.nan
    out = resample_to_reference(images, pixels)
    np.testing.assert_allclose(out[0], images[0, 2:12, 3:15], atol=1e-12)
    bilinear = (
        0.75 * 0.5 * images[1, 0:10, 0:12]
        + 0.75 * 0.5 * images[1, 0:10, 1:13]
        + 0.25 * 0.5 * images[1, 1:11, 0:12]
        + 0.25 * 0.5 * images[1, 1:11, 1:13]
    )
    assert np.isnan(out[1, 0, 0])
    np.testing.assert_allclose(out[1].ravel()[1:], bilinear.ravel()[1:], atol=1e-3)  # float32 maps
    with pytest.raises(ValueError, match=r"\(2, H, W, 2\)"):
        resample_to_reference(images, pixels[:1])


def test_bad_poses_are_rejected() -> None:
    camera = pinhole(16, 12)
    with pytest.raises(ValueError, match="at least one"):
        viewing_angles_from_poses(camera, [])
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(ValueError):
        viewing_angles_from_poses(camera, [T])
    with pytest.raises(ValueError, match="reference"):
        viewing_angles_from_poses(camera, [np.eye(4)], reference=3)


def test_border_distance_shrinks_with_foreshortening() -> None:
    camera = pinhole(48, 36)
    poses = turning_plate_poses(2, 60.0)
    labels = np.zeros((36, 48), dtype=np.int8)
    labels[:, 24:] = 1  # a vertical border: the plate turns about its vertical axis
    dist = border_distance_in_views(labels, reference_pixels_in_frames(camera, poses))
    assert dist.shape == (2, 36, 48)
    np.testing.assert_allclose(dist[0, 18, 20], 4.0, atol=1e-6)  # reference view: the pixel distance
    # at 60° the plate is squeezed across the border by about cos 60° (more towards the far side)
    assert 0.35 * 4 < dist[1, 18, 20] < 0.65 * 4
    with pytest.raises(ValueError, match=r"\(F, H, W, 2\)"):
        border_distance_in_views(labels, np.zeros((2, 3, 3, 2)))
