"""``thermomap demo``: the whole chain on simulated data, scored against the ground truth.

Each stage writes its outputs under the demo folder and adds a row to the table printed at the end:
what the stage achieved, measured against the simulator's truth. Each stage says what it is doing
(and, while it runs, how far it is, at most one line every few seconds); at the end the table, what
each number measures and links to the key pictures are saved as ``OUT/report.md`` and the simulated
bags (most of the disk use) are removed unless asked to keep them.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import textwrap
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from thermomap.acquisition.dataset import read_dataset
from thermomap.errors import InputError
from thermomap.io.calibration_file import read_intrinsics
from thermomap.limits import check_output_path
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

__all__ = [
    "DemoReport",
    "DemoRow",
    "StageProgress",
    "check_demo_out",
    "disk_bytes",
    "finish_demo",
    "remove_bags",
    "run_demo",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoRow:
    stage: str
    result: str
    seconds: float
    meaning: str = ""


# The key pictures of the demo folder, linked from report.md (missing ones are left out).
KEY_PICTURES: tuple[tuple[str, str], ...] = (
    ("intrinsics: checkerboard coverage and reprojection errors", "thermal_intrinsics*.png"),
    ("calibration: LiDAR points over the thermal image, coloured by range", "calibration_file_overlay_*.png"),
    ("mapping: mapped points over the thermal image (hidden points as x)", "map/overlay.png"),
    ("mapping: the coloured cloud from above and from the front", "map/cloud_view.png"),
    ("mapping without the depth test: the hidden points coloured too", "map_naive/overlay.png"),
    ("reflections: a frame before and after removal", "reflections/before_after.png"),
    ("emissivity: the materials found on the plate", "emissivity/materials.png"),
    ("emissivity: apparent and corrected temperatures", "emissivity/before_after.png"),
)


@dataclass
class DemoReport:
    out_dir: Path
    rows: list[DemoRow] = field(default_factory=list)
    disk_bytes: int | None = None
    removed_bag_bytes: int = 0
    kept_bags: bool = False

    def table(self, width: int = 120) -> str:
        """The rows as a text table whose lines stay within ``width`` characters (results wrapped)."""
        name_w = max(len(r.stage) for r in self.rows) if self.rows else 5
        indent = " " * (name_w + 10)
        result_w = max(width - len(indent), 30)
        lines = [f"{'stage':<{name_w}}  {'time':>6}  result", f"{'-' * name_w}  {'-' * 6}  {'-' * 40}"]
        for r in self.rows:
            glued = _UNIT.sub("\\1\u00a0\\2", r.result)  # a number and its unit stay on one line
            parts = [p.replace("\u00a0", " ") for p in textwrap.wrap(glued, result_w, break_on_hyphens=False)]
            parts = parts or [""]
            lines.append(f"{r.stage:<{name_w}}  {r.seconds:5.1f}s  {parts[0]}")
            lines += [indent + part for part in parts[1:]]
        return "\n".join(lines)

    def pictures(self) -> list[tuple[str, Path]]:
        """The key pictures present in the demo folder: ``(what it shows, path)``."""
        found = []
        for what, pattern in KEY_PICTURES:
            found += [(what, p) for p in sorted(self.out_dir.glob(pattern))]
        return found

    def markdown(self) -> str:
        """The report: the table, what each number measures, the disk use and links to the key pictures."""
        out = [
            "# thermomap demo",
            "",
            "Every stage on simulated data, scored against the simulator's truth.",
            "",
        ]
        out += ["| stage | time | result |", "|---|---:|---|"]
        out += [f"| {r.stage} | {r.seconds:.1f} s | {r.result.replace('|', '/')} |" for r in self.rows]
        out += ["", "## What the numbers measure", ""]
        out += [f"- **{r.stage}**: {r.meaning}" for r in self.rows if r.meaning]
        if self.disk_bytes is not None:
            removed = (
                "the simulated bags are kept (--keep-bags)"
                if self.kept_bags
                else f"the simulated bags ({_mb(self.removed_bag_bytes)}) were removed; "
                "`thermomap demo --keep-bags` keeps them"
            )
            out += ["", "## Disk use", "", f"{_mb(self.disk_bytes)} in this folder; {removed}."]
        pictures = self.pictures()
        if pictures:
            out += ["", "## Pictures", ""]
            last = ""
            for what, path in pictures:
                if what != last:
                    out += [f"### {what}", ""]
                    last = what
                rel = path.relative_to(self.out_dir).as_posix()
                out += [f"![{rel}]({rel})", ""]
        return "\n".join(out).rstrip() + "\n"

    def write_markdown(self) -> Path:
        """Write :meth:`markdown` to ``OUT/report.md`` (atomically) and return its path."""
        from thermomap.io.atomic import atomic_write_text

        path = self.out_dir / "report.md"
        atomic_write_text(path, self.markdown())
        return path


_UNIT = re.compile(r"(\d) (%|K|px|mm|deg|s)(?=\W|$)")


def _mb(n: int) -> str:
    return f"{n / 1e6:.0f} MB" if n >= 10e6 else f"{n / 1e6:.1f} MB"


def disk_bytes(folder: Path) -> int:
    """Bytes of the files under ``folder`` (symbolic links not followed)."""
    total = 0
    for root, _, files in os.walk(folder):
        for name in files:
            p = Path(root, name)
            if not p.is_symlink():
                total += p.stat().st_size
    return total


def remove_bags(folder: Path) -> int:
    """Remove the ROS 1 bags (``*.bag`` files) under ``folder``; return the bytes freed."""
    freed = 0
    for bag in sorted(folder.rglob("*.bag")):
        if bag.is_file() and not bag.is_symlink():
            freed += bag.stat().st_size
            bag.unlink()
    return freed


def finish_demo(report: DemoReport, *, keep_bags: bool = False, say: Callable[[str], None] = print) -> Path:
    """Remove the simulated bags (unless ``keep_bags``), measure the disk use and write ``report.md``."""
    report.kept_bags = keep_bags
    if not keep_bags:
        report.removed_bag_bytes = remove_bags(report.out_dir)
    report.disk_bytes = disk_bytes(report.out_dir)
    path = report.write_markdown()
    report.disk_bytes = disk_bytes(report.out_dir)
    kept = (
        "the simulated bags kept"
        if keep_bags
        else f"{_mb(report.removed_bag_bytes)} of simulated bags removed, --keep-bags keeps them"
    )
    say(f"[demo] {_mb(report.disk_bytes)} on disk in {report.out_dir} ({kept}); report: {path}")
    return path


class StageProgress:
    """What a stage is doing, said through ``say``: a line per step, and while a step runs a line at most
    every ``every_s`` seconds with the elapsed time (and the count of ``progress(done, total)``)."""

    def __init__(self, stage: str, say: Callable[[str], None], every_s: float = 10.0) -> None:
        self.stage, self._say, self.every_s = stage, say, every_s
        self._lock = threading.Lock()
        self._what, self._count = stage, ""
        self._start = self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> StageProgress:
        self._thread = threading.Thread(target=self._run, name="demo-progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def step(self, what: str) -> None:
        with self._lock:
            self._what, self._count = what, ""
            self._last = time.monotonic()
            self._say(f"[demo]   {what} ...")

    def progress(self, done: int, total: int) -> None:
        with self._lock:
            self._count = f" ({done}/{total})" if total else f" ({done} done)"

    def tick(self) -> None:
        """Say the elapsed time if nothing was said for ``every_s`` seconds."""
        with self._lock:
            now = time.monotonic()
            if now - self._last >= self.every_s:
                self._last = now
                self._say(f"[demo]   ... {self._what}{self._count}, {now - self._start:.0f} s")

    def _run(self) -> None:
        while not self._stop.wait(min(1.0, self.every_s)):
            self.tick()


def check_demo_out(out_dir: Path, *, overwrite: bool = False) -> None:
    """Refuse an ``out_dir`` that exists (unless ``overwrite``) or that is not a folder."""
    check_output_path(out_dir)
    if out_dir.exists() and not overwrite:
        raise InputError("exists already (use --overwrite to replace it)", out_dir)
    if overwrite and out_dir.exists() and not out_dir.is_dir():
        raise InputError("is not a folder; --overwrite replaces only an output folder", out_dir)


def run_demo(
    out_dir: Path,
    *,
    seed: int = 0,
    say: Callable[[str], None] = print,
    keep_bags: bool = False,
    every_s: float = 10.0,
    overwrite: bool = False,
) -> DemoReport:
    """Simulate, run every stage, and score each against the truth; outputs stay in ``out_dir``.

    ``say`` gets a line per stage and step, and while a step runs one at most every ``every_s`` seconds.
    At the end the simulated bags are removed (unless ``keep_bags``) and ``OUT/report.md`` is written.
    An existing ``out_dir`` is refused (:class:`InputError`) unless ``overwrite``, which replaces it.
    """
    check_demo_out(out_dir, overwrite=overwrite)
    if out_dir.exists():
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True)
    report = DemoReport(out_dir)
    current: list[StageProgress] = []

    def step(what: str) -> Callable[[int, int], None]:
        current[-1].step(what)
        return current[-1].progress

    def rel(path: Path) -> str:
        return str(path.relative_to(out_dir)) if path.is_relative_to(out_dir) else str(path)

    def stage(name: str, fn: Callable[[], str], meaning: str) -> None:
        say(f"[demo] {name} ...")
        start = time.perf_counter()
        with StageProgress(name, say, every_s) as progress:
            current.append(progress)
            result = fn()
        report.rows.append(DemoRow(name, result, time.perf_counter() - start, meaning))
        say(f"[demo] {name}: {result} ({time.perf_counter() - start:.0f} s)")

    # 1. Intrinsics of the thermal camera from a heated checkerboard.
    intr_dir = out_dir / "sim_intrinsics"
    intrinsics_yml = out_dir / "thermal_intrinsics.yml"

    def intrinsics_stage() -> str:
        tick = step("simulating a heated checkerboard seen by the thermal camera")
        save_recording(simulate("intrinsics", seed=seed, progress=tick), intr_dir)
        tick = step("detecting the checkerboard and calibrating the intrinsics")
        run = calibrate_intrinsics(intr_dir / "intrinsics.bag", intr_dir / "target.yml", progress=tick)
        save_intrinsics(run, intrinsics_yml)
        est, true = run.intrinsics, read_intrinsics(intr_dir / "true_intrinsics.yml")
        return (
            f"fx {100 * (est.fx / true.fx - 1):+.3f} %, fy {100 * (est.fy / true.fy - 1):+.3f} %, "
            f"principal point off by {np.hypot(est.cx - true.cx, est.cy - true.cy):.2f} px"
        )

    stage("intrinsics (simulate + calibrate)", intrinsics_stage, _MEANING["intrinsics"])

    # 2. Acquisition of plate pairs, verification, extrinsic calibration.
    plate_dir = out_dir / "sim_plate"
    dataset_root = out_dir / "dataset"
    calibration_yml = out_dir / "calibration_file.yml"

    def acquire_stage() -> str:
        tick = step("simulating a recording of a heated plate in 12 static poses")
        save_recording(simulate("plate", seed=seed, poses=12, progress=tick), plate_dir)
        tick = step("finding the plate in the clouds and images, keeping the still poses")
        acquisition = acquire(
            plate_dir / "plate.bag", plate_dir / "target.yml", intrinsics_yml, progress=tick
        )
        dataset = save_dataset(acquisition, dataset_root)
        moving = sum(1 for p in acquisition.pairs if p.status == "rejected" and "moved" in p.reason)
        return (
            f"{len(acquisition.poses)} calibration pairs from 12 static poses ({len(acquisition.pairs)} "
            f"synchronised cloud/image pairs, {moving} rejected as moving) -> {rel(dataset)}"
        )

    stage("acquire (simulated plate)", acquire_stage, _MEANING["acquire"])

    def verify_stage() -> str:
        dataset = next(p for p in sorted(dataset_root.iterdir()) if p.is_dir())
        step("checking every calibration pair and writing the verify report")
        return f"report {rel(write_verify_report(verify(dataset)))}"

    stage("verify", verify_stage, _MEANING["verify"])

    def calibrate_stage() -> str:
        dataset = read_dataset(next(p for p in sorted(dataset_root.iterdir()) if p.is_dir()))
        step("solving the LiDAR -> camera extrinsic from the plate pairs")
        estimated = calibrate(dataset)
        step("writing the calibration file and the overlays")
        save_calibration(estimated, calibration_yml, dataset)
        T_est = estimated.extrinsic()
        T_true = Calibration.load(plate_dir / "true_calibration.yml").extrinsic()
        return (
            f"rotation error {np.degrees(T_est.rotation_angle_to(T_true)):.3f} deg, "
            f"translation error {1000 * T_est.translation_distance_to(T_true):.1f} mm"
        )

    stage("calibrate (LiDAR -> camera)", calibrate_stage, _MEANING["calibrate"])

    # 3. Mapping a room of known temperatures with the estimated calibration (same rig: same seed).
    scene_dir = out_dir / "sim_scene"

    def simulate_stage() -> str:
        tick = step("simulating a room of known temperatures seen by the moving rig")
        rec = simulate("scene", seed=seed, progress=tick)
        step("writing the scene's bag")
        save_recording(rec, scene_dir)
        return f"{len(rec.images)} images, {len(rec.clouds)} clouds -> {rel(scene_dir)}"

    stage("simulate scene", simulate_stage, _MEANING["scene"])

    def mapping(calibration: Path, occlusion: bool, name: str) -> Callable[[], str]:
        def run() -> str:
            out = out_dir / name
            tick = step(f"colouring every scan with the thermal images -> {name}")
            result = map_recording(
                scene_dir / "scene.bag",
                calibration,
                out,
                MapRunOptions(occlusion=occlusion, fuse=occlusion),
                progress=tick,
            )
            step("scoring the mapped temperatures against the truth")
            score = score_mapping(out, scene_dir)
            return (
                f"{100 * score.visible_within_half_k:.2f} % of visible points within 0.5 K "
                f"(median error {score.median_abs_error_k:.3f} K); "
                f"{100 * score.hidden_coloured:.1f} % of {score.hidden_points} parallax-hidden points coloured; "
                f"{result.frames} frames"
            )

        return run

    stage("map (estimated calibration, depth test)", mapping(calibration_yml, True, "map"), _MEANING["map"])
    stage(
        "map (true calibration, depth test)",
        mapping(scene_dir / "true_calibration.yml", True, "map_true"),
        _MEANING["map_true"],
    )
    stage(
        "map (true calibration, naive projection)",
        mapping(scene_dir / "true_calibration.yml", False, "map_naive"),
        _MEANING["map_naive"],
    )

    # 4. Reflection removal on a heated marked plate seen from a moving camera, a hot can mirrored in it.
    refl_dir = out_dir / "sim_reflection"

    def reflections_stage() -> str:
        from thermomap.io.bags import BagReader
        from thermomap.io.images import read_image
        from thermomap.reflection.metrics import score_removal

        tick = step("simulating a heated marked plate with a hot can mirrored in it")
        save_recording(simulate("reflection", seed=seed, frames=_REFLECTION_FRAMES, progress=tick), refl_dir)
        out = out_dir / "reflections"
        bag = refl_dir / "reflection.bag"
        tick = step("removing the moving reflection frame by frame")
        remove_reflections(bag, refl_dir / "target.yml", out, calibration=calibration_yml, progress=tick)
        step("scoring the corrected frames against the truth")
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

    stage("reflections (marked plate)", reflections_stage, _MEANING["reflections"])

    # 5. Emissivity: bare metal and tape on a heated plate seen from 0 to 70 degrees.
    emis_dir = out_dir / "sim_emissivity"

    def emissivity_stage() -> str:
        import yaml
        from scipy.ndimage import binary_erosion

        from thermomap.emissivity import DIELECTRIC, METAL
        from thermomap.io.images import read_image

        options = SurfaceOptions(frames=_EMISSIVITY_FRAMES)
        tick = step("simulating a plate of bare metal and tape seen from 0 to 70 degrees")
        save_recording(simulate("emissivity", seed=seed, frames=_EMISSIVITY_FRAMES, progress=tick), emis_dir)
        out = out_dir / "emissivity"
        step("classifying the materials and correcting their temperatures")
        correct_temperatures(
            emis_dir / "emissivity.bag",
            emis_dir / "target.yml",
            calibration_yml,
            out,
            EmissivityRunOptions(),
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

    stage("emissivity (metal + tape)", emissivity_stage, _MEANING["emissivity"])
    finish_demo(report, keep_bags=keep_bags, say=say)
    return report


_REFLECTION_FRAMES, _REFLECTION_WARM_UP = 48, 16
_PLATE_MATERIAL_IDS = (1, 4)  # the simulator's duct tape and bare aluminium
_ID_TAPE, _ID_ALUMINIUM = _PLATE_MATERIAL_IDS
_EMISSIVITY_FRAMES, _EMISSIVITY_BORDER_PX = 20, 3

# One sentence per stage for report.md: what the stage's numbers measure.
_HIDDEN = (
    "the naive projection (no depth test) scores a little higher on it because it also colours the points "
    "hidden from the camera by parallax, which the depth test rightly leaves without a temperature: the "
    "hidden-points column (the share of them coloured, each with a wrong temperature) is the one to read"
)
_MEANING = {
    "intrinsics": "The estimated focal lengths fx and fy of the thermal camera relative to the simulator's true "
    "ones (in %), and the distance between the estimated and the true principal point (in pixels).",
    "acquire": "How many of the 12 static poses of the heated plate became calibration pairs (a LiDAR scan "
    "and a thermal image of the plate, both still), out of the synchronised cloud/image pairs found.",
    "verify": "No score: verify checks every calibration pair (plate found in the scan and the image, "
    "consistent geometry) and writes an HTML report to look at before calibrating.",
    "calibrate": "The angle (degrees) and distance (millimetres) between the estimated LiDAR -> camera "
    "transform and the simulator's true one.",
    "scene": "No score: the simulated room of known temperatures that the three mapping rows colour.",
    "map": "The share of the LiDAR points the camera sees whose mapped temperature is within 0.5 K of "
    "the truth, with the estimated calibration and the depth test; " + _HIDDEN + ".",
    "map_true": "The same with the true calibration: the gap to the row above is the cost of the "
    "calibration's error.",
    "map_naive": "The same with the true calibration and no depth test: every hidden point gets the "
    "temperature of the surface in front of it, which lifts the share within 0.5 K a little; the "
    "hidden-points column shows the error the depth test avoids.",
    "reflections": "How much the RMS temperature error inside the moving reflection drops after "
    "removal (in %, and in kelvin), and how much error the removal adds outside the reflection.",
    "emissivity": "The share of the plate's pixels classified as the right material (bare metal or tape), "
    "then the shares of metal within 2 K and of tape within 0.5 K of their true temperatures after "
    "correction (the raw metal reads far too cold: its emissivity is low).",
}
