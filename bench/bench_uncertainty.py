"""What the per-point temperature σ adds to the mapping pass, and whether the health check keeps up.

1. The σ's share of the mapping pass: ``map_temperatures`` of the parallax room's scan (smokebot lens,
   640×480, ring mesh depth test) against ``temperature_sigma`` of its mapped points, CPU time (the
   machine is shared), best of 7; the target is at most 30 % on top.
2. The health check against the recording's real time: ``check_recording`` of a simulated ``scene``
   recording (2 stops, reading the bag included) against the time its pairs span.

Run with ``python -m bench uncertainty``.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from thermomap.camera import PinholeCamera
from thermomap.mapping import map_temperatures
from thermomap.mapping.uncertainty import temperature_sigma
from thermomap.pipeline.calibration import Calibration
from thermomap.pipeline.check import check_recording
from thermomap.pipeline.mapping import map_frame
from thermomap.sim.recording import write_recording
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar
from thermomap.sim.scenarios import SceneOptions, simulate_scene
from thermomap.testing.parallax_room import make_case, parallax_scene
from thermomap.types import PointCloud, ThermalFrame


def best_cpu(fn: Callable[[], Any], repeat: int = 7) -> float:
    best = math.inf
    for _ in range(repeat):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def part_sigma() -> None:
    rng = np.random.default_rng(1)
    T = random_T_cam_lidar(rng)
    camera = PinholeCamera(lens_intrinsics("smokebot"))
    case = make_case(rng, parallax_scene(), camera, T)
    C = np.diag([math.radians(0.1) ** 2] * 3 + [0.003**2] * 3)

    def mapping() -> Any:
        return map_temperatures(case.points_lidar, case.frame_k, camera, T, ring=case.ring)

    result = mapping()  # compiles the kernels
    mapped = np.isfinite(result.temperature_k)

    def sigma() -> Any:
        return temperature_sigma(
            case.points_lidar, result.uv, case.frame_k, camera, T, C, mapped=mapped, range_m=result.range_m
        )

    sigma()
    t_map, t_sigma = best_cpu(mapping), best_cpu(sigma)
    print(
        f"1. sigma of {int(mapped.sum())} mapped of {len(mapped)} points: mapping {1e3 * t_map:.1f} ms, "
        f"sigma {1e3 * t_sigma:.1f} ms CPU: +{100 * t_sigma / t_map:.0f} % (target <= 30 %)"
    )
    # the same through map_frame, as `thermomap map` and the ROS node run it (a mono16 frame, a cloud)
    cal = Calibration(camera.intrinsics, T, covariance=C)
    counts = np.round(case.frame_k / 0.01).astype(np.uint16)
    frame = ThermalFrame(counts, "mono16", 0, "thermal", 0.01)
    cloud = PointCloud(case.points_lidar, {"ring": case.ring}, 0, "velodyne")
    map_frame(cloud, frame, cal)
    t_plain = best_cpu(lambda: map_frame(cloud, frame, cal, uncertainty=None))
    t_with = best_cpu(lambda: map_frame(cloud, frame, cal))
    print(
        f"   map_frame without sigma {1e3 * t_plain:.1f} ms, with {1e3 * t_with:.1f} ms CPU: "
        f"+{100 * (t_with - t_plain) / t_plain:.0f} %"
    )


def part_check() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_recording(
            simulate_scene(SceneOptions(stops=2, hold_s=0.3, move_s=0.3), seed=7), Path(tmp) / "s"
        )
        start = time.perf_counter()
        result = check_recording(folder / "scene.bag", folder / "true_calibration.yml")
        wall = time.perf_counter() - start
    span = result.recording_s
    print(
        f"2. health check of {result.pairs} pairs spanning {span:.2f} s: {wall:.2f} s wall, "
        f"{span / wall:.2f}x real time (target >= 1x); {'consistent' if result.health.consistent else 'drifted'}"
    )


def main() -> None:
    part_sigma()
    part_check()


if __name__ == "__main__":
    main()
