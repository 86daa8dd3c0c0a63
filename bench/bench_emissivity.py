"""Emissivity correction: fits per second for a 640×480 frame over 60 views, against SciPy per pixel.

``python -m bench.bench_emissivity`` from the repository root (``--workers N``, default 2). The frame
is the synthetic plate of :mod:`thermomap.testing.emissivity_plate` seen close enough that every one of
the 307 200 pixels is on it (bare aluminium with duct-tape shapes, 60 views turning 0→70°, 30 mK NETD).

1. The whole pipeline on the whole frame: ``classify_materials`` then ``fit_constrained`` (shared
   ``T_amb``, shared ``n, k`` per material, per-pixel ``T_obj`` in closed form, thermal contact), wall
   and CPU time, and its accuracy.
2. The same per-pixel problem (``T_obj`` with the shared parameters fixed) solved pixel by pixel with
   ``scipy.optimize.least_squares`` (``method="lm"``, analytic Jacobian) on a sample, extrapolated.
3. The seed's per-pixel model ``{n, k, T_obj, T_amb}``: the batched Levenberg–Marquardt against
   ``least_squares`` per pixel, both on samples, extrapolated to the frame.

The goal: the whole frame in at most 5 s on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from thermomap.emissivity import (
    DIELECTRIC,
    METAL,
    FitOptions,
    classify_materials,
    fit_constrained,
    fit_per_pixel,
    plate_points,
    viewing_angles_from_poses,
)
from thermomap.emissivity.model import EmissivityTable, emissivity_and_gradient
from thermomap.emissivity.options import DEFAULT_PRIORS
from thermomap.emissivity.perpixel import PixelResiduals, starting_points
from thermomap.radiometry import (
    DEFAULT_CONSTANTS,
    apparent_temperature,
    directional_emissivity,
    signal_derivative,
    signal_from_temperature,
)
from thermomap.testing.emissivity_plate import (
    METAL_NK,
    T_AMB_K,
    TAPE_NK,
    pinhole,
    tape_mask,
    turning_plate_poses,
)

Array = npt.NDArray[np.float64]
WIDTH, HEIGHT, VIEWS = 640, 480, 60
GOAL_S = 5.0


def full_frame(rng: np.random.Generator) -> tuple[Array, Array, npt.NDArray[np.int8], Array]:
    """(F, H, W) apparent temperatures and angles, true labels and temperatures; the plate fills the frame."""
    camera = pinhole(WIDTH, HEIGHT)
    poses = turning_plate_poses(VIEWS, 70.0, distance_m=0.55)
    theta = viewing_angles_from_poses(camera, poses)
    X = plate_points(camera, poses[0])
    labels = np.where(tape_mask(X[..., 0], X[..., 1]), DIELECTRIC, METAL).astype(np.int8)
    truth = np.where(labels == METAL, 317.0, 316.0)
    n = np.where(labels == METAL, METAL_NK[0], TAPE_NK[0])
    k = np.where(labels == METAL, METAL_NK[1], TAPE_NK[1])
    apparent = np.empty_like(theta)
    for f in range(VIEWS):  # exact Fresnel, one view at a time
        eps = directional_emissivity(theta[f], n, k)
        apparent[f] = apparent_temperature(truth, T_AMB_K, eps) + rng.normal(0.0, 0.03, truth.shape)
    return apparent, theta, labels, truth


def timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, out


def scipy_closed_form_baseline(
    apparent: Array, theta: Array, labels: Array, result: Any, n_pixels: int
) -> float:
    """Seconds per pixel of ``least_squares`` on the per-pixel problem of stage 2 (T_obj only)."""
    c = DEFAULT_CONSTANTS
    T_amb = result.ambient_k
    S_amb = float(signal_from_temperature(T_amb, c))
    tables = {m.label: EmissivityTable.build(m.n, m.k) for m in result.materials}
    T = apparent.reshape(VIEWS, -1)
    th = theta.reshape(VIEWS, -1)
    lab = labels.reshape(-1)
    pixels = np.linspace(0, T.shape[1] - 1, n_pixels).astype(int)
    start = time.perf_counter()
    for p in pixels:
        eps = tables[int(lab[p])](th[:, p])
        S = signal_from_temperature(T[:, p], c)
        w = 1.0 / signal_derivative(T[:, p], c)

        def fun(x: Array, eps: Array = eps, S: Array = S, w: Array = w) -> Array:
            return np.asarray(w * (S - eps * signal_from_temperature(x[0], c) - (1 - eps) * S_amb))

        def jac(x: Array, eps: Array = eps, w: Array = w) -> Array:
            return np.asarray((-w * eps * signal_derivative(x[0], c))[:, None])

        least_squares(fun, [float(T[:, p].max())], jac=jac, method="lm")
    return (time.perf_counter() - start) / n_pixels


def per_pixel_model_timings(
    apparent: Array, theta: Array, labels: Array, workers: int
) -> tuple[float, float, float]:
    """Seconds per pixel of the seed's 4-parameter fit: batched LM, SciPy per pixel; and the batched metal accuracy."""
    T = apparent.reshape(VIEWS, -1)
    th = theta.reshape(VIEWS, -1)
    lab = labels.reshape(-1)
    sample = np.linspace(0, T.shape[1] - 1, 4000).astype(int)
    wall, _, base = timed(
        lambda: fit_per_pixel(
            T[:, sample], th[:, sample], lab[sample], ambient_guess_k=294.0, workers=workers
        )
    )
    batched = wall / sample.size
    few = sample[:: sample.size // 40][:40]
    fun_all = PixelResiduals(T[:, few].T.copy(), th[:, few].T.copy(), DEFAULT_CONSTANTS)
    x0 = starting_points(fun_all, lab[few], DEFAULT_PRIORS, 294.0, DEFAULT_CONSTANTS)
    c = DEFAULT_CONSTANTS
    start = time.perf_counter()
    for i in range(few.size):  # a lean single-pixel residual: the same model, no batching machinery
        cos_t, S_m, w = fun_all.cos_theta[i], fun_all.signal[i], fun_all.weight[i]

        def fun(x: Array, cos_t: Array = cos_t, S_m: Array = S_m, w: Array = w) -> Array:
            eps = emissivity_and_gradient(cos_t, np.exp(x[0]), np.exp(x[1]))[0]
            S_o, S_a = signal_from_temperature(x[2], c), signal_from_temperature(x[3], c)
            return np.asarray(w * (S_m - eps * S_o - (1.0 - eps) * S_a))

        def jac(x: Array, cos_t: Array = cos_t, w: Array = w) -> Array:
            n, k = np.exp(x[0]), np.exp(x[1])
            eps, dn, dk = emissivity_and_gradient(cos_t, n, k)
            S_o, S_a = signal_from_temperature(x[2], c), signal_from_temperature(x[3], c)
            dS_o, dS_a = signal_derivative(x[2], c), signal_derivative(x[3], c)
            delta = S_o - S_a
            return np.column_stack(
                [-w * delta * dn * n, -w * delta * dk * k, -w * eps * dS_o, -w * (1 - eps) * dS_a]
            )

        with np.errstate(all="ignore"):  # MINPACK's trial steps may run n, k to overflow
            least_squares(fun, x0[i], jac=jac, method="lm", max_nfev=200)
    scipy_per_px = (time.perf_counter() - start) / few.size
    metal = lab[sample] == METAL
    within = float(np.mean(np.abs(base.temperature_k[metal] - 317.0) <= 2.0))
    return batched, scipy_per_px, within


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv if argv is not None else [])
    rng = np.random.default_rng(317)
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    print(f"frame {WIDTH}×{HEIGHT} px, {VIEWS} views, workers {args.workers}, load average {load}")
    apparent, theta, labels, truth = full_frame(rng)
    P = WIDTH * HEIGHT

    wall_c, cpu_c, cls = timed(lambda: classify_materials(apparent, theta, netd_k=0.03, workers=args.workers))
    opts = FitOptions(contact_sigma_k=1.0)
    wall_f, cpu_f, res = timed(
        lambda: fit_constrained(apparent, theta, cls.labels, options=opts, workers=args.workers)
    )
    wall = wall_c + wall_f
    metal, tape = labels == METAL, labels == DIELECTRIC
    print(f"pipeline: classify {wall_c:.2f} s (cpu {cpu_c:.2f}), fit {wall_f:.2f} s (cpu {cpu_f:.2f})")
    print(
        f"  whole frame {wall:.2f} s = {P / wall:,.0f} fits/s; goal <= {GOAL_S:.0f} s: {'met' if wall <= GOAL_S else 'NOT met'}"
    )
    print(
        f"  labels right {np.mean(cls.labels == labels):.4f}; metal within 2 K {np.mean(np.abs(res.corrected_k[metal] - truth[metal]) <= 2):.3f}"
        f" (median error {np.nanmedian(res.corrected_k[metal] - truth[metal]):+.2f} K, sigma {np.nanmedian(res.sigma_k[metal]):.2f} K);"
        f" tape within 0.5 K {np.mean(np.abs(res.corrected_k[tape] - truth[tape]) <= 0.5):.3f}"
    )

    scipy_s = scipy_closed_form_baseline(apparent, theta, labels, res, 300)
    print(
        f"scipy least_squares, same per-pixel problem (T_obj only), 300 px: {1 / scipy_s:,.0f} fits/s"
        f" -> whole frame {scipy_s * P:.0f} s; pipeline is {scipy_s * P / wall:.0f}x faster"
    )
    batched_s, scipy4_s, within = per_pixel_model_timings(apparent, theta, labels, args.workers)
    print(
        f"seed's per-pixel model {{n, k, T_obj, T_amb}}: batched LM {1 / batched_s:,.0f} fits/s"
        f" (frame {batched_s * P:.0f} s), scipy per pixel {1 / scipy4_s:,.0f} fits/s (frame {scipy4_s * P:.0f} s),"
        f" ratio {scipy4_s / batched_s:.1f}x; metal within 2 K {within:.3f}"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
