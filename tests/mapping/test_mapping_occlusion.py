from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.camera import CameraModel, Intrinsics, PinholeCamera
from thermomap.geometry import Transform
from thermomap.mapping import OcclusionConfig, Silhouettes, map_temperatures
from thermomap.mapping.occlusion import extend_silhouettes, silhouette_fractions
from thermomap.sim.lidar import VLP16
from thermomap.sim.primitives import Box, Rectangle
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.testing.parallax_room import BLACK, small_camera

Array = npt.NDArray[np.float64]
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


RNG_SEED = 5  # seeds the rng fixture of tests/conftest.py


def _rig(camera_in_lidar_m: tuple[float, float, float]) -> Transform:
    return Transform(R_CAM_LIDAR, -R_CAM_LIDAR @ np.asarray(camera_in_lidar_m))


def _pinhole_frame(scene: Scene, camera: CameraModel, T_cam_lidar: Transform) -> Array:
    """What the camera sees through every pixel centre (no blur, no noise), kelvin."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    rays_cam = camera.unproject(np.column_stack([u.ravel(), v.ravel()]))
    T_lidar_cam = T_cam_lidar.inverse()
    hits = scene.cast(T_lidar_cam.t, T_lidar_cam.apply_direction(rays_cam))
    out: Array = np.where(hits.hit, hits.temperature_k, scene.ambient_temperature_k).reshape(v.shape)
    return out


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float], temperature_k: float) -> Box:
    pose = np.eye(4)
    pose[:3, 3] = lo
    size = (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    return Box(size, Texture(0, temperature_k), pose)


def test_config_validation_and_tolerance() -> None:
    cfg = OcclusionConfig(range_noise_m=0.02, noise_sigmas=2.0, relative_tolerance=0.05)
    np.testing.assert_allclose(cfg.tolerance_m([0.0, 10.0]), [0.04 * math.sqrt(2), 0.04 * math.sqrt(2) + 0.5])
    assert cfg.mesh_options.range_noise_m == 0.02
    with pytest.raises(ValueError, match="silhouette"):
        OcclusionConfig(silhouette="guess")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_incidence_deg"):
        OcclusionConfig(max_incidence_deg=95.0)
    with pytest.raises(ValueError, match=">= 0"):
        OcclusionConfig(relative_tolerance=-0.1)


def test_lateral_parallax_behind_a_pillar_and_a_shelf(rng: np.random.Generator) -> None:
    """Camera 10 cm beside the LiDAR: wide hidden bands at vertical edges too (along-ring silhouettes)."""
    wall = Rectangle.from_corner([4.0, -3.0, -1.0], [0, 1, 0], [0, 0, 1], (6.0, 3.0), Texture(0, 300.0))
    pillar = _box((1.5, -0.15, -1.0), (1.8, 0.15, 2.0), 310.0)  # both sensors see only its front
    shelf = _box((1.2, -1.0, 0.25), (1.6, -0.1, 0.3), 290.0)
    scene = Scene([wall, pillar, shelf], 295.0, (BLACK,))
    camera = small_camera()
    T = _rig((0.03, 0.10, 0.05))
    scan = VLP16().scan(scene, np.eye(4), rng=rng)
    points = scan.points_lidar.astype(np.float64)
    frame = _pinhole_frame(scene, camera, T)
    # truth: the camera's ray to the true point first meets the point's own primitive
    origin = T.inverse().t
    to_point = scan.true_points_lidar - origin
    hits = scene.cast(origin, to_point)
    seen_by_camera = (hits.primitive_id == scan.primitive_id) & (
        np.abs(hits.t - np.linalg.norm(to_point, axis=1)) < 0.01
    )
    naive = map_temperatures(points, frame, camera, T, occlusion=False)
    result = map_temperatures(points, frame, camera, T, ring=scan.ring)
    hidden = naive.in_image & ~seen_by_camera
    seen = naive.in_image & seen_by_camera
    assert hidden.sum() > 100
    assert np.isfinite(naive.temperature_k[hidden]).all()
    assert np.isfinite(result.temperature_k[hidden]).mean() <= 0.05
    truth = scene.cast(np.zeros(3), scan.true_points_lidar).temperature_k
    good = np.abs(result.temperature_k - truth) <= 0.5
    assert good[seen].mean() >= 0.975
    assert result.counts["occluded"] == int(result.occluded.sum())
    np.testing.assert_array_equal(result.visible, result.in_image & ~result.occluded)


@pytest.mark.parametrize("ring_field", [True, False])
def test_an_oblique_wall_never_hides_itself(rng: np.random.Generator, ring_field: bool) -> None:
    """A wall seen from 50° to beyond 80° from its normal by both sensors, with VLP-16 range noise."""
    yaw = np.deg2rad(20.0)
    along = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    wall = Rectangle.from_corner([1.0, -4.0, -1.0], along, [0, 0, 1], (12.0, 3.0), Texture(0, 300.0))
    scene = Scene([wall], 295.0, (BLACK,))
    camera = small_camera()
    T = _rig((0.03, 0.0, 0.10))
    scan = VLP16().scan(scene, np.eye(4), rng=rng)
    frame = np.full((camera.height, camera.width), 300.0)
    result = map_temperatures(scan.points_lidar, frame, camera, T, ring=scan.ring if ring_field else None)
    assert result.counts["mapped"] > 1000
    assert result.counts["occluded"] == 0
    if ring_field:  # the mesh's normals give the camera's viewing angle
        normal = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
        ray = scan.true_points_lidar - T.inverse().t
        true_cos = np.abs(ray @ normal) / np.linalg.norm(ray, axis=1)
        known = result.in_image & np.isfinite(result.cos_incidence)
        assert known.sum() > 0.9 * result.in_image.sum()
        assert np.rad2deg(np.arccos(true_cos[known])).max() > 70.0
        error = np.abs(result.cos_incidence[known] - true_cos[known])
        assert np.median(error) < 0.01 and np.percentile(error, 95) < 0.05


def _one_silhouette(
    edge_elevation_deg: float | None,
) -> tuple[Array, Silhouettes, CameraModel, Transform, Array]:
    """A near sample at 3° elevation (1.5 m), its far neighbour at 1° (4 m); camera at the LiDAR."""
    e_near, e_far = np.deg2rad(3.0), np.deg2rad(1.0)
    points = np.array(
        [[1.5 * np.cos(e_near), 0.0, 1.5 * np.sin(e_near)], [4.0 * np.cos(e_far), 0.0, 4.0 * np.sin(e_far)]]
    )
    sil = Silhouettes(
        np.array([0]),
        np.array([1]),
        points[1:] / np.linalg.norm(points[1:], axis=1),
        np.zeros((0, 2), np.intp),
    )
    K = np.array([[800.0, 0.0, 50.0], [0.0, 800.0, 100.0], [0.0, 0.0, 1.0]])
    camera = PinholeCamera(Intrinsics("pinhole", K, np.zeros(5), 100, 200))
    T = _rig((0.0, 0.0, 0.0))
    v = np.arange(200.0)
    # image row v looks at elevation atan((100 - v) / 800): bar (310 K) above the edge, wall (300 K) below
    elevation = np.rad2deg(np.arctan((100.0 - v) / 800.0))
    edge = -90.0 if edge_elevation_deg is None else edge_elevation_deg
    column = np.where(elevation >= edge, 310.0, 300.0)
    return points, sil, camera, T, np.tile(column[:, None], (1, 100))


@pytest.mark.parametrize("edge_deg", [2.7, 2.0, 1.3])
def test_the_image_places_the_edge_between_two_rings(edge_deg: float) -> None:
    points, sil, camera, T, image = _one_silhouette(edge_deg)
    fraction = silhouette_fractions(points, sil, camera, T, image)
    expected = (3.0 - edge_deg) / 2.0  # of the 2° from the near to the far ray
    assert abs(fraction[0] - expected) < 0.05
    edge, tri = extend_silhouettes(points, sil, fraction)
    np.testing.assert_allclose(np.linalg.norm(edge, axis=1), 1.5)  # at the near sample's range
    np.testing.assert_allclose(np.rad2deg(np.arcsin(edge[0, 2] / 1.5)), 3.0 - 2.0 * fraction[0], atol=1e-3)
    assert tri.shape == (0, 3)


def test_without_contrast_or_image_the_fraction_falls_back() -> None:
    points, sil, camera, T, image = _one_silhouette(None)  # uniform image: no edge to see
    assert silhouette_fractions(points, sil, camera, T, image)[0] == 1.0
    assert (
        silhouette_fractions(points, sil, camera, T, image, OcclusionConfig(silhouette="midpoint"))[0] == 0.5
    )
    assert silhouette_fractions(points, sil, camera, T, image, OcclusionConfig(silhouette="none"))[0] == 0.0
    behind = Transform(T.R @ np.diag([-1.0, 1.0, -1.0]), T.t)  # looking away: the near sample is not in view
    assert silhouette_fractions(points, sil, camera, behind, image)[0] == 0.5


def test_strips_join_consecutive_silhouettes() -> None:
    points = np.array([[1.5, 0.0, 0.1], [1.5, 0.01, 0.1], [4.0, 0.0, 0.0], [4.0, 0.027, 0.0]])
    far_unit = points[2:] / np.linalg.norm(points[2:], axis=1)[:, None]
    sil = Silhouettes(np.array([0, 1]), np.array([2, 3]), far_unit, np.array([[0, 1]]))
    edge, tri = extend_silhouettes(points, sil, np.array([0.5, 1.0]))
    np.testing.assert_array_equal(tri, [[0, 1, 5], [0, 5, 4]])  # edge point i is vertex 4 + i
    np.testing.assert_allclose(edge[1] / np.linalg.norm(edge[1]), far_unit[1])
