"""How far the authors' reference for the real acfr set can be trusted, and what these 20 poses say.

``python -m bench.bench_acfr_reference [--dataset DIR]`` from the repository root (data:
``<repo>/../shared/data/acfr-vlp16`` or ``$THERMOMAP_DATA/acfr-vlp16``; ``--dataset`` reuses a folder that
``thermomap acquire`` wrote, otherwise one is acquired into a temporary folder, ~15 s).

The issue compares ``thermomap calibrate`` with the mean of the authors' 50 results
(``calibration_quickstart.csv``: their genetic optimiser on 50 sub-sampled sets of their 40 poses). Printed:

1. Their 50 results: spread per axis of the camera position in the LiDAR frame (x forward, y left, z up).
2. Our calibration of poses 1–20 against their mean.
3. Their own cost (``src/optimiser.cpp`` of ``acfr/cam_lidar_calibration``: normal alignment, board-edge
   perpendicularity, mean + spread of the board-centre distances), on their own features from ``poses.csv``,
   minimised here by Nelder–Mead: on poses 1–20, on all 40, on 21–40, and on random halves. This is where their
   method itself lands on the data we have, without their sub-sampling.
4. The board centre the LiDAR alone sees (a 610 × 850 mm rectangle fitted to the ring end points in the board's
   plane, no camera) against their LiDAR centres, and the camera's board centre mapped into the LiDAR frame by
   our transform and by theirs: which transform puts the camera's board where the LiDAR sees it.
5. The board's outline: ring end points against the camera's board outline under each transform, split into
   the rings above and below the board's middle. A vertical error shows as opposite signs in the two halves.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares, minimize

from thermomap.acquisition.dataset import DatasetPair, read_dataset
from thermomap.calib.dataset_solve import calibrate_pairs
from thermomap.calib.ring_offsets import rings_from_elevation
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.targets import PlateTarget

Array = npt.NDArray[np.float64]
REPO = Path(__file__).resolve().parents[1]
BOARD = REPO / "tests" / "targets" / "acfr_board.yml"


def data_folder() -> Path | None:
    root = os.environ.get("THERMOMAP_DATA")
    folder = (Path(root) if root else REPO.parent / "shared" / "data") / "acfr-vlp16"
    return folder if folder.is_dir() else None


def reference(folder: Path) -> tuple[Transform, Array]:
    """The authors' mean camera → LiDAR transform and their 50 camera positions (m)."""
    runs = np.loadtxt(folder / "calibration_quickstart.csv", delimiter=",", skiprows=1)
    return Transform(rotation_from_rpy(*runs[:, :3].mean(axis=0)), runs[:, 3:].mean(axis=0)), runs[:, 3:]


def authors_solve(rows: Array, idx: Sequence[int], start: Transform) -> Transform:
    """The authors' cost on their own features of poses ``idx`` (camera → LiDAR), minimised from ``start``."""
    sel = np.asarray(idx)
    cc, nc = rows[sel, 0] / 1000, rows[sel, 1]
    cl, nl, corner = rows[sel, 6] / 1000, rows[sel, 7], rows[sel, 8] / 1000
    perp = cl - corner
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)

    def cost(x: Array) -> float:
        T = Transform.exp(x) @ start
        n_l = nc @ T.R.T
        e = np.linalg.norm(cc @ T.R.T + T.t - cl, axis=1)
        return float(
            np.mean(np.sum(perp * n_l, axis=1) ** 2)
            + np.mean(np.linalg.norm(n_l - nl, axis=1))
            + e.mean()
            + e.std()
        )

    best = minimize(
        cost, np.zeros(6), method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-12, "maxfev": 60000}
    )
    return Transform.exp(best.x) @ start


def ring_ends(points: Array) -> list[tuple[Array, Array, float]]:
    """Per VLP-16 ring of a board's points: its two end points (by azimuth) and the ring's mean height."""
    ring = rings_from_elevation(points)
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    out = []
    for r in np.unique(ring):
        i = np.flatnonzero(ring == r)
        if i.size >= 4:
            out.append(
                (
                    points[i[np.argmin(azimuth[i])]],
                    points[i[np.argmax(azimuth[i])]],
                    float(points[i, 2].mean()),
                )
            )
    return out


def board_points(pair: DatasetPair, T_cam_lidar: Transform, size: tuple[float, float]) -> Array:
    """The whole scan's points on the board: within 4 cm of the camera plane and 12 cm of its outline."""
    scan = pair.read_scan()
    assert scan is not None, f"{pair.pair_id}: the dataset holds no scan"
    q = T_cam_lidar.apply(scan.points)
    n, d = pair.planes.normals_cam[0], pair.planes.distances_cam_m[0]
    T_target_cam = np.linalg.inv(pair.T_cam_target)
    s = q @ T_target_cam[:3, :3].T + T_target_cam[:3, 3]
    w, h = size
    keep = (np.abs(q @ n - d) < 0.04) & (np.abs(s[:, 2]) < 0.04)
    keep &= (s[:, 0] > -0.12) & (s[:, 0] < w + 0.12) & (s[:, 1] > -0.12) & (s[:, 1] < h + 0.12)
    return np.asarray(scan.points[keep])


def lidar_rectangle_centre(
    points: Array, ends: list[tuple[Array, Array, float]], size: tuple[float, float]
) -> Array:
    """Centre of the board rectangle of ``size`` best fitting the ring end points in the plane of the board's
    ``points``, LiDAR only (m)."""
    ep = np.array([p for lo, hi, _ in ends for p in (lo, hi)])
    c0 = points.mean(axis=0)
    normal = np.linalg.svd(points - c0, full_matrices=False)[2][2]
    e1 = np.cross(normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    xy = np.column_stack([(ep - c0) @ e1, (ep - c0) @ e2])
    w, h = size

    def outline_distance(x: Array) -> Array:
        c, s = np.cos(x[2]), np.sin(x[2])
        local = (xy - x[:2]) @ np.array([[c, -s], [s, c]])
        dx, dy = np.abs(local[:, 0]) - w / 2, np.abs(local[:, 1]) - h / 2
        inside = np.maximum(dx, dy)
        out: Array = np.where(inside < 0, inside, np.hypot(np.maximum(dx, 0), np.maximum(dy, 0)))
        return out

    fits = [
        least_squares(outline_distance, [0.0, 0.0, a], loss="soft_l1", f_scale=0.01)
        for a in np.radians(np.arange(0.0, 180.0, 15.0))
    ]
    x = min(fits, key=lambda f: f.cost).x
    return np.asarray(c0 + x[0] * e1 + x[1] * e2)


def outline_residuals(
    pair: DatasetPair,
    ends: list[tuple[Array, Array, float]],
    T_cam_lidar: Transform,
    size: tuple[float, float],
) -> tuple[list[float], list[float]]:
    """Distance (m) of each ring end inside the camera's board outline, along its ring; upper and lower half."""
    T_target_cam = np.linalg.inv(pair.T_cam_target)
    w, h = size
    middle = float(np.mean([z for _, _, z in ends]))
    upper: list[float] = []
    lower: list[float] = []
    for lo, hi, z in ends:
        s = (T_cam_lidar.apply(np.stack([lo, hi])) @ T_target_cam[:3, :3].T + T_target_cam[:3, 3])[:, :2]
        length = float(np.linalg.norm(s[1] - s[0]))
        u = (s[1] - s[0]) / length
        enter, leave = -np.inf, np.inf
        for k, limit in ((0, w), (1, h)):
            if abs(u[k]) > 1e-9:
                a, b = -s[0, k] / u[k], (limit - s[0, k]) / u[k]
                enter, leave = max(enter, min(a, b)), min(leave, max(a, b))
        (upper if z > middle else lower).extend([-enter, leave - length])
    return upper, lower


def camera_position_mm(T_lidar_cam: Transform, T_ref: Transform) -> Array:
    return np.asarray(1000 * (T_lidar_cam.t - T_ref.t))


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument(
        "--dataset", type=Path, help="a dataset folder of the acfr set (default: acquire one)"
    )
    args = parser.parse_args(argv)
    folder = data_folder()
    if folder is None:
        print("acfr-vlp16 data not found at <repo>/../shared/data or $THERMOMAP_DATA: nothing to measure")
        return
    np.set_printoptions(precision=1, suppress=True)
    T_ref, positions = reference(folder)
    print(
        "1. the authors' 50 results: camera position spread (std, mm)",
        (1000 * positions.std(axis=0)).round(1),
    )

    with tempfile.TemporaryDirectory() as tmp:
        dataset_dir = args.dataset
        if dataset_dir is None:
            from thermomap.pipeline.acquire import acquire, save_dataset

            acquisition = acquire(folder, BOARD, folder / "camera_info.yaml", cloud_suffix="_full")
            dataset_dir = save_dataset(acquisition, Path(tmp))
        dataset = read_dataset(dataset_dir)
        pairs = dataset.usable_pairs
        target = dataset.target
        if not isinstance(target, PlateTarget):
            raise SystemExit(f"{dataset_dir}: not a plate dataset")
        size = target.plate_size_m
        ours = calibrate_pairs([p.planes for p in pairs]).T_cam_lidar
        ours_lc = ours.inverse()
        print(
            f"2. ours, poses 1-20: rotation {np.degrees(ours_lc.rotation_angle_to(T_ref)):.3f} deg, camera position "
            f"{camera_position_mm(ours_lc, T_ref)} mm from their mean"
        )

        rows = np.loadtxt(folder / "poses.csv", delimiter=",").reshape(-1, 19, 3)
        print(
            "3. their own cost on their own features (Nelder-Mead from their mean; rotation, camera position):"
        )
        rng = np.random.default_rng(0)
        halves = [np.sort(rng.choice(rows.shape[0], rows.shape[0] // 2, replace=False)) for _ in range(20)]
        for name, idx in (
            ("poses 1-20", range(20)),
            ("poses 1-40", range(40)),
            ("poses 21-40", range(20, 40)),
        ):
            T = authors_solve(rows, list(idx), T_ref)
            print(
                f"   {name}: {np.degrees(T.rotation_angle_to(T_ref)):.3f} deg, {camera_position_mm(T, T_ref)} mm"
            )
        z = np.array([camera_position_mm(authors_solve(rows, list(h), T_ref), T_ref) for h in halves])
        print(f"   20 random halves of the 40: mean {z.mean(axis=0)} mm, std {z.std(axis=0)} mm")

        by_id = {int(b[18, 0]): b for b in rows}
        centre_theirs, centre_ours, centre_ref, ends_all = [], [], [], []
        for pair in pairs:
            points = board_points(pair, ours, size)
            ends = ring_ends(points)
            ends_all.append(ends)
            centre = lidar_rectangle_centre(points, ends, size)
            camera_centre = (
                pair.T_cam_target[:3, :3] @ np.array([size[0] / 2, size[1] / 2, 0.0])
                + pair.T_cam_target[:3, 3]
            )
            centre_theirs.append(by_id[int(pair.pair_id.removeprefix("pose"))][6] / 1000 - centre)
            centre_ours.append(ours_lc.apply(camera_centre[None])[0] - centre)
            centre_ref.append(T_ref.apply(camera_centre[None])[0] - centre)
        print(
            "4. board centres against the LiDAR-only rectangle fit (mean / std over the 20 poses, mm, LiDAR frame):"
        )
        for name, values in (
            ("their LiDAR centres", centre_theirs),
            ("camera's centre, our transform", centre_ours),
            ("camera's centre, their mean", centre_ref),
        ):
            v = 1000 * np.array(values)
            print(f"   {name}: {v.mean(axis=0)} / {v.std(axis=0)}")

        print("5. ring ends inside the camera's outline (median mm, upper / lower half of the board):")
        for name, T_cl in (("our transform", ours), ("their mean", T_ref.inverse())):
            up: list[float] = []
            low: list[float] = []
            for pair, ends in zip(pairs, ends_all, strict=True):
                u, lo = outline_residuals(pair, ends, T_cl, size)
                up += u
                low += lo
            print(f"   {name}: {1000 * np.median(up):+.1f} / {1000 * np.median(low):+.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])
