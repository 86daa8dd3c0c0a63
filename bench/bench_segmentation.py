"""Plate segmentation in whole VLP-16 scans: ring-based pipeline vs plain iterative RANSAC.

Run ``python -m bench.bench_segmentation`` (or ``python -m bench segmentation``). On the 20 real acfr
scans (``<repo>/../shared/data/acfr-vlp16`` or ``$THERMOMAP_DATA``) it reports, for both methods, the
time per scan and the detection rate (the chosen plate is the authors' board: centre within 10 cm of
their hand-cropped board points). The baseline is what PCL-style pipelines do without a crop box:
RANSAC on the whole cloud, remove the largest plane, repeat; split each plane's inliers into Euclidean
clusters (10 cm) and keep the clusters whose outline fits the board, choosing the best size match.
For the ring-based pipeline it also reports the agreement with the authors' board points and normals.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from thermomap.detect.cloud_outline import PlaneFrame, convex_hull_2d, fit_rectangle
from thermomap.detect.cloud_planes import AmbiguousTargetError, PlateSegment, segment_plate
from thermomap.detect.cloud_rectangles import size_match
from thermomap.geometry import Plane, fit_plane_ransac
from thermomap.io.clouds import read_cloud
from thermomap.types import PointCloud

BOARD_SIZE_M = (0.61, 0.85)
THRESHOLD_M = 0.03
FOUND_WITHIN_M = 0.10
FloatArray = npt.NDArray[np.float64]


def _data_dir() -> Path | None:
    root = os.environ.get("THERMOMAP_DATA")
    base = Path(root) if root else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    folder = base / "acfr-vlp16"
    return folder if (folder / "pcd").is_dir() else None


def baseline_plate(cloud: PointCloud, rng: np.random.Generator, max_planes: int = 20) -> FloatArray | None:
    """Centre (3,) of the board found by iterative whole-cloud RANSAC + Euclidean clustering, or None."""
    points = cloud.points[np.isfinite(cloud.points).all(axis=1)]
    points = points[np.linalg.norm(points, axis=1) <= 8.0]
    best: tuple[float, FloatArray] | None = None
    for _ in range(max_planes):
        if points.shape[0] < 50:
            break
        try:
            plane, inliers = fit_plane_ransac(points, THRESHOLD_M, rng, min_inliers=50)
        except ValueError:
            break
        for cluster in _clusters(points[inliers], radius_m=0.1, min_points=30):
            score = _board_match(cluster, plane)
            if score is not None and (best is None or score > best[0]):
                best = (score, cluster.mean(axis=0))
        points = points[~inliers]
    return None if best is None else best[1]


def _clusters(points: FloatArray, radius_m: float, min_points: int) -> list[FloatArray]:
    pairs = cKDTree(points).query_pairs(radius_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    _, label = connected_components(graph, directed=False)
    counts = np.bincount(label)
    return [points[label == k] for k in np.flatnonzero(counts >= min_points)]


def _board_match(cluster: FloatArray, plane: Plane) -> float | None:
    """Coverage × size match of a cluster against the board, or None when it does not fit."""
    frame = PlaneFrame.on(plane, cluster.mean(axis=0))
    hull = convex_hull_2d(frame.to_2d(cluster))
    if hull is None:
        return None
    fit = fit_rectangle(hull, BOARD_SIZE_M)
    x, y = hull[:, 0], hull[:, 1]
    coverage = 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1)) / (BOARD_SIZE_M[0] * BOARD_SIZE_M[1])
    if fit.excess_m > 0.1 or coverage < 0.3:
        return None
    return min(1.0, coverage) * size_match(fit, BOARD_SIZE_M)


def _timed(fn: object, *args: object, **kwargs: object) -> tuple[object, float, float]:
    """Result, wall-clock seconds and CPU seconds of this process (less sensitive to a busy machine)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)  # type: ignore[operator]
    return out, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    data = _data_dir()
    if data is None:
        print("acfr-vlp16 data not found (<repo>/../shared/data or $THERMOMAP_DATA): nothing to measure")
        return
    table = np.loadtxt(data / "poses.csv", delimiter=",").reshape(-1, 19, 3)
    poses = range(1, 21)
    clouds = [read_cloud(data / "pcd" / f"pose{i}_full.pcd") for i in poses]
    targets = [read_cloud(data / "pcd" / f"pose{i}_target.pcd").points for i in poses]
    print(f"{len(clouds)} scans, {statistics.mean(len(c) for c in clouds):.0f} points each on average")
    segment_plate(clouds[0], BOARD_SIZE_M, rng=np.random.default_rng(0))  # warm-up (imports, caches)

    ours_s, base_s, ours_cpu, base_cpu, ours_ok, base_ok = [], [], [], [], 0, 0
    overlap, inner_in_theirs, angle_csv, rms = [], [], [], []
    for pose, cloud, theirs in zip(poses, clouds, targets, strict=True):
        centre = theirs.mean(axis=0)
        try:
            found, seconds, cpu = _timed(segment_plate, cloud, BOARD_SIZE_M, rng=np.random.default_rng(pose))
        except AmbiguousTargetError:
            found, seconds, cpu = None, float("nan"), float("nan")
        ours_s.append(seconds)
        ours_cpu.append(cpu)
        if isinstance(found, PlateSegment) and np.linalg.norm(found.centre_m - centre) < FOUND_WITHIN_M:
            ours_ok += 1
            tree_theirs, tree_ours = cKDTree(theirs), cKDTree(found.inlier_points)
            overlap.append(float(np.mean(tree_ours.query(theirs)[0] <= 0.01)))
            inner_in_theirs.append(float(np.mean(tree_theirs.query(found.inner_points)[0] <= 0.01)))
            rms.append(found.fit_rms_m)
            published = Plane(table[pose - 1, 7], 1.0)
            reference, _ = fit_plane_ransac(theirs, THRESHOLD_M, np.random.default_rng(0))
            if reference.angle_to(published, sign_agnostic=True) < np.deg2rad(3.0):  # trusted csv row
                angle_csv.append(float(np.rad2deg(found.plane.angle_to(published, sign_agnostic=True))))
        base, seconds, cpu = _timed(baseline_plate, cloud, np.random.default_rng(pose))
        base_s.append(seconds)
        base_cpu.append(cpu)
        if isinstance(base, np.ndarray) and np.linalg.norm(base - centre) < FOUND_WITHIN_M:
            base_ok += 1

    ours_med, base_med = statistics.median(ours_s), statistics.median(base_s)
    ours_cpu_med, base_cpu_med = statistics.median(ours_cpu), statistics.median(base_cpu)
    print(
        f"ring-based segment_plate : {1e3 * ours_med:7.1f} ms/scan median ({1e3 * max(ours_s):.1f} max), "
        f"CPU {1e3 * ours_cpu_med:.1f} ms; found {ours_ok}/{len(clouds)}"
    )
    print(
        f"iterative RANSAC baseline: {1e3 * base_med:7.1f} ms/scan median ({1e3 * max(base_s):.1f} max), "
        f"CPU {1e3 * base_cpu_med:.1f} ms; found {base_ok}/{len(clouds)}"
    )
    print(
        f"speed-up (median)        : {base_med / ours_med:7.1f}x wall, {base_cpu_med / ours_cpu_med:.1f}x CPU"
    )
    if overlap:
        print(
            f"ours vs authors' board   : {100 * min(overlap):.1f}% (min) / {100 * statistics.mean(overlap):.1f}% (mean) "
            f"of their points within 1 cm of ours; inner points in theirs {100 * min(inner_in_theirs):.1f}% (min)"
        )
        print(
            f"plane fit RMS            : {1e3 * statistics.mean(rms):.1f} mm mean, {1e3 * max(rms):.1f} mm max"
        )
    if angle_csv:
        print(
            f"normal vs poses.csv      : {statistics.mean(angle_csv):.2f}° mean, {max(angle_csv):.2f}° max "
            f"over {len(angle_csv)} poses whose csv row agrees with the authors' cloud"
        )


if __name__ == "__main__":
    main()
