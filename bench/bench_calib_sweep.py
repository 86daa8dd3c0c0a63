"""σ-honesty sweep of the extrinsic calibration through the whole simulator pipeline.

``python -m bench.bench_calib_sweep [--seeds 20] [--target plate|trihedron] [--poses 15] [--cache DIR]``

Per seed: ``simulate_calibration`` (the simulator's realistic noise, untouched) → ``acquire`` (one pair per
static pose) → ``write_dataset`` → ``read_dataset`` → ``calibrate_pairs``, i.e. what ``thermomap simulate``,
``thermomap acquire`` and ``thermomap calibrate`` do, as library calls. It prints per seed the rotation and
translation errors against the simulator's truth, the reported 1 σ and the errors divided by σ per axis; at the
end the RMS of error/σ per axis (honest: between 0.7 and 1.5) and the median errors. In the same run, as the
baseline, the naive estimate: unweighted Levenberg–Marquardt (every point counts once, linear loss, no
rejection) with its iid covariance ``σ² (JᵀJ)⁻¹``; and where the error comes from: the same solve with the
simulator's true camera planes (what remains is the LiDAR side's error) and with every LiDAR point moved along
its ray onto the true plane (what remains is the camera side's).

The acquired datasets are kept in ``--cache`` (default ``$THERMOMAP_BENCH_CACHE`` or a temporary folder), one
folder per target, pose count and seed, so that a re-run only re-calibrates. The simulator renders on all cores
(``thermomap.sim.parallel``); seeds run one after another. ``--keep-bags`` keeps the simulations as well
(about 0.3 GB per seed), so that deleting a seed's ``dataset/`` re-runs only the acquisition.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml

from thermomap.acquisition import AcquireOptions, acquire
from thermomap.acquisition.dataset import read_dataset, write_dataset
from thermomap.acquisition.sources import BagSource
from thermomap.calib import ExtrinsicResult, PlaneObservation, iid_covariance
from thermomap.calib.dataset_solve import calibrate_pairs
from thermomap.calib.uncertainty import translation_covariance
from thermomap.geometry import Transform, so3_log
from thermomap.io.calibration_file import read_calibration, read_intrinsics
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import CalibrationOptions, simulate_calibration
from thermomap.targets import load_target

Array = npt.NDArray[np.float64]
SEED_BASE = 100


@dataclass(frozen=True)
class Outcome:
    """One estimate against the truth: error vector, reported σ (rotation rad, translation m)."""

    rotation_rad: Array
    translation_m: Array
    std_rotation_rad: Array
    std_translation_m: Array

    @property
    def rotation_deg(self) -> float:
        return math.degrees(float(np.linalg.norm(self.rotation_rad)))

    @property
    def translation_mm(self) -> float:
        return 1000.0 * float(np.linalg.norm(self.translation_m))

    @property
    def z(self) -> Array:
        """(6,) errors over σ: rotation about the camera's x, y, z, then translation x, y, z."""
        return np.concatenate(
            [self.rotation_rad / self.std_rotation_rad, self.translation_m / self.std_translation_m]
        )


def _outcome(T: Transform, T_true: Transform, cov6: Array) -> Outcome:
    """Errors of ``T`` and σ from a (6, 6) covariance of the left perturbation ``(ρ, φ)``."""
    cov_t = translation_covariance(cov6, T.t)
    return Outcome(
        rotation_rad=so3_log(T.R @ T_true.R.T),
        translation_m=T.t - T_true.t,
        std_rotation_rad=np.sqrt(np.clip(np.diag(cov6)[3:], 1e-30, None)),
        std_translation_m=np.sqrt(np.clip(np.diag(cov_t), 1e-30, None)),
    )


def prepare(kind: str, seed: int, poses: int, cache: Path, keep_bags: bool = False) -> Path:
    """Simulate and acquire one seed (cached): the folder holding ``dataset/`` and ``true_calibration.yml``.

    With ``keep_bags`` the simulation stays in ``<folder>/sim`` and a missing dataset is re-acquired from it.
    """
    folder = cache / f"{kind}_{poses}_{seed}"
    if (folder / "dataset" / "dataset.yml").is_file():
        return folder
    cpu = time.process_time()
    wall = time.perf_counter()
    sim = folder / "sim"
    if not (sim / "ground_truth.yml").is_file():
        rec = simulate_calibration(kind, CalibrationOptions(poses=poses), seed=seed)
        write_recording(rec, sim, overwrite=True)
    target = load_target(sim / "target.yml")
    intrinsics = read_intrinsics(sim / "true_intrinsics.yml")
    source = BagSource(sim / f"{kind}.bag")
    acq = acquire(source, target, intrinsics, AcquireOptions())
    write_dataset(acq, folder, source, folder_name="dataset")
    for name in ("true_calibration.yml", "ground_truth.yml"):
        shutil.copy(sim / name, folder / name)
    if not keep_bags:
        shutil.rmtree(sim)
    print(
        f"   seed {seed}: simulated and acquired {len(acq.poses)} pairs in {time.perf_counter() - wall:.0f} s "
        f"wall ({time.process_time() - cpu:.0f} s CPU in this process)",
        flush=True,
    )
    return folder


def solve(folder: Path) -> tuple[Outcome, Outcome, float]:
    """The default calibration and the naive one of a prepared seed, and the default's CPU time (s)."""
    T_true = _truth(folder)
    dataset = read_dataset(folder / "dataset")
    pairs = [p.planes for p in dataset.usable_pairs]
    cpu = time.process_time()
    result = calibrate_pairs(pairs).result
    cpu = time.process_time() - cpu
    ours = _outcome(result.T_cam_lidar, T_true, result.covariance)
    obs = [o for p in pairs for o in p.observations()]
    naive = ExtrinsicResult.from_estimate(obs, loss="linear", pair_weighting=False, reject_outliers=False)
    stacked = naive.problem.stacked
    q = stacked.transformed(naive.T_cam_lidar)
    cov = iid_covariance(stacked.jacobian(q), np.ones(stacked.num_points), naive.residuals_m)
    return ours, _outcome(naive.T_cam_lidar, T_true, cov), cpu


def _true_planes(
    folder: Path, normals_cam: Array, distances_cam_m: Array
) -> list[tuple[Array, float, Array, float]]:
    """The simulator's camera and LiDAR planes closest to each estimated camera plane of a pair."""
    truth = yaml.safe_load((folder / "ground_truth.yml").read_text())
    best: list[tuple[Array, float, Array, float]] = []
    for n, d in zip(normals_cam, distances_cam_m, strict=True):
        candidates = [
            (np.array(c["normal"]), float(c["distance_m"]), np.array(lid["normal"]), float(lid["distance_m"]))
            for pose in truth["poses"]
            for c, lid in zip(pose["planes_cam"], pose["planes_lidar"], strict=True)
        ]
        best.append(min(candidates, key=lambda c: float(np.linalg.norm(c[0] - n)) + abs(c[1] - d)))
    return best


def components(folder: Path) -> tuple[Outcome, Outcome]:
    """Where the error comes from: the default solve with the true camera planes (LiDAR error only), and
    with every LiDAR point moved along its ray onto the true plane (camera-plane error only)."""
    T_true = _truth(folder)
    pairs = [p.planes for p in read_dataset(folder / "dataset").usable_pairs]
    true_cam, true_lidar = [], []
    for pair in pairs:
        for j, (n_c, d_c, n_l, d_l) in enumerate(
            _true_planes(folder, pair.normals_cam, pair.distances_cam_m)
        ):
            pts = pair.points_lidar[j]
            rays = pts / np.linalg.norm(pts, axis=1, keepdims=True)
            on_plane = rays * (d_l / (rays @ n_l))[:, None]
            s_m, s_rad = _sigma(pair.sigma_cam_m, j), _sigma(pair.sigma_cam_rad, j)
            true_cam.append(
                PlaneObservation(
                    n_c, d_c, pts, pair_id=pair.pair_id, plane_id=j, sigma_cam_m=s_m, sigma_cam_rad=s_rad
                )
            )
            true_lidar.append(
                PlaneObservation(
                    pair.normals_cam[j],
                    float(pair.distances_cam_m[j]),
                    on_plane,
                    pair_id=pair.pair_id,
                    plane_id=j,
                    sigma_cam_m=s_m,
                    sigma_cam_rad=s_rad,
                )
            )
    out = []
    for obs in (true_cam, true_lidar):
        res = ExtrinsicResult.from_estimate(obs)
        out.append(_outcome(res.T_cam_lidar, T_true, res.covariance))
    return out[0], out[1]


def _sigma(values: Array | None, j: int) -> float | None:
    return None if values is None or not (np.isfinite(values[j]) and values[j] > 0) else float(values[j])


def _truth(folder: Path) -> Transform:
    truth = read_calibration(folder / "true_calibration.yml").T_cam_lidar
    assert truth is not None
    return Transform.from_matrix(truth)


def _rms(values: list[Array]) -> Array:
    out: Array = np.sqrt(np.mean(np.square(np.array(values)), axis=0))
    return out


def _report(name: str, outcomes: list[Outcome]) -> None:
    z = _rms([o.z for o in outcomes])
    rot = [o.rotation_deg for o in outcomes]
    trans = [o.translation_mm for o in outcomes]
    s_rot = [math.degrees(float(np.linalg.norm(o.std_rotation_rad))) for o in outcomes]
    s_t = [1000.0 * float(np.linalg.norm(o.std_translation_m)) for o in outcomes]
    print(
        f"  {name:<8} RMS error/σ rotation ({z[0]:.2f}, {z[1]:.2f}, {z[2]:.2f}) translation "
        f"({z[3]:.2f}, {z[4]:.2f}, {z[5]:.2f}); all {float(np.sqrt(np.mean(z**2))):.2f}"
    )
    print(
        f"  {'':<8} error median {np.median(rot):.3f}° / {np.median(trans):.2f} mm, p90 "
        f"{np.percentile(rot, 90):.3f}° / {np.percentile(trans, 90):.2f} mm; reported σ median "
        f"{np.median(s_rot):.3f}° / {np.median(s_t):.2f} mm"
    )


def sweep(kind: str, seeds: int, poses: int, cache: Path, keep_bags: bool = False) -> None:
    print(
        f"{kind}, {poses} poses, seeds {SEED_BASE}..{SEED_BASE + seeds - 1}: simulate → acquire → calibrate",
        flush=True,
    )
    print(f"  {'seed':>4}  {'error':>17}  {'σ total':>17}  error/σ (rx ry rz tx ty tz)   naive error")
    ours, naive, lidar_only, camera_only = [], [], [], []
    cpu_total = 0.0
    for seed in range(SEED_BASE, SEED_BASE + seeds):
        folder = prepare(kind, seed, poses, cache, keep_bags)
        o, n, cpu = solve(folder)
        cpu_total += cpu
        ours.append(o)
        naive.append(n)
        lid, cam = components(folder)
        lidar_only.append(lid)
        camera_only.append(cam)
        s_rot = math.degrees(float(np.linalg.norm(o.std_rotation_rad)))
        s_t = 1000.0 * float(np.linalg.norm(o.std_translation_m))
        print(
            f"  {seed:>4}  {o.rotation_deg:.3f}° {o.translation_mm:5.2f} mm  {s_rot:.3f}° {s_t:5.2f} mm  "
            f"{' '.join(f'{v:+5.2f}' for v in o.z)}   {n.rotation_deg:.3f}° {n.translation_mm:5.2f} mm",
            flush=True,
        )
    _report("ours", ours)
    _report("naive", naive)
    print("  where the error comes from (default solve, the other side replaced by the truth):")
    _report("LiDAR", lidar_only)
    _report("camera", camera_only)
    print(f"  calibration CPU time {1000 * cpu_total / seeds:.0f} ms per seed (default solve)")


def _cache(arg: Path | None) -> Path:
    if arg is not None:
        return arg
    env = os.environ.get("THERMOMAP_BENCH_CACHE")
    return Path(env) if env else Path(tempfile.mkdtemp(prefix="thermomap_sweep_"))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m bench.bench_calib_sweep", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    parser.add_argument("--target", choices=("plate", "trihedron", "both"), default="both")
    parser.add_argument("--poses", type=int, default=15, help="static poses per seed (default 15)")
    parser.add_argument("--cache", type=Path, default=None, help="keep the acquired datasets here")
    parser.add_argument(
        "--keep-bags", action="store_true", help="keep the simulations too (re-acquire by deleting dataset/)"
    )
    args = parser.parse_args([] if argv is None else argv)
    cache = _cache(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    for kind in ("plate", "trihedron") if args.target == "both" else (args.target,):
        sweep(kind, args.seeds, args.poses, cache, args.keep_bags)


if __name__ == "__main__":
    main(sys.argv[1:])
