"""Extrinsic LiDAR→camera solver: speed against scipy, accuracy, and calibration of the reported sigmas.

``python -m bench.bench_extrinsic`` from the repository root. Three parts:

1. Solve time (initial guess + Levenberg–Marquardt) for 15 and 60 plate pairs and 15 trihedron pairs, against
   ``scipy.optimize.least_squares`` (``method="trf"``, 2-point numeric derivatives, the same residuals over the
   same left perturbation and the same Huber loss, measured in the same run). For a like-for-like objective the
   comparison runs both without plane weighting and without outlier rejection; the default solve is timed too.
2. Accuracy over 20 seeds with realistic single-frame noise (plates, trihedra).
3. The Monte-Carlo sweep: over 20 seeds, the RMS of the errors divided by the reported sigmas (two-level model)
   and by the naive iid sigmas.

The synthetic data come from :mod:`thermomap.testing.extrinsic_views`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from thermomap.calib import (
    ExtrinsicProblem,
    ExtrinsicResult,
    PlaneObservation,
    iid_covariance,
    initial_from_planes,
    initial_from_trihedron,
    refine_extrinsic,
)
from thermomap.geometry import Transform, so3_log
from thermomap.testing.extrinsic_views import (
    Noise,
    make_plate_observations,
    make_trihedron_observations,
    true_transform,
)

Array = npt.NDArray[np.float64]
SEEDS = 20
MC_NOISE = Noise(cam_tilt_rad=float(np.radians(0.3)), cam_offset_m=0.003)


def best_of(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    """Best CPU time of this process (``time.process_time``: the machine is shared) and the last result."""
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.process_time()
        out = fn()
        best = min(best, time.process_time() - start)
    return best, out


def initial(obs: list[PlaneObservation]) -> Transform:
    problem = ExtrinsicProblem.of(obs)
    return initial_from_trihedron(obs) if problem.planes_per_pair == 3 else initial_from_planes(obs)


def scipy_solve(obs: list[PlaneObservation], loss_scale_m: float = 0.02) -> Transform:
    """The baseline: the same residuals and loss, scipy's trust-region solver with numeric derivatives."""
    T0 = initial(obs)
    stacked = ExtrinsicProblem.of(obs).stacked

    def residuals(delta: Array) -> Array:
        return stacked.residuals(stacked.transformed(Transform.exp(delta) @ T0))

    sol = least_squares(
        residuals, np.zeros(6), method="trf", loss="huber", f_scale=loss_scale_m, x_scale="jac"
    )
    return Transform.exp(sol.x) @ T0


def ours(obs: list[PlaneObservation], **kwargs: Any) -> ExtrinsicResult:
    return refine_extrinsic(obs, initial(obs), **kwargs)


def timing() -> None:
    print("solve CPU time (initial + refinement), best of 3; 'ours default' is the GLS solve")
    print(
        f"  {'set':<16}{'points':>8}{'ours':>10}{'ours default':>14}{'scipy trf':>11}{'ratio':>8}  agreement"
    )
    same = {"pair_weighting": False, "reject_outliers": False}
    for kind, pairs in (("plate", 15), ("plate", 60), ("trihedron", 15)):
        rng = np.random.default_rng(pairs)
        T = true_transform(rng)
        make = make_plate_observations if kind == "plate" else make_trihedron_observations
        obs = make(rng, T, pairs, Noise())
        n = sum(o.num_points for o in obs)
        t_ours, res = best_of(lambda obs=obs: ours(obs, **same))
        t_default, _ = best_of(lambda obs=obs: ours(obs))
        t_scipy, T_scipy = best_of(lambda obs=obs: scipy_solve(obs))
        d_rot = np.degrees(res.T_cam_lidar.rotation_angle_to(T_scipy))
        d_t = res.T_cam_lidar.translation_distance_to(T_scipy)
        print(
            f"  {kind + f' × {pairs}':<16}{n:>8}{t_ours * 1e3:>8.1f}ms{t_default * 1e3:>12.1f}ms"
            f"{t_scipy * 1e3:>9.1f}ms{t_scipy / t_ours:>7.1f}×  {d_rot:.1e}°, {d_t:.1e} m"
        )


def accuracy() -> None:
    nz = Noise()
    print(
        f"accuracy over {SEEDS} seeds, single-frame noise: range {nz.range_m * 100:.1f} cm, camera tilt "
        f"{np.degrees(nz.cam_tilt_rad):.2f}°, offset {nz.cam_offset_m * 1e3:.1f} mm, {nz.outlier_fraction:.0%} strays"
    )
    for kind, plural in (("plate", "plates"), ("trihedron", "trihedra")):
        rot, trans, std_rot, std_t = [], [], [], []
        for seed in range(SEEDS):
            rng = np.random.default_rng(3000 + seed)
            T = true_transform(rng)
            make = make_plate_observations if kind == "plate" else make_trihedron_observations
            res = ExtrinsicResult.from_estimate(make(rng, T, 15, Noise()))
            rot.append(np.degrees(res.T_cam_lidar.rotation_angle_to(T)))
            trans.append(res.T_cam_lidar.translation_distance_to(T) * 1e3)
            std_rot.append(np.linalg.norm(res.std_rotation_deg))
            std_t.append(np.linalg.norm(res.std_translation_m) * 1e3)
        print(
            f"  15 {plural}: rotation error median {np.median(rot):.3f}° p90 {np.percentile(rot, 90):.3f}° "
            f"(reported σ total {np.median(std_rot):.3f}°); translation median {np.median(trans):.2f} mm "
            f"p90 {np.percentile(trans, 90):.2f} mm (reported σ total {np.median(std_t):.2f} mm)"
        )


def calibration_sweep() -> None:
    print(f"normalised errors over {SEEDS} seeds (RMS should be ≈ 1), camera noise tilt 0.3°, offset 3 mm")
    for kind, poses, plural in (
        ("plate", 15, "plates"),
        ("trihedron", 15, "trihedra"),
        ("plate", 8, "plates"),
    ):
        z_rot, z_t, z_naive = [], [], []
        for seed in range(SEEDS):
            rng = np.random.default_rng(4000 + seed)
            T = true_transform(rng)
            make = make_plate_observations if kind == "plate" else make_trihedron_observations
            res = ExtrinsicResult.from_estimate(make(rng, T, poses, MC_NOISE))
            est = res.T_cam_lidar
            phi = so3_log(est.R @ T.R.T)
            z_rot.append(phi / np.radians(res.std_rotation_deg))
            z_t.append((est.t - T.t) / res.std_translation_m)
            stacked = res.problem.stacked
            naive = iid_covariance(
                stacked.jacobian(stacked.transformed(est)), stacked.pair_weights(res.inliers), res.residuals_m
            )
            z_naive.append(phi / np.sqrt(np.diag(naive)[3:]))
        rms = [float(np.sqrt(np.mean(np.square(z)))) for z in (z_rot, z_t, z_naive)]
        print(
            f"  {poses:>2} {plural}: two-level rotation {rms[0]:.2f}, translation {rms[1]:.2f}; "
            f"naive iid rotation {rms[2]:.1f}"
        )


def main() -> None:
    timing()
    accuracy()
    calibration_sweep()


if __name__ == "__main__":
    main()
