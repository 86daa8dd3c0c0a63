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

from thermomap.acquisition.dataset import read_dataset
from thermomap.io.calibration_file import read_intrinsics
from thermomap.pipeline.acquire import acquire, save_dataset
from thermomap.pipeline.calibrate import calibrate, save_calibration
from thermomap.pipeline.calibration import Calibration
from thermomap.pipeline.emissivity import EmissivityRunOptions, correct_temperatures
from thermomap.pipeline.evaluate import score_mapping
from thermomap.pipeline.intrinsics import calibrate_intrinsics, save_intrinsics
from thermomap.pipeline.mapping import MapRunOptions, map_recording
from thermomap.pipeline.reflections import remove_reflections
from thermomap.pipeline.simulate import save_recording, simulate
from thermomap.pipeline.verify import verify, write_verify_report
from thermomap.sim.scenarios import SurfaceOptions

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

    # 1. Intrinsics of the thermal camera from a heated checkerboard.
    intr_dir = out_dir / "sim_intrinsics"
    intrinsics_yml = out_dir / "thermal_intrinsics.yml"

    def intrinsics_stage() -> str:
        save_recording(simulate("intrinsics", seed=seed), intr_dir)
        run = calibrate_intrinsics(intr_dir / "intrinsics.bag", intr_dir / "target.yml")
        save_intrinsics(run, intrinsics_yml)
        est, true = run.intrinsics, read_intrinsics(intr_dir / "true_intrinsics.yml")
        return (
            f"fx {100 * (est.fx / true.fx - 1):+.3f} %, fy {100 * (est.fy / true.fy - 1):+.3f} %, "
            f"principal point off by {np.hypot(est.cx - true.cx, est.cy - true.cy):.2f} px"
        )

    stage("intrinsics (simulate + calibrate)", intrinsics_stage)

    # 2. Acquisition of plate pairs, verification, extrinsic calibration.
    plate_dir = out_dir / "sim_plate"
    dataset_root = out_dir / "dataset"
    calibration_yml = out_dir / "calibration_file.yml"

    def acquire_stage() -> str:
        save_recording(simulate("plate", seed=seed, poses=12), plate_dir)
        acquisition = acquire(plate_dir / "plate.bag", plate_dir / "target.yml", intrinsics_yml)
        dataset = save_dataset(acquisition, dataset_root)
        moving = sum(1 for p in acquisition.pairs if p.status == "rejected" and "moved" in p.reason)
        return (
            f"{len(acquisition.poses)} calibration pairs from 12 static poses ({len(acquisition.pairs)} "
            f"synchronised cloud/image pairs, {moving} rejected as moving) -> {dataset}"
        )

    stage("acquire (simulated plate)", acquire_stage)

    def verify_stage() -> str:
        dataset = next(p for p in sorted(dataset_root.iterdir()) if p.is_dir())
        return f"report {write_verify_report(verify(dataset))}"

    stage("verify", verify_stage)

    def calibrate_stage() -> str:
        dataset = read_dataset(next(p for p in sorted(dataset_root.iterdir()) if p.is_dir()))
        estimated = calibrate(dataset)
        save_calibration(estimated, calibration_yml, dataset)
        T_est = estimated.extrinsic()
        T_true = Calibration.load(plate_dir / "true_calibration.yml").extrinsic()
        return (
            f"rotation error {np.degrees(T_est.rotation_angle_to(T_true)):.3f} deg, "
            f"translation error {1000 * T_est.translation_distance_to(T_true):.1f} mm"
        )

    stage("calibrate (LiDAR -> camera)", calibrate_stage)

    # 3. Mapping a room of known temperatures with the estimated calibration (same rig: same seed).
    scene_dir = out_dir / "sim_scene"

    def simulate_stage() -> str:
        rec = simulate("scene", seed=seed)
        save_recording(rec, scene_dir)
        return f"{len(rec.images)} images, {len(rec.clouds)} clouds -> {scene_dir}"

    stage("simulate scene", simulate_stage)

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

    # 4. Reflection removal on a heated marked plate seen from a moving camera, a hot can mirrored in it.
    refl_dir = out_dir / "sim_reflection"

    def reflections_stage() -> str:
        from thermomap.io.bags import BagReader
        from thermomap.io.images import read_image
        from thermomap.reflection.metrics import score_removal

        save_recording(simulate("reflection", seed=seed, frames=_REFLECTION_FRAMES), refl_dir)
        out = out_dir / "reflections"
        bag = refl_dir / "reflection.bag"
        remove_reflections(bag, refl_dir / "target.yml", out, calibration=calibration_yml)
        files = sorted((out / "corrected").glob("*.png"), key=lambda f: int(f.stem))
        corrected = np.stack([read_image(f).temperature_k() for f in files])
        with BagReader(bag) as reader:
            raw = np.stack([f.temperature_k() for f in reader.images()])
        truth = np.load(refl_dir / "ground_truth.npz")
        late = slice(_REFLECTION_WARM_UP, None)
        plate = np.isin(truth["material_id_images"][late], _PLATE_MATERIAL_IDS)
        score = score_removal(
            corrected[late],
            raw[late],
            truth["clean_k_images"][late],
            truth["reflection_mask_images"][late],
            plate,
        )
        return (
            f"{100 * score.reduction:.1f} % less RMS error inside the reflections ({score.raw_inside_k:.1f} K -> "
            f"{score.corrected_inside_k:.2f} K), {score.added_outside_k:.3f} K added outside "
            f"(frames {_REFLECTION_WARM_UP}-{len(files) - 1})"
        )

    stage("reflections (marked plate)", reflections_stage)

    # 5. Emissivity: bare metal and tape on a heated plate seen from 0 to 70 degrees.
    emis_dir = out_dir / "sim_emissivity"

    def emissivity_stage() -> str:
        import yaml
        from scipy.ndimage import binary_erosion

        from thermomap.emissivity import DIELECTRIC, METAL
        from thermomap.io.images import read_image

        options = SurfaceOptions(frames=_EMISSIVITY_FRAMES)
        save_recording(simulate("emissivity", seed=seed, frames=_EMISSIVITY_FRAMES), emis_dir)
        out = out_dir / "emissivity"
        correct_temperatures(
            emis_dir / "emissivity.bag",
            emis_dir / "target.yml",
            calibration_yml,
            out,
            EmissivityRunOptions(contact_sigma_k=1.0),
        )
        truth = np.load(emis_dir / "ground_truth.npz")
        info = yaml.safe_load((out / "summary.yml").read_text())
        ref = int(np.flatnonzero(truth["image_stamps_ns"] == info["frames"]["reference_stamp_ns"])[0])
        material = truth["material_id_images"][ref]
        metal = binary_erosion(material == _ID_ALUMINIUM, iterations=_EMISSIVITY_BORDER_PX)
        tape = binary_erosion(material == _ID_TAPE, iterations=_EMISSIVITY_BORDER_PX)
        labels = np.load(out / "materials.npy")
        corrected = read_image(out / "corrected_k.tiff").image
        scored = metal | tape
        right = np.mean(labels[scored] == np.where(metal, METAL, DIELECTRIC)[scored])
        metal_ok = np.mean(np.abs(corrected[metal] - options.plate_temperature_k) <= 2.0)
        tape_ok = np.mean(np.abs(corrected[tape] - options.tape_temperature_k) <= 0.5)
        raw_metal = info["classes"]["metal"]["apparent_k"]["median"]
        return (
            f"{100 * right:.1f} % of plate pixels classified right; metal within 2 K: {100 * metal_ok:.1f} % "
            f"(raw median {raw_metal:.1f} K for {options.plate_temperature_k:.0f} K), tape within 0.5 K: "
            f"{100 * tape_ok:.1f} % ({_EMISSIVITY_BORDER_PX} px from borders)"
        )

    stage("emissivity (metal + tape)", emissivity_stage)
    return report


_REFLECTION_FRAMES, _REFLECTION_WARM_UP = 48, 16
_PLATE_MATERIAL_IDS = (1, 4)  # the simulator's duct tape and bare aluminium
_ID_TAPE, _ID_ALUMINIUM = _PLATE_MATERIAL_IDS
_EMISSIVITY_FRAMES, _EMISSIVITY_BORDER_PX = 20, 3
