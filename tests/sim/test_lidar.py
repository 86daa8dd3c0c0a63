from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.sim.lidar import VLP16, VLP16_FIRING_INTERVAL_S
from thermomap.sim.materials import PVC, WALL_PAINT, Material
from thermomap.sim.primitives import Box, Rectangle
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture

Array = npt.NDArray[np.float64]
ROOM = np.array([6.0, 5.0, 3.0])
ROOM_CORNER = np.array([-2.0, -2.5, -1.2])
MATERIALS = (WALL_PAINT, PVC, Material("retro", 1.5, 0.0, 1.0))


RNG_SEED = 11  # seeds the rng fixture of tests/conftest.py


def _translation(t: npt.ArrayLike) -> Array:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _room_scene() -> Scene:
    return Scene([Box(tuple(ROOM), Texture(0, 295.0), _translation(ROOM_CORNER))], 295.0, MATERIALS)


def _distance_to_room_walls(p_world: Array) -> Array:
    local = p_world - ROOM_CORNER
    gaps: Array = np.min(np.abs(np.concatenate([local, local - ROOM], axis=1)), axis=1)
    return gaps


def test_ring_table_and_firing_order() -> None:
    lidar = VLP16()
    np.testing.assert_array_equal(lidar.rings, [0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15])
    np.testing.assert_array_equal(np.sort(lidar.elevations_deg), np.arange(-15.0, 16.0, 2.0))
    assert lidar.n_azimuths == 1800
    assert lidar.column_period_s == pytest.approx(1.0 / 18000.0)
    assert lidar.column_period_s > 16 * VLP16_FIRING_INTERVAL_S


def test_closed_room_scan_geometry(rng: np.random.Generator) -> None:
    lidar = VLP16()
    scan = lidar.scan(_room_scene(), np.eye(4), stamp_ns=123, rng=rng)
    assert len(scan) == 16 * 1800  # every beam meets a wall
    assert scan.points_lidar.dtype == np.float32 and scan.time.dtype == np.float32
    assert scan.intensity.dtype == np.float32 and scan.ring.dtype == np.uint16
    # noiseless points lie exactly on the walls (the sensor is at the world origin)
    np.testing.assert_allclose(_distance_to_room_walls(scan.true_points_lidar), 0.0, atol=1e-12)
    # measured points are on the same rays, off by the range noise
    true_range = np.linalg.norm(scan.true_points_lidar, axis=1)
    measured = scan.points_lidar.astype(np.float64)
    error = np.linalg.norm(measured, axis=1) - true_range
    assert error.std() == pytest.approx(0.015, rel=0.03) and abs(error.mean()) < 5e-4
    cross = np.linalg.norm(np.cross(measured, scan.true_points_lidar), axis=1) / true_range**2
    assert cross.max() < 1e-6  # float32 rounding only
    # each ring keeps its elevation
    elevation = np.degrees(
        np.arctan2(scan.true_points_lidar[:, 2], np.hypot(*scan.true_points_lidar[:, :2].T))
    )
    for ring in range(16):
        np.testing.assert_allclose(elevation[scan.ring == ring], -15.0 + 2.0 * ring, atol=1e-9)
    # azimuth: clockwise from +x, 0.2° between the columns of a ring
    azimuth = np.mod(np.arctan2(-scan.true_points_lidar[:, 1], scan.true_points_lidar[:, 0]), 2 * np.pi)
    np.testing.assert_allclose(azimuth, np.mod(scan.azimuth_rad, 2 * np.pi), atol=1e-9)
    for ring in (0, 7, 15):
        steps = np.degrees(np.diff(scan.azimuth_rad[scan.ring == ring]))
        np.testing.assert_allclose(steps, 0.2, atol=1e-9)
    # time follows azimuth; a revolution lasts 0.1 s
    np.testing.assert_allclose(scan.time, scan.azimuth_rad / (2 * np.pi * 10.0), atol=1e-7)
    assert scan.time.min() >= 0.0 and scan.time.max() < 0.1
    assert np.all(np.diff(scan.time.astype(np.float64)) >= 0)
    cloud = scan.to_point_cloud()
    assert (
        cloud.frame_id == "velodyne"
        and cloud.stamp_ns == 123
        and set(cloud.fields) == {"intensity", "ring", "time"}
    )


def test_azimuth_direction_and_intensity(rng: np.random.Generator) -> None:
    # a retro-reflective plate 3 m to the right (−y) of the sensor, facing it
    plate = Rectangle.from_corner((-1.0, -3.0, -1.0), (1, 0, 0), (0, 0, 1), (2.0, 2.0), Texture(2, 300.0))
    scene = Scene([plate], 295.0, MATERIALS)
    scan = VLP16().scan(scene, np.eye(4), rng=rng)
    assert len(scan) > 100
    azimuth_deg = np.degrees(scan.azimuth_rad)
    assert azimuth_deg.min() > 55.0 and azimuth_deg.max() < 125.0  # around 90°: clockwise from +x
    assert abs(np.median(scan.time) - 0.025) < 0.002  # a quarter of a revolution
    cos_incidence = -scan.true_points_lidar[:, 1] / np.linalg.norm(scan.true_points_lidar, axis=1)
    np.testing.assert_allclose(scan.intensity, 100.0 * cos_incidence, rtol=1e-6)
    assert scan.intensity.max() == pytest.approx(100.0, abs=0.1)


def test_range_gates_and_empty_scenes(rng: np.random.Generator) -> None:
    near = Box((0.2, 0.2, 0.2), Texture(1, 300.0), _translation([0.1, -0.1, -0.1]))  # encloses the sensor
    assert len(VLP16().scan(Scene([near], 295.0, MATERIALS), np.eye(4), rng=rng)) == 0
    far = Rectangle.from_corner(
        (150.0, -50.0, -50.0), (0, 1, 0), (0, 0, 1), (100.0, 100.0), Texture(1, 300.0)
    )
    assert len(VLP16().scan(Scene([far], 295.0, MATERIALS), np.eye(4), rng=rng)) == 0
    assert len(VLP16(max_range_m=200.0).scan(Scene([far], 295.0, MATERIALS), np.eye(4), rng=rng)) > 1000
    assert len(VLP16().scan(Scene([], 295.0, MATERIALS), np.eye(4), rng=rng)) == 0


def test_moving_sensor_points_are_in_the_frame_of_their_firing(rng: np.random.Generator) -> None:
    lidar = VLP16(range_noise_m=0.0)
    speed = np.array([2.0, 0.5, 0.0])  # m/s: 20 cm during the sweep
    yaw_rate = 0.8  # rad/s

    def pose(t: float) -> Array:
        c, s = np.cos(yaw_rate * t), np.sin(yaw_rate * t)
        T = _translation(speed * t)
        T[:2, :2] = [[c, -s], [s, c]]
        return T

    scan = lidar.scan(_room_scene(), pose, stamp_ns=0)
    assert len(scan) == 16 * 1800
    column_time = lidar.firing_times_s()[:, 0]
    poses = np.stack([pose(t) for t in np.repeat(column_time, 16)])
    world = np.einsum("nij,nj->ni", poses[:, :3, :3], scan.true_points_lidar) + poses[:, :3, 3]
    np.testing.assert_allclose(_distance_to_room_walls(world), 0.0, atol=1e-9)
    np.testing.assert_allclose(scan.points_lidar, scan.true_points_lidar, atol=1e-5)
    static = lidar.scan(_room_scene(), np.eye(4))
    moved = np.linalg.norm(scan.true_points_lidar - static.true_points_lidar, axis=1)
    assert moved[-16:].min() > 0.1  # the end of the sweep sees the room from elsewhere


def test_validation() -> None:
    with pytest.raises(ValueError, match="divide 360"):
        VLP16(azimuth_step_deg=0.7)
    with pytest.raises(ValueError, match="do not fit"):
        VLP16(rotation_hz=20.0, azimuth_step_deg=0.1)
    with pytest.raises(ValueError, match="rng is required"):
        VLP16().scan(_room_scene(), np.eye(4))
    with pytest.raises(ValueError, match="T_world_lidar"):
        VLP16(range_noise_m=0.0).scan(_room_scene(), np.eye(3))
