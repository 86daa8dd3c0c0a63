"""Per-message latency of the thermal_mapping node's work, without a ROS master.

A full VLP-16 cloud (16 rings x 1800 columns, 360 degrees, 10 Hz) and a 640x480 mono16 frame (25 Hz)
go through what the node does per pair: decode the messages, map (library), colour, encode both
output clouds. The budget is 100 ms per cloud (10 Hz) plus 40 ms per image callback (25 Hz).
Wall and CPU time are reported (the machine may be shared).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "ros"))

import ros_fixtures as fx

from thermomap.io.ros_messages import encode_image, encode_pointcloud2, typestore_for
from thermomap.ros import MappingParams, MappingPipeline
from thermomap.ros.convert import cloud_from_genpy, image_from_genpy

_CLOUD_BUDGET_MS = 100.0


def _full_scan(rng: np.random.Generator) -> object:
    """A 360-degree scan: the wall cloud's front half and a mirrored copy behind."""
    front = fx.wall_cloud(fx.T0_NS, rng, n_azimuth=1800)
    back = front.points * np.array([-1.0, -1.0, 1.0])
    points = np.concatenate([front.points, back])
    fields = {k: np.concatenate([v, v]) for k, v in front.fields.items()}
    return encode_pointcloud2(fx.PointCloud(points, fields, front.stamp_ns, "velodyne"), typestore_for(1))


def main() -> None:
    rng = np.random.default_rng(0)
    store = typestore_for(1)
    cloud_msg = _full_scan(rng)
    image_msg = encode_image(fx.frame(0, fx.T0_NS), store)
    camera_T = fx.T_CAM_LIDAR
    from thermomap.camera import camera_from_intrinsics

    camera = camera_from_intrinsics(fx.intrinsics())
    n = cloud_from_genpy(cloud_msg).points.shape[0]
    print(f"cloud {n} points, image 640x480 mono16; budget {_CLOUD_BUDGET_MS:.0f} ms per cloud")
    for occlusion in (True, False):
        pipeline = MappingPipeline(camera, camera_T, MappingParams(occlusion=occlusion))
        pipeline.process(image_from_genpy(image_msg), cloud_from_genpy(cloud_msg))  # compile / warm up
        wall, cpu = [], []
        for _ in range(5):
            w0, c0 = time.perf_counter(), time.process_time()
            out = pipeline.process(image_from_genpy(image_msg), cloud_from_genpy(cloud_msg))
            encode_pointcloud2(out.rgb, store)
            encode_pointcloud2(out.intensity, store)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        med = 1e3 * float(np.median(wall))
        verdict = "keeps up" if med < _CLOUD_BUDGET_MS else "too slow for 10 Hz"
        print(
            f"occlusion={occlusion!s:5}: per cloud median {med:6.1f} ms wall, {1e3 * np.median(cpu):6.1f} ms CPU,"
            f" max {1e3 * max(wall):6.1f} ms ({verdict}); {out.result.counts['mapped']} points mapped"
        )
    w0 = time.perf_counter()
    for _ in range(50):
        image_from_genpy(image_msg)
    print(f"image decode: {1e3 * (time.perf_counter() - w0) / 50:.2f} ms per frame (budget 40 ms at 25 Hz)")


if __name__ == "__main__":
    main()
