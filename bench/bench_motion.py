"""Motion compensation: what deskewing costs per cloud, beside the mapping of that cloud (same run).

``python -m bench motion``. A VLP-16 sweep (28 800 points, 1800 column times over 100 ms) on a trajectory
sampled at 50 Hz; deskewed to an image 30 ms after the sweep's middle. The baseline is the mapping of the
same cloud with the depth test (:func:`thermomap.mapping.map_temperatures`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from thermomap.camera import PinholeCamera
from thermomap.geometry import PoseTrack, Transform, so3_exp
from thermomap.mapping import map_temperatures
from thermomap.mapping.motion import deskew
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar

T0 = 1_700_000_000_000_000_000


def best_of(fn: Callable[[], Any], repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    n_columns, n_rings = 1800, 16
    azimuth = np.repeat(np.linspace(0, 2 * np.pi, n_columns, endpoint=False), n_rings)
    elevation = np.tile(np.radians(np.linspace(-15, 15, n_rings)), n_columns)
    r = rng.uniform(2.0, 8.0, azimuth.size)
    points = np.column_stack(
        [
            r * np.cos(elevation) * np.cos(azimuth),
            -r * np.cos(elevation) * np.sin(azimuth),
            r * np.sin(elevation),
        ]
    )
    ring = np.tile(np.arange(n_rings, dtype=np.uint16), n_columns)
    times = (
        T0
        + np.repeat(np.arange(n_columns) * 55_555, n_rings)
        + np.tile(np.arange(n_rings) * 2_304, n_columns)
    )
    stamps = T0 - 100_000_000 + np.arange(20) * 20_000_000
    track = PoseTrack.from_samples(
        stamps,
        [Transform(so3_exp([0.0, 0.0, 0.5 * (s - T0) / 1e9]), [(s - T0) / 1e9, 0.0, 0.0]) for s in stamps],
    )
    reference = T0 + 80_000_000
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    T = random_T_cam_lidar(np.random.default_rng(1))
    frame = np.full((camera.height, camera.width), 300.0)
    deskew(points, times, track, reference)  # warm-up
    map_temperatures(points, frame, camera, T, ring=ring)
    t_deskew = best_of(lambda: deskew(points, times, track, reference))
    t_map = best_of(lambda: map_temperatures(points, frame, camera, T, ring=ring))
    n = points.shape[0]
    print(f"deskew of a {n}-point sweep ({n_columns} column times): {1e3 * t_deskew:.2f} ms")
    print(f"mapping the same cloud with the depth test (baseline): {1e3 * t_map:.2f} ms")
    print(f"ratio deskew / mapping: {t_deskew / t_map:.2f}")


if __name__ == "__main__":
    main()
