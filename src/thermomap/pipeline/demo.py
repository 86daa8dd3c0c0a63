"""``thermomap demo``: the whole chain on simulated data, scored against the ground truth.

Each stage writes its outputs under the demo folder and adds a row to the table printed at the end:
what the stage achieved, measured against the simulator's truth.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thermomap.errors import ThermomapError
from thermomap.geometry import Transform
from thermomap.io.calibration_file import read_calibration, read_intrinsics
from thermomap.pipeline.evaluate import score_mapping
from thermomap.pipeline.mapping import MapRunOptions, map_recording
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import (
    CalibrationOptions,
    IntrinsicsOptions,
    SceneOptions,
    simulate_calibration,
    simulate_intrinsics,
    simulate_scene,
)

__all__ = ["DemoRow", "run_demo"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoRow:
    stage: str
    result: str
    seconds: float


@dataclass
class DemoReport:
    out_dir: Path
    rows: list[DemoRow] = field(default_factory=list)

    def table(self) -> str:
        width = max(len(r.stage) for r in self.rows) if self.rows else 5
        lines = [f"{'stage':<{width}}  {'time':>6}  result", f"{'-' * width}  {'-' * 6}  {'-' * 40}"]
        lines += [f"{r.stage:<{width}}  {r.seconds:5.1f}s  {r.result}" for r in self.rows]
        return "\n".join(lines)


def run_demo(out_dir: Path, *, seed: int = 0, say: Callable[[str], None] = print) -> DemoReport:
    """Simulate, run every stage, and score each against the truth; outputs stay in ``out_dir``."""
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    report = DemoReport(out_dir)

    def stage(name: str, fn: Callable[[], str]) -> None:
        say(f"[demo] {name} ...")
        start = time.perf_counter()
        result = fn()
        report.rows.append(DemoRow(name, result, time.perf_counter() - start))
        say(f"[demo] {name}: {result}")

    def cli(*argv: str) -> None:
        from thermomap.cli.main import main

        code = main(["-q", *argv])
        if code != 0:
            raise ThermomapError(f"thermomap {argv[0]} failed with exit code {code}")

    # 1. Intrinsics of the thermal camera from a heated checkerboard.
    intr_dir = out_dir / "sim_intrinsics"
    intrinsics_yml = out_dir / "thermal_intrinsics.yml"

    def intrinsics() -> str:
        write_recording(simulate_intrinsics(IntrinsicsOptions(), seed), intr_dir)
        cli(
            "intrinsics",
            str(intr_dir / "intrinsics.bag"),
            "--target",
            str(intr_dir / "target.yml"),
            "--out",
            str(intrinsics_yml),
        )
        est, true = read_intrinsics(intrinsics_yml), read_intrinsics(intr_dir / "true_intrinsics.yml")
        return (
            f"fx {100 * (est.fx / true.fx - 1):+.3f} %, fy {100 * (est.fy / true.fy - 1):+.3f} %, "
            f"principal point off by {np.hypot(est.cx - true.cx, est.cy - true.cy):.2f} px"
        )

    stage("intrinsics (simulate + calibrate)", intrinsics)

    # 2. Acquisition of plate pairs, verification, extrinsic calibration.
    plate_dir = out_dir / "sim_plate"
    dataset_root = out_dir / "dataset"
    calibration_yml = out_dir / "calibration_file.yml"

    def acquire() -> str:
        write_recording(simulate_calibration("plate", CalibrationOptions(poses=12), seed), plate_dir)
        cli(
            "acquire",
            str(plate_dir / "plate.bag"),
            "--target",
            str(plate_dir / "target.yml"),
            "--intrinsics",
            str(intrinsics_yml),
            "--out",
            str(dataset_root),
        )
        dataset = next(p for p in sorted(dataset_root.iterdir()) if p.is_dir())
        import yaml

        manifest = yaml.safe_load((dataset / "dataset.yml").read_text())
        pairs = [p for p in manifest.get("pairs", []) if p.get("status", "valid") != "rejected"]
        synced = manifest.get("synchronised", [])
        moving = sum(
            1 for p in synced if p.get("status") == "rejected" and "moved" in str(p.get("reason", ""))
        )
        return (
            f"{len(pairs)} calibration pairs from 12 static poses ({len(synced)} synchronised cloud/image pairs, "
            f"{moving} rejected as moving) -> {dataset}"
        )

    stage("acquire (simulated plate)", acquire)

    def verify() -> str:
        dataset = next(p for p in sorted(dataset_root.iterdir()) if p.is_dir())
        cli("verify", str(dataset))
        return f"report {dataset / 'verify.html'}"

    stage("verify", verify)

    def calibrate() -> str:
        dataset = next(p for p in sorted(dataset_root.iterdir()) if p.is_dir())
        cli("calibrate", str(dataset), "--out", str(calibration_yml))
        est, true = read_calibration(calibration_yml), read_calibration(plate_dir / "true_calibration.yml")
        assert est.T_cam_lidar is not None and true.T_cam_lidar is not None
        T_est, T_true = Transform.from_matrix(est.T_cam_lidar), Transform.from_matrix(true.T_cam_lidar)
        return (
            f"rotation error {np.degrees(T_est.rotation_angle_to(T_true)):.3f} deg, "
            f"translation error {1000 * T_est.translation_distance_to(T_true):.1f} mm"
        )

    stage("calibrate (LiDAR -> camera)", calibrate)

    # 3. Mapping a room of known temperatures with the estimated calibration (same rig: same seed).
    scene_dir = out_dir / "sim_scene"

    def simulate() -> str:
        rec = simulate_scene(SceneOptions(), seed)
        write_recording(rec, scene_dir)
        return f"{len(rec.images)} images, {len(rec.clouds)} clouds -> {scene_dir}"

    stage("simulate scene", simulate)

    def mapping(calibration: Path, occlusion: bool, name: str) -> Callable[[], str]:
        def run() -> str:
            out = out_dir / name
            result = map_recording(
                scene_dir / "scene.bag", calibration, out, MapRunOptions(occlusion=occlusion, fuse=occlusion)
            )
            score = score_mapping(out, scene_dir)
            return (
                f"{100 * score.visible_within_half_k:.2f} % of visible points within 0.5 K "
                f"(median error {score.median_abs_error_k:.3f} K); "
                f"{100 * score.hidden_coloured:.1f} % of {score.hidden_points} parallax-hidden points coloured; "
                f"{result.frames} frames"
            )

        return run

    stage("map (estimated calibration, depth test)", mapping(calibration_yml, True, "map"))
    stage("map (true calibration, depth test)", mapping(scene_dir / "true_calibration.yml", True, "map_true"))
    stage(
        "map (true calibration, naive projection)",
        mapping(scene_dir / "true_calibration.yml", False, "map_naive"),
    )
    return report
