"""Acquisition throughput and what one pair per static pose buys, on simulated recordings and the acfr set.

Run ``python -m bench.bench_acquire [plate] [trihedron] [acfr]`` (or ``python -m bench acquire``: all).
For each simulated scenario (default poses: 8 plates, 5 trihedra; 1.0 s holds, 0.6 s moves) it reports

* bag throughput: synchronised scan/image pairs processed per second (wall and CPU), the ratio of the
  recording's duration to the processing time (> 1: faster than real time), the plane segmentation time
  per scan and the pattern detection time;
* the calibration against the truth with one pair per static pose (all its scans, the mean of its
  still images) and with one pair per scan (``--per-scan``), with the reported 1 σ.

On the acfr folder (``<repo>/../shared/data/acfr-vlp16`` or ``$THERMOMAP_DATA``) it reports the time per
snapshot pair and the calibration against the authors' 50-set mean, for both plate point choices.
Simulations are cached in ``$THERMOMAP_BENCH_CACHE`` (default: a temporary folder, rebuilt each run).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TypeVar

import numpy as np

from thermomap.acquisition import AcquireOptions, acquire, open_source
from thermomap.acquisition.results import Acquisition
from thermomap.acquisition.sources import BagSource, load_intrinsics
from thermomap.calib.dataset_solve import PosePlanes, calibrate_pairs, errors_to
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.io.calibration_file import read_calibration, read_intrinsics
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration
from thermomap.targets import load_target

T = TypeVar("T")
POSES = {"plate": 8, "trihedron": 5}
REPO = Path(__file__).resolve().parents[1]


def _pairs(acq: Acquisition) -> list[PosePlanes]:
    out = []
    for pose in acq.poses:
        planes = pose.view.planes_cam
        out.append(
            PosePlanes(
                pose.pair_id,
                np.stack([p.normal for p in planes]),
                np.array([p.distance for p in planes]),
                pose.points_lidar,
                normals_lidar=np.stack([p.normal for p in pose.planes_lidar]),
                distances_lidar_m=np.array([p.distance for p in pose.planes_lidar]),
            )
        )
    return out


def _simulated(kind: str, cache: Path) -> Path:
    folder = cache / f"{kind}_{POSES[kind]}"
    if not (folder / "ground_truth.yml").is_file():
        start = time.perf_counter()
        rec = simulate_calibration(kind, CalibrationOptions(poses=POSES[kind]), seed=1)
        write_recording(rec, folder, overwrite=True)
        print(f"   simulated {kind} ({POSES[kind]} poses) in {time.perf_counter() - start:.0f} s")
    return folder


def _timed(fn: Callable[[], T]) -> tuple[T, float, float]:
    """``fn()``, its wall time and its CPU time (this process), seconds."""
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn()
    return value, time.perf_counter() - wall, time.process_time() - cpu


def bench_scenario(kind: str, cache: Path) -> None:
    folder = _simulated(kind, cache)
    target = load_target(folder / "target.yml")
    intrinsics = read_intrinsics(folder / "true_intrinsics.yml")
    truth = read_calibration(folder / "true_calibration.yml").T_cam_lidar
    assert truth is not None
    T_true = Transform.from_matrix(truth)
    static_poses = POSES[kind]
    for aggregate in (True, False):
        source = BagSource(folder / f"{kind}.bag")
        options = AcquireOptions(aggregate=aggregate)
        acq, wall, cpu = _timed(partial(acquire, source, target, intrinsics, options))
        recording = acq.duration_ns / 1e9
        mode = "one pair per pose" if aggregate else "one pair per scan"
        print(f"   {kind}, {mode}: {acq.summary()}")
        print(
            f"     throughput {len(acq.pairs) / wall:.1f} synchronised pairs/s wall ({len(acq.pairs) / cpu:.1f}/s CPU), "
            f"{recording:.1f} s recording in {wall:.1f} s = {recording / wall:.2f}x real time "
            f"(CPU {recording / cpu:.2f}x); segmentation {1000 * acq.timings_s['segmentation_per_scan']:.0f} ms/scan, "
            f"detection and motion checks {acq.timings_s['detection']:.1f} s"
        )
        if aggregate:
            print(f"     static poses found: {len(acq.poses)} of {static_poses}")
        result = calibrate_pairs(_pairs(acq)).result
        rotation_deg, translation_m = errors_to(result.T_cam_lidar, T_true)
        sigma_rot = float(np.linalg.norm(result.std_rotation_deg))
        sigma_t = float(np.linalg.norm(result.std_translation_m))
        print(
            f"     calibration error {rotation_deg:.3f}° / {1000 * translation_m:.1f} mm; reported 1 σ "
            f"{sigma_rot:.3f}° / {1000 * sigma_t:.1f} mm (ratio {rotation_deg / sigma_rot:.1f}, "
            f"{translation_m / sigma_t:.1f}); point-to-plane RMS {1000 * result.rms_m:.1f} mm"
        )


def _acfr_dir() -> Path | None:
    root = os.environ.get("THERMOMAP_DATA")
    base = Path(root) if root else REPO.parent / "shared" / "data"
    folder = base / "acfr-vlp16"
    return folder if (folder / "pcd").is_dir() else None


def bench_acfr() -> None:
    data = _acfr_dir()
    if data is None:
        print("   acfr-vlp16 data not found; skipped")
        return
    target = load_target(REPO / "tests" / "targets" / "acfr_board.yml")
    intrinsics = load_intrinsics(data / "camera_info.yaml")
    authors = np.loadtxt(data / "calibration_quickstart.csv", delimiter=",", skiprows=1)
    roll, pitch, yaw = authors[:, :3].mean(axis=0)
    T_lidar_cam = Transform(rotation_from_rpy(roll, pitch, yaw), authors[:, 3:].mean(axis=0))
    for points in ("inner", "inliers"):
        source = open_source(data, cloud_suffix="_full")
        acq, wall, cpu = _timed(
            partial(acquire, source, target, intrinsics, AcquireOptions(plate_points=points))
        )
        calibration = calibrate_pairs(_pairs(acq), with_leave_one_out=True)
        result = calibration.result
        rotation_deg, _ = errors_to(result.T_cam_lidar, T_lidar_cam.inverse())
        dt = 1000 * (result.T_cam_lidar.inverse().t - T_lidar_cam.t)
        loo = calibration.loo
        assert loo is not None
        print(
            f"   acfr ({points} plate points): {len(acq.poses)}/20 boards found, {wall / len(acq.pairs):.2f} s per pair "
            f"({cpu / len(acq.pairs):.2f} s CPU; segmentation {1000 * acq.timings_s['segmentation_per_scan']:.0f} ms)"
        )
        print(
            f"     vs the authors' mean: {rotation_deg:.3f}°, camera position ({dt[0]:.1f}, {dt[1]:.1f}, {dt[2]:.1f}) mm "
            f"(|{math.hypot(*dt):.1f}| mm); RMS {1000 * result.rms_m:.1f} mm; 1 σ "
            f"({', '.join(f'{v:.2f}' for v in result.std_rotation_deg)})°, leave-one-out σ "
            f"({', '.join(f'{v:.2f}' for v in loo.std_rotation_deg)})°"
        )


def main(argv: list[str] | None = None) -> None:
    which = argv if argv else ["plate", "trihedron", "acfr"]
    cache_env = os.environ.get("THERMOMAP_BENCH_CACHE")
    with tempfile.TemporaryDirectory(prefix="bench_acquire_") as tmp:
        cache = Path(cache_env) if cache_env else Path(tmp)
        cache.mkdir(parents=True, exist_ok=True)
        for name in which:
            if name == "acfr":
                bench_acfr()
            else:
                bench_scenario(name, cache)


if __name__ == "__main__":
    main(sys.argv[1:])
