"""Registration by the 3D model: the plate's pose from ring-sampled LiDAR scans."""

from __future__ import annotations

import numpy as np
import pytest

from thermomap.geometry import Transform
from thermomap.reflection import PlatePose, plate_pose_from_cloud, plate_pose_track, reference_m_per_px
from thermomap.testing.reflection_frames import target
from thermomap.types import PointCloud

# LiDAR x forward, y left, z up -> camera x right, y down, z forward; camera 10 cm above the LiDAR.
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM_LIDAR = np.eye(4)
T_CAM_LIDAR[:3, :3] = R_CAM_LIDAR
T_CAM_LIDAR[:3, 3] = -R_CAM_LIDAR @ np.array([0.03, 0.0, 0.10])


def _scan(T_lidar_plate: np.ndarray, rng: np.random.Generator, noise_m: float = 0.005) -> PointCloud:
    """A VLP-16-like scan (16 rings 2° apart, 0.2° azimuth steps) of the plate alone, with ring ids."""
    w, h = target().plate_size_m
    elev = np.radians(np.arange(-15.0, 16.0, 2.0))
    azim = np.radians(np.arange(-60.0, 60.0, 0.2))
    E, A = np.meshgrid(elev, azim, indexing="ij")
    rays = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    ring = np.repeat(np.arange(len(elev)), len(azim))
    R, t = T_lidar_plate[:3, :3], T_lidar_plate[:3, 3]
    n = R[:, 2]
    s = (n @ t) / (rays @ n)
    p_plate = (rays * s[:, None] - t) @ R  # hit points in plate coordinates
    inside = (
        (s > 0) & (p_plate[:, 0] >= 0) & (p_plate[:, 0] <= w) & (p_plate[:, 1] >= 0) & (p_plate[:, 1] <= h)
    )
    r = s[inside] + rng.normal(0, noise_m, inside.sum())
    pts = rays[inside] * r[:, None]
    return PointCloud(pts, {"ring": ring[inside].astype(np.uint16)}, 123, "velodyne")


def _plate_facing(distance_m: float, yaw_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """T_lidar_plate of an upright plate ``distance_m`` ahead, turned by ``yaw_deg``, rolled in its plane."""
    w, h = target().plate_size_m
    R0 = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # x right, y down, z ahead
    yaw = Transform.exp([0, 0, 0, 0, 0, np.radians(yaw_deg)]).R
    roll = Transform.exp([0, 0, 0, 0, 0, np.radians(roll_deg)]).R  # about the plate's z
    R = yaw @ R0 @ roll
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.array([distance_m, 0.05, 0.1]) - R @ np.array([w / 2, h / 2, 0.0])
    return T


@pytest.mark.parametrize(
    ("distance_m", "yaw_deg", "roll_deg"), [(1.8, 0.0, 0.0), (2.2, 30.0, 0.0), (1.6, -20.0, 3.0)]
)
def test_plate_pose_from_rings(distance_m: float, yaw_deg: float, roll_deg: float) -> None:
    rng = np.random.default_rng(3)
    T_lidar_plate = _plate_facing(distance_m, yaw_deg, roll_deg)
    pose = plate_pose_from_cloud(_scan(T_lidar_plate, rng), target(), T_CAM_LIDAR, rng=rng)
    assert isinstance(pose, PlatePose)
    truth = T_CAM_LIDAR @ T_lidar_plate
    err = Transform.from_matrix(np.linalg.inv(truth) @ pose.T_cam_plate, atol=1e-6)
    angle_deg = np.degrees(np.linalg.norm(err.log()[3:]))
    # In plate coordinates: across (x) and depth (z) are measured, along (y) only to the ring spacing.
    assert angle_deg < 1.0
    assert abs(err.t[0]) < 0.01 and abs(err.t[2]) < 0.01
    assert abs(err.t[1]) < 0.5 * pose.ring_spacing_m + 0.01
    assert pose.rings >= 5 and abs(pose.width_m - target().plate_size_m[0]) < 0.02


def test_no_plate_gives_none() -> None:
    rng = np.random.default_rng(4)
    far = _plate_facing(2.0, 0.0)
    far[:3, 3] += np.array([0.0, 5.0, 0.0])  # out of the scanned sector
    assert plate_pose_from_cloud(_scan(far, rng), target(), T_CAM_LIDAR, rng=rng) is None
    with pytest.raises(ValueError, match=r"\(4, 4\).*\(3, 4\)"):
        plate_pose_from_cloud(_scan(_plate_facing(2.0, 0.0), rng), target(), np.eye(4)[:3], rng=rng)


def test_pose_track_interpolates_between_scans() -> None:
    a, b = _plate_facing(2.0, 0.0), _plate_facing(2.2, 10.0)
    poses = [PlatePose(b, 200_000_000, 8, 0.07, 0.55), PlatePose(a, 100_000_000, 8, 0.07, 0.55)]
    track = plate_pose_track(poses, max_gap_ns=150_000_000)  # any order
    mid = track.at(150_000_000)
    assert mid is not None
    expected = Transform.from_matrix(a).interpolate(Transform.from_matrix(b), 0.5).matrix
    assert np.allclose(mid.matrix, expected)
    before = track.at(50_000_000)  # before the first scan: its pose, within the gap
    assert before is not None and np.allclose(before.matrix, a)
    assert track.at(400_000_000) is None  # too far from any scan
    far_apart = plate_pose_track([poses[1], PlatePose(b, 600_000_000, 8, 0.07, 0.55)], max_gap_ns=150_000_000)
    assert far_apart.at(350_000_000) is None  # scans too far apart to interpolate, neither near enough
    assert reference_m_per_px(a, 400.0, target().plate_size_m) == pytest.approx(
        (a[:3, :3] @ [0.28, 0.35, 0] + a[:3, 3])[2] / 400.0
    )
