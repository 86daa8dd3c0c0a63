"""Temperature mapping: per-point throughput on one core, per-frame latency, and the acceptance numbers.

``python -m bench.bench_mapping`` from the repository root. Three parts:

1. The per-point path (LiDAR → camera transform, projection with the smokebot lens' 5-coefficient distortion,
   depth test against a z-buffer, bilinear lookup in kelvin: :func:`thermomap.mapping.lookup_temperatures`)
   on 1 M and 10 M points, in points per second on one core, for the compiled kernels and the NumPy path.
   Baseline in the same run: ``cv2.projectPoints`` (same lens; its Python binding always computes the
   2×15 Jacobian too) followed by a nearest-pixel lookup, without a depth test. The points are the
   frame's scan points that fall in the image, resampled with 1 cm noise and kept in scan order (as a
   driver or an accumulated map delivers them; shuffled, the random image reads cost about 2×). The
   z-buffer is built once per frame from the frame's VLP-16 scan and is timed in part 2. Rates are
   points per second of *process CPU time* (one thread), which on a shared machine is the per-core
   figure; wall-clock rates are printed too.
   The compiled pass alone (:func:`thermomap.mapping._kernels.per_point.map_points_kernel` into output arrays
   reused across runs, as a streaming caller would) is printed as well: fresh output arrays cost their
   page faults (~3 ms per 1 M points here), which the API call pays on every run. Also measured: float32
   points (what a VLP-16 driver delivers; read as they are, no widened copy); the per-frame texel table
   (``backends.map_points(texels=...)``: one 64-byte record per reading instead of four pixels and a
   depth value; its build is timed apart and added back in), in scan order and with the points
   shuffled; and how long writing the 26 bytes of outputs per point alone takes on this core.
   The lean path (``backends.map_points_lean``: float32 arithmetic and reads, float32 kelvin + uint8 code
   out, 5 bytes per point) is timed the same way: its pass alone into reused outputs, the per-frame
   float32 copies (``backends.lean_frame``) timed apart and then amortised over the N points, and the
   API call ``lookup_temperatures_lean`` (fresh outputs, frame copies included); with its distance to
   the float64 path in the same run and its cost per stage (cumulative, on the 1 M points).
2. One whole frame (ring mesh, silhouettes, z-buffer, lookup), milliseconds: the simulated room's VLP-16
   scan (0.2° azimuth steps, 28 800 points) and the ROS node's cloud shape (``bench/bench_ros.py``: a
   360° 16-ring scan of 52 632 points, ~10 500 of them in the camera's view).
3. The issue's numbers on the simulated room (:mod:`thermomap.testing.parallax_room`), with and without the
   occlusion handling, over three rig draws.

Thread pools are limited to one thread before NumPy loads (numba's loops here are serial anyway).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from thermomap.camera import PinholeCamera  # noqa: E402
from thermomap.geometry import Transform  # noqa: E402
from thermomap.mapping import (  # noqa: E402
    OcclusionConfig,
    lookup_temperatures,
    lookup_temperatures_lean,
    map_temperatures,
    scan_depth_image,
)
from thermomap.mapping._kernels import bilinear, lean, lens, per_point, texel  # noqa: E402
from thermomap.mapping._kernels.jit import HAVE_NUMBA  # noqa: E402
from thermomap.mapping.backends import (  # noqa: E402
    LEAN_CODES,
    Backend,
    LeanFrame,
    _camera_vector,
    _lookup_arguments,
    lean_codes,
    lean_frame,
    map_points,
    map_points_lean,
    texel_table,
)
from thermomap.sim.rig import lens_intrinsics, random_T_cam_lidar  # noqa: E402
from thermomap.testing import ros_wall  # noqa: E402
from thermomap.testing.parallax_room import ParallaxCase, make_case, parallax_scene  # noqa: E402

Array = npt.NDArray[np.float64]
PointsArray = npt.NDArray[np.float64] | npt.NDArray[np.float32]
GOAL_POINTS_PER_S = 100e6


def best_of(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def _frame(seed: int = 1) -> ParallaxCase:
    rng = np.random.default_rng(seed)
    return make_case(
        rng, parallax_scene(), PinholeCamera(lens_intrinsics("smokebot")), random_T_cam_lidar(rng)
    )


def _zbuffer(case: ParallaxCase, backend: Backend) -> Array:
    """The frame's z-buffer, as map_temperatures builds it (ring mesh + image-guided silhouettes)."""
    return scan_depth_image(
        case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar, ring=case.ring, backend=backend
    )


def _query_points(case: ParallaxCase, n: int, rng: np.random.Generator) -> Array:
    """n points on the scene's surfaces in the camera's view, in scan order (see the module notes)."""
    source = case.points_lidar[case.in_image]
    pick = np.sort(rng.integers(0, source.shape[0], n))
    out: Array = source[pick] + rng.normal(0.0, 0.01, (n, 3))
    return out


def cpu_rate(fn: Callable[[], Any], n: int, repeat: int = 3) -> tuple[float, float, Any]:
    """Best points per second over ``repeat`` runs, by process CPU time and by wall-clock time."""
    best_cpu, best_wall, out = 0.0, 0.0, None
    for _ in range(repeat):
        cpu, wall = time.process_time(), time.perf_counter()
        out = fn()
        best_cpu = max(best_cpu, n / (time.process_time() - cpu))
        best_wall = max(best_wall, n / (time.perf_counter() - wall))
    return best_cpu, best_wall, out


def _per_point_path(points: PointsArray, case: ParallaxCase, zbuf: Array, backend: Backend) -> Array:
    result = lookup_temperatures(points, case.frame_k, case.camera, case.T_cam_lidar, zbuf, backend=backend)
    return result.temperature_k


def _opencv_baseline(points: Array, case: ParallaxCase) -> Array:
    """cv2.projectPoints with the same lens and extrinsic, then the nearest pixel; no depth test."""
    intr = case.camera.intrinsics
    rvec, _ = cv2.Rodrigues(case.T_cam_lidar.R)
    uv, _ = cv2.projectPoints(points, rvec, case.T_cam_lidar.t, intr.K, intr.dist)
    uv = uv.reshape(-1, 2)
    col = np.rint(uv[:, 0]).astype(np.intp)
    row = np.rint(uv[:, 1]).astype(np.intp)
    inside = (col >= 0) & (col < intr.width) & (row >= 0) & (row < intr.height)
    out = np.full(points.shape[0], np.nan)
    out[inside] = case.frame_k[row[inside], col[inside]]
    return out


def _kernel_pass_rate(
    points: PointsArray, case: ParallaxCase, zbuf: Array, table: Array | None = None
) -> float:
    """Points per CPU second of the fused compiled pass alone, into output arrays reused across runs.

    With ``table``: the texel pass (:func:`thermomap.mapping._kernels.texel.map_points_texel_kernel`) reading
    that per-frame table, built beforehand (its build is timed apart).
    """
    n = points.shape[0]
    outputs = (np.empty((n, 2)), np.empty(n, np.int8), np.empty(n), np.empty(n, bool))
    model = lens.MODEL_PINHOLE
    cam = _camera_vector(case.camera, case.T_cam_lidar)
    if table is None:
        arguments = _lookup_arguments(case.frame_k, zbuf, OcclusionConfig())
        run = partial(per_point.map_points_kernel, model, cam, points, *arguments, outputs)
    else:
        height, width = case.frame_k.shape
        cfg = OcclusionConfig()
        noise, rel = float(cfg.tolerance_m(0.0)), cfg.relative_tolerance
        run = partial(
            texel.map_points_texel_kernel,
            model,
            cam,
            points,
            table,
            (width, height),
            (True, False, noise, rel),
        )
        run = partial(run, outputs)
    run()  # compile this dtype's specialisation (or load it from the cache)
    rate, _, _ = cpu_rate(run, n, repeat=5)
    return rate


def _lean_pass_rate(points: PointsArray, case: ParallaxCase, frame: LeanFrame) -> float:
    """Points per CPU second of the lean pass alone (frame copies built beforehand), into reused outputs."""
    n = points.shape[0]
    out = (np.empty(n, np.float32), np.empty(n, np.uint8))
    run = partial(map_points_lean, points, case.camera, case.T_cam_lidar, frame, out=out)
    run()
    rate, _, _ = cpu_rate(run, n, repeat=7)
    return rate


def _lean_frame_ms(case: ParallaxCase, zbuf: Array) -> tuple[float, LeanFrame]:
    """Best CPU milliseconds to build the frame's float32 copies (image, depth-test values), and them."""
    build = partial(lean_frame, case.frame_k, zbuf, None)
    build()
    rate, _, frame = cpu_rate(build, 1, repeat=7)
    return 1e3 / rate, frame


def _lean_stage_ns(points: PointsArray, case: ParallaxCase, frame: LeanFrame) -> list[float] | None:
    """CPU ns per point of the lean pass cut after each stage (planar copy, projection, gather, mix + write)."""
    if not HAVE_NUMBA:
        return None
    import numba

    block = lean.LEAN_BLOCK

    @numba.njit(cache=False)
    def upto(
        stage: int, cam: Any, pts: Any, img2: Any, zb2: Any, noise: Any, rel: Any, t: Any, c: Any
    ) -> None:
        n = pts.shape[0]
        width = img2.shape[1]
        flat, img, zb = pts.reshape(pts.size), img2.reshape(img2.size), zb2.reshape(zb2.size)
        bidx, didx = np.empty(block, np.int32), np.empty(block, np.int32)
        bfu, bfv = np.empty(block, np.float32), np.empty(block, np.float32)
        bz, bcode = np.empty(block, np.float32), np.empty(block, np.uint8)
        g, planar = np.empty((5, block + 16), np.float32), np.empty((3, block + 16), np.float32)
        for start in range(0, n, block):
            m = min(block, n - start)
            lean.planar_block(flat[3 * start : 3 * (start + m)], m, planar)
            if stage >= 1:
                lean.project_block(cam, planar, m, False, bidx, didx, bfu, bfv, bz, bcode)
            if stage >= 2:
                bilinear.gather_block(bidx, didx, m, img, width, zb, True, g)
            if stage >= 3:
                lean.mix_block(
                    g, bfu, bfv, bz, bcode, m, True, noise, rel, t[start : start + m], c[start : start + m]
                )

    n = points.shape[0]
    cam = _camera_vector(case.camera, case.T_cam_lidar).astype(np.float32)
    cfg = OcclusionConfig()
    noise, rel = np.float32(cfg.tolerance_m(0.0)), np.float32(cfg.relative_tolerance)
    out = (np.empty(n, np.float32), np.empty(n, np.uint8))
    runs = [
        partial(upto, stage, cam, points, frame.image_f32, frame.depth_f32, noise, rel, *out)
        for stage in range(4)
    ]
    best = [np.inf] * 4
    for _ in range(9):  # rounds interleaved, best of each: the machine's load drifts between stages otherwise
        for stage, run in enumerate(runs):
            cpu = time.process_time()
            run()
            best[stage] = min(best[stage], time.process_time() - cpu)
    return [1e9 * seconds / n for seconds in best]


def _texel_build_ms(case: ParallaxCase, zbuf: Array) -> tuple[float, Array]:
    """Best CPU milliseconds to build the frame's texel table (and the table)."""
    build = partial(texel_table, case.frame_k, zbuf, OcclusionConfig())
    table = build()
    rate, _, table = cpu_rate(build, 1, repeat=5)
    return 1e3 / rate, table


def _write_bandwidth() -> float:
    """Bytes per CPU second one core writes into a reused 64 MB array (the outputs' floor)."""
    buf = np.zeros(8_000_000)
    rate, _, _ = cpu_rate(partial(buf.fill, 1.0), buf.nbytes, repeat=5)
    return rate


def part_throughput(case: ParallaxCase) -> None:
    print("1. per-point path: transform + distortion + depth test + bilinear lookup (one core)")
    cv2.setNumThreads(1)
    rng = np.random.default_rng(0)
    zbuf = _zbuffer(case, "numpy")
    _per_point_path(case.points_lidar[:1000], case, zbuf, "kernels")  # compile (or load the cache)
    build_ms, table = _texel_build_ms(case, zbuf)
    lean_ms, frame = _lean_frame_ms(case, zbuf)
    height, width = case.frame_k.shape
    for n in (1_000_000, 10_000_000):
        points = _query_points(case, n, rng)
        points32 = points.astype(np.float32)
        slow_repeat = 3 if n <= 1_000_000 else 1
        k_cpu, k_wall, temp_kernels = cpu_rate(partial(_per_point_path, points, case, zbuf, "kernels"), n)
        k32_cpu, _, temp_32 = cpu_rate(partial(_per_point_path, points32, case, zbuf, "kernels"), n)
        np_cpu, np_wall, temp_numpy = cpu_rate(partial(_per_point_path, points, case, zbuf, "numpy"), n, 1)
        cv_cpu, cv_wall, temp_cv = cpu_rate(partial(_opencv_baseline, points, case), n, slow_repeat)
        pass_cpu = _kernel_pass_rate(points, case, zbuf)
        pass32_cpu = _kernel_pass_rate(points32, case, zbuf)
        texel_cpu = _kernel_pass_rate(points, case, zbuf, table)
        texel_with_build = n / (n / texel_cpu + 1e-3 * build_ms)
        agree = np.allclose(temp_kernels, temp_numpy, atol=1e-9, equal_nan=True)
        texel_out = map_points(points, case.camera, case.T_cam_lidar, case.frame_k, zbuf, None, texels=table)
        texel_agree = np.array_equal(texel_out[2], temp_kernels, equal_nan=True)
        widened = _per_point_path(points32.astype(np.float64), case, zbuf, "kernels")
        narrow_agree = np.array_equal(temp_32, widened, equal_nan=True)
        del widened
        print(
            f"   {n / 1e6:>4.0f} M points, M points/s (CPU | wall): kernels {k_cpu / 1e6:5.1f} | {k_wall / 1e6:5.1f}, "
            f"NumPy {np_cpu / 1e6:4.1f} | {np_wall / 1e6:4.1f}, cv2.projectPoints + nearest {cv_cpu / 1e6:4.1f} | "
            f"{cv_wall / 1e6:4.1f};  kernels ÷ cv2 {k_cpu / cv_cpu:.1f}×, kernels ÷ NumPy {k_cpu / np_cpu:.1f}×"
        )
        print(
            f"        float32 points (a VLP-16 driver's, no widened copy): kernels {k32_cpu / 1e6:5.1f} M/s CPU, "
            f"÷ cv2 {k32_cpu / cv_cpu:.1f}×"
        )
        for label, rate in (("float64 points", pass_cpu), ("float32 points", pass32_cpu)):
            print(
                f"        compiled pass alone, outputs reused (a streaming caller), {label}: "
                f"{rate / 1e6:5.1f} M/s CPU, ÷ cv2 {rate / cv_cpu:.1f}×, "
                f"{100 * rate / GOAL_POINTS_PER_S:.0f} % of the goal"
            )
        print(
            f"        texel table ({width}×{height} records of 64 B, built in {build_ms:.1f} ms CPU per frame): "
            f"pass alone {texel_cpu / 1e6:5.1f} M/s, with the build {texel_with_build / 1e6:5.1f} M/s "
            f"(direct reads {pass_cpu / 1e6:.1f}); same results as the direct reads: {texel_agree}"
        )
        print(
            f"        mapped {100 * np.isfinite(temp_kernels).mean():.1f} % (cv2, no depth test: "
            f"{100 * np.isfinite(temp_cv).mean():.1f} %); kernels and NumPy agree to 1e-9 K: {agree}; "
            f"float32 points give their float64 values' results: {narrow_agree}"
        )
        lean_cpu = _lean_pass_rate(points, case, frame)
        lean32_cpu = _lean_pass_rate(points32, case, frame)
        api32_cpu, _, lean_api = cpu_rate(
            partial(lookup_temperatures_lean, points32, case.frame_k, case.camera, case.T_cam_lidar, zbuf),
            n,
            5,
        )
        for label, rate in (("float64 points", lean_cpu), ("float32 points", lean32_cpu)):
            amortised = n / (n / rate + 1e-3 * lean_ms)
            print(
                f"        lean pass (float32, 5 B out), outputs reused, {label}: {rate / 1e6:5.1f} M/s CPU, "
                f"÷ cv2 {rate / cv_cpu:.1f}×, {100 * rate / GOAL_POINTS_PER_S:.0f} % of the goal, "
                f"÷ compiled pass {rate / (pass_cpu if label.startswith('float64') else pass32_cpu):.2f}×; "
                f"with the frame copies ({lean_ms:.2f} ms CPU per frame) {amortised / 1e6:5.1f} M/s"
            )
        wide = map_points(points32, case.camera, case.T_cam_lidar, case.frame_k, zbuf, None)
        both = (lean_api[1] == LEAN_CODES["ok"]) & np.isfinite(wide[2])
        lean_diff = np.max(np.abs(lean_api[0][both] - wide[2][both]), initial=0.0)
        differing = int(np.count_nonzero(lean_api[1] != lean_codes(wide[1], wide[3], wide[2])))
        print(
            f"        lookup_temperatures_lean (fresh outputs, frame copies included), float32 points: "
            f"{api32_cpu / 1e6:5.1f} M/s CPU, ÷ cv2 {api32_cpu / cv_cpu:.1f}×; from the float64 path: "
            f"max {lean_diff:.1e} K, {differing} codes differ"
        )
        del wide, lean_api
        if n == 1_000_000:
            for label, P in (("float64", points), ("float32", points32)):
                stage_ns = _lean_stage_ns(P, case, frame)
                if stage_ns is not None:
                    steps = np.diff([0.0, *stage_ns])
                    print(
                        f"        lean stages, {label} points, ns per point: planar copy {steps[0]:.2f}, "
                        f"projection {steps[1]:.2f}, gather {steps[2]:.2f}, mix + write {steps[3]:.2f} "
                        f"(total {stage_ns[3]:.2f})"
                    )
            shuffled = points[rng.permutation(n)]
            direct_shuffled = _kernel_pass_rate(shuffled, case, zbuf)
            texel_shuffled = _kernel_pass_rate(shuffled, case, zbuf, table)
            print(
                f"        points shuffled (random image reads), pass alone: direct {direct_shuffled / 1e6:5.1f}, "
                f"texel table {texel_shuffled / 1e6:5.1f} M/s CPU"
            )
            del shuffled
        del points, points32
    floor_ns = 26 / _write_bandwidth() * 1e9
    print(
        f"   goal {GOAL_POINTS_PER_S / 1e6:.0f} M points/s per core; numba {'on' if HAVE_NUMBA else 'off'}; "
        f"writing the outputs alone (26 B per point) takes {floor_ns:.1f} ns per point on this core"
    )


def _ros_cloud() -> tuple[Array, npt.NDArray[np.uint16], Array, PinholeCamera, Transform]:
    """The cloud, frame, camera and rig of ``bench/bench_ros.py`` (:mod:`thermomap.testing.ros_wall`)."""
    front = ros_wall.wall_cloud(ros_wall.T0_NS, np.random.default_rng(0), n_azimuth=1800)
    points = np.concatenate([front.points, front.points * np.array([-1.0, -1.0, 1.0])])
    ring = np.concatenate([front.fields["ring"]] * 2)
    frame_k = ros_wall.frame(0, ros_wall.T0_NS).temperature_k()
    return (
        points,
        ring,
        frame_k,
        PinholeCamera(ros_wall.intrinsics()),
        Transform.from_matrix(ros_wall.T_CAM_LIDAR),
    )


def part_frame(case: ParallaxCase) -> None:
    print("2. one frame: ring mesh, silhouettes, z-buffer, lookup (ms per frame, CPU | wall)")
    points, ring, frame_k, camera, T = _ros_cloud()
    frames = [
        ("room scan", case.points_lidar, case.ring, case.frame_k, case.camera, case.T_cam_lidar),
        ("ROS cloud", points, ring, frame_k, camera, T),
    ]
    backends: tuple[Backend, ...] = ("kernels", "numpy")
    for name, P, rings, image, cam, T_cl in frames:
        print(f"   {name}: {P.shape[0]} points")
        for backend in backends:
            for occlusion in (True, False):
                frame = partial(map_temperatures, P, image, cam, T_cl, ring=rings, occlusion=occlusion)
                f_cpu, f_wall, result = cpu_rate(partial(frame, backend=backend), 1, repeat=7)
                print(
                    f"   {backend:>7}, occlusion {occlusion!s:5}: {1e3 / f_cpu:6.1f} | {1e3 / f_wall:6.1f}; "
                    f"in view {result.counts['mapped'] + result.counts['occluded']}, "
                    f"occluded {result.counts['occluded']}, mapped {result.counts['mapped']}"
                )


def _scores(case: ParallaxCase, occlusion: bool | OcclusionConfig) -> tuple[int, int, int, int, int, int]:
    r = map_temperatures(
        case.points_lidar, case.frame_k, case.camera, case.T_cam_lidar, occlusion=occlusion, ring=case.ring
    )
    good = np.abs(r.temperature_k - case.truth_k) <= 0.5
    smooth = case.seen & case.smooth
    coloured = np.isfinite(r.temperature_k[case.hidden])
    return (
        int(good[smooth].sum()),
        int(smooth.sum()),
        int(good[case.seen].sum()),
        int(case.seen.sum()),
        int(coloured.sum()),
        int(case.hidden.sum()),
    )


def part_accuracy(first: ParallaxCase) -> None:
    print("3. simulated room (hot panel behind a pillar and a pipe), truth by ray casting; 3 rig draws")
    cases = [first, _frame(2), _frame(20261213)]
    variants: list[tuple[str, bool | OcclusionConfig]] = [
        ("naive projection", False),
        ("ring mesh only", OcclusionConfig(silhouette="none")),
        ("mesh + midpoint silhouettes", OcclusionConfig(silhouette="midpoint")),
        ("mesh + image silhouettes", True),
    ]
    print(
        f"   {'':30s} {'smooth ≤0.5 K':>14s} {'all seen ≤0.5 K':>16s} {'hidden coloured':>16s}   per draw (hidden)"
    )
    for name, occlusion in variants:
        rows = np.array([_scores(c, occlusion) for c in cases])
        total = rows.sum(axis=0)
        per_draw = ", ".join(f"{100 * r[4] / r[5]:.1f} %" for r in rows)
        print(
            f"   {name:30s} {100 * total[0] / total[1]:13.2f}% {100 * total[2] / total[3]:15.2f}% "
            f"{100 * total[4] / total[5]:15.2f}%   {per_draw}"
        )
    splat_rows = []
    for c in cases:
        r = map_temperatures(c.points_lidar, c.frame_k, c.camera, c.T_cam_lidar)
        good = np.abs(r.temperature_k - c.truth_k) <= 0.5
        splat_rows.append(
            (
                good[c.seen & c.smooth].sum(),
                (c.seen & c.smooth).sum(),
                np.isfinite(r.temperature_k[c.hidden]).sum(),
                c.hidden.sum(),
            )
        )
    s = np.array(splat_rows).sum(axis=0)
    print(
        f"   {'splats (no ring field)':30s} {100 * s[0] / s[1]:13.2f}% {'':>16s} {100 * s[2] / s[3]:15.2f}%"
    )
    print(
        f"   points: {sum(int(c.seen.sum()) for c in cases)} seen, {sum(int(c.hidden.sum()) for c in cases)} hidden"
    )


def main() -> None:
    case = _frame(1)
    part_throughput(case)
    part_frame(case)
    part_accuracy(case)


if __name__ == "__main__":
    main()
