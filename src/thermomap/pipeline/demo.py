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

from thermomap.pipeline.evaluate import score_mapping
from thermomap.pipeline.mapping import MapRunOptions, map_recording
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import SceneOptions, simulate_scene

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

    scene_dir = out_dir / "sim_scene"

    def simulate() -> str:
        rec = simulate_scene(SceneOptions(), seed)
        write_recording(rec, scene_dir)
        return f"{len(rec.images)} images, {len(rec.clouds)} clouds -> {scene_dir}"

    stage("simulate scene", simulate)
    calibration = scene_dir / "true_calibration.yml"

    def mapping(occlusion: bool, name: str) -> Callable[[], str]:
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

    stage("map (true calibration, depth test)", mapping(True, "map"))
    stage("map (naive projection, for comparison)", mapping(False, "map_naive"))
    return report
