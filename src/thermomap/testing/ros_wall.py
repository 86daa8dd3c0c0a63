"""Synthetic recordings for the ROS tests: a wall seen by a VLP-16-like scanner and a thermal camera.

Every frame has a different temperature field (a gradient plus 1 K per frame), so pairing a cloud
with the wrong image changes every mapped temperature.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.camera.intrinsics import Intrinsics
from thermomap.io.bags import BagWriter
from thermomap.io.calibration_file import CalibrationFile, write_calibration
from thermomap.types import PointCloud, ThermalFrame

T0_NS = 100_000_000_000
IMAGE_PERIOD_NS = 40_000_000  # 25 Hz
CLOUD_PERIOD_NS = 100_000_000  # 10 Hz
CLOUD_OFFSET_NS = 5_000_000
WIDTH, HEIGHT = 640, 480

# LiDAR x forward, y left, z up  ->  camera x right, y down, z forward; camera 5 cm above, 8 cm left.
T_CAM_LIDAR = np.array(
    [[0.0, -1.0, 0.0, 0.08], [0.0, 0.0, -1.0, 0.05], [1.0, 0.0, 0.0, -0.02], [0.0, 0.0, 0.0, 1.0]]
)


def intrinsics() -> Intrinsics:
    """The thermal camera: 640×480 pixels, f = 500 px, mild barrel distortion."""
    K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
    return Intrinsics("pinhole", K, np.array([-0.05, 0.01, 0.0, 0.0, 0.0]), WIDTH, HEIGHT)


def wall_cloud(stamp_ns: int, rng: np.random.Generator, n_azimuth: int = 1800) -> PointCloud:
    """16 rings (−15°…15°) over ±90° azimuth hitting a wall at x = 4 m and a post in front of it."""
    elevation = np.deg2rad(np.arange(-15.0, 16.0, 2.0))
    azimuth = np.deg2rad(np.linspace(-90.0, 90.0, n_azimuth, endpoint=False))
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)
    with np.errstate(divide="ignore"):
        t = np.where(d[:, 0] > 0.05, 4.0 / d[:, 0], np.inf)
    post = np.abs(np.arctan2(d[:, 1], d[:, 0]) - 0.1) < 0.03  # a post 2 m away, hiding part of the wall
    t = np.where(post, 2.0 / np.maximum(d[:, 0], 1e-9), t)
    keep = np.isfinite(t) & (t < 30.0)
    points = (d * t[:, None])[keep] + rng.normal(0.0, 0.005, (int(keep.sum()), 3))
    ring = np.broadcast_to(np.arange(16, dtype=np.uint16)[:, None], el.shape).reshape(-1)[keep]
    fields: dict[str, npt.NDArray[Any]] = {
        "intensity": rng.uniform(0, 100, ring.size).astype(np.float32),
        "ring": ring.astype(np.uint16),
        "time": np.zeros(ring.size, dtype=np.float32),
    }
    return PointCloud(points, fields, stamp_ns, "velodyne")


def frame(index: int, stamp_ns: int) -> ThermalFrame:
    """mono16 counts (0.01 K each): 290 K + gradients + 1 K per frame index."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH]
    kelvin = 290.0 + 0.02 * u + 0.01 * v + 1.0 * index
    return ThermalFrame(np.rint(kelvin * 100.0).astype(np.uint16), "mono16", stamp_ns, "thermal_camera")


def write_wall_recording(folder: Path, duration_s: float, seed: int) -> tuple[Path, Path]:
    """Write ``wall.bag`` and ``calibration_file.yml`` into ``folder``; return both paths."""
    rng = np.random.default_rng(seed)
    bag_path, calib_path = folder / "wall.bag", folder / "calibration_file.yml"
    write_calibration(calib_path, CalibrationFile(intrinsics(), T_CAM_LIDAR))
    n_images = int(duration_s * 1e9 / IMAGE_PERIOD_NS)
    n_clouds = int((duration_s * 1e9 - CLOUD_OFFSET_NS) / CLOUD_PERIOD_NS)
    with BagWriter(bag_path) as bag:
        for i in range(n_images):
            stamp = T0_NS + i * IMAGE_PERIOD_NS
            bag.write_image("/camnode/image_raw", frame(i, stamp), receive_ns=stamp + 12_000_000)
        for k in range(n_clouds):
            stamp = T0_NS + CLOUD_OFFSET_NS + k * CLOUD_PERIOD_NS
            bag.write_cloud("/velodyne_points", wall_cloud(stamp, rng), receive_ns=stamp + 25_000_000)
    return bag_path, calib_path
