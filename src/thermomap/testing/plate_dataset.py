"""A plate dataset folder written by hand in the documented format (``docs/acquisition.md``).

A small 64×48 camera, one plate plane per pair with 1 cm point noise in the LiDAR frame and its exact
camera-frame plane under a known ``T_cam_lidar``: what ``thermomap calibrate`` reads, with the truth known.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.camera import Intrinsics
from thermomap.geometry import Plane, Transform
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.targets import CheckerboardPattern, PlateTarget, target_to_dict
from thermomap.types import PointCloud, ThermalFrame

__all__ = ["CAMERA", "R_NOMINAL", "TARGET", "H", "W", "spread_planes", "write_plate_dataset"]

W, H = 64, 48
CAMERA = Intrinsics("pinhole", np.array([[80.0, 0, 31.5], [0, 80.0, 23.5], [0, 0, 1]]), np.zeros(5), W, H)
R_NOMINAL = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""LiDAR x forward / y left / z up -> camera x right / y down / z forward."""
TARGET = PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))

Planes = list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]


def spread_planes(rng: np.random.Generator, count: int) -> Planes:
    """``count`` (normal, centre) pairs 2-3.5 m ahead, each facing the LiDAR within about 0.3 rad."""
    out = []
    for _ in range(count):
        centre = np.array([rng.uniform(2.0, 3.5), rng.uniform(-1.0, 1.0), rng.uniform(-0.3, 0.5)])
        out.append((-centre / np.linalg.norm(centre) + rng.normal(0, 0.3, 3), centre))
    return out


def write_plate_dataset(
    root: Path,
    planes_lidar: Planes,
    T: Transform,
    rng: np.random.Generator,
    rejections: dict[str, int] | None = None,
) -> Path:
    """A dataset folder with one plate pair per (normal, centre) in the LiDAR frame, 1 cm point noise.

    ``rejections`` is the acquisition summary's count of frames left out, by reason (default: none).
    """
    for sub in ("pointclouds", "pattern_points", "raw_images"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    entries = []
    for k, (normal, centre) in enumerate(planes_lidar):
        pid = f"pose_{k:03d}"
        n = normal / np.linalg.norm(normal)
        basis = np.linalg.svd(n[None, :])[2][1:]
        points = centre + rng.uniform(-0.3, 0.3, (300, 2)) @ basis + rng.normal(0, 0.01, (300, 1)) * n
        write_cloud(root / f"pointclouds/{pid}_plane0.pcd", PointCloud(points))
        cam = Plane(n, float(n @ centre)).transformed(T)
        pattern = {"planes_cam": [{"plane": 0, "normal": cam.normal.tolist(), "distance_m": cam.distance}]}
        (root / f"pattern_points/{pid}.yml").write_text(yaml.safe_dump(pattern))
        write_image(root / f"raw_images/{pid}.png", ThermalFrame(np.full((H, W), 30000, np.uint16), "mono16"))
        entries.append(
            {
                "id": pid,
                "planes": [{"plane": 0, "file": f"pointclouds/{pid}_plane0.pcd", "points": 300}],
                "pattern_points": f"pattern_points/{pid}.yml",
                "raw_image": f"raw_images/{pid}.png",
            }
        )
    manifest: dict[str, Any] = {
        "format": "thermomap-dataset 1",
        "target": target_to_dict(TARGET),
        "intrinsics": {
            "model": "pinhole",
            "K": CAMERA.K.tolist(),
            "dist": [0.0] * 5,
            "width": W,
            "height": H,
        },
        "summary": {"rejections": dict(rejections or {})},
        "pairs": entries,
    }
    (root / "dataset.yml").write_text(yaml.safe_dump(manifest, sort_keys=False))
    return root
