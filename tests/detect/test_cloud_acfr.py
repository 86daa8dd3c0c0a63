"""Plate segmentation on the real acfr VLP-16 set: the whole lab scans, no crop box.

Outside check: the authors isolated the board by hand (``poseN_target.pcd``, with a crop box) and
published its pose (``poses.csv``, 19 rows per pose: row 7 is the board normal in the LiDAR frame).
The data live outside the repository (``<repo>/../shared/data`` or ``$THERMOMAP_DATA``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial import cKDTree

from thermomap.detect.cloud_planes import PlateSegment, segment_plate
from thermomap.detect.cloud_trihedron import segment_trihedron
from thermomap.geometry import Plane, fit_plane_ransac
from thermomap.io.clouds import read_cloud
from thermomap.types import PointCloud

BOARD_SIZE_M = (0.61, 0.85)  # params.yaml: board_dimension 610 x 850 mm
POSES = range(1, 21)
ROWS_PER_POSE = 19
LIDAR_NORMAL_ROW = 7


def _data_dir() -> Path | None:
    root = os.environ.get("THERMOMAP_DATA")
    base = Path(root) if root else Path(__file__).resolve().parents[2].parent / "shared" / "data"
    folder = base / "acfr-vlp16"
    return folder if (folder / "pcd").is_dir() and (folder / "poses.csv").is_file() else None


DATA = _data_dir()
pytestmark = pytest.mark.skipif(
    DATA is None, reason="acfr-vlp16 data not found at <repo>/../shared/data or $THERMOMAP_DATA"
)


@dataclass(frozen=True)
class PoseResult:
    pose: int
    full: PointCloud
    theirs: npt.NDArray[np.float64]
    csv_normal: npt.NDArray[np.float64]
    found: PlateSegment | None


@pytest.fixture(scope="module")
def results() -> list[PoseResult]:
    assert DATA is not None
    table = np.loadtxt(DATA / "poses.csv", delimiter=",").reshape(-1, ROWS_PER_POSE, 3)
    out = []
    for pose in POSES:
        full = read_cloud(DATA / "pcd" / f"pose{pose}_full.pcd")
        theirs = read_cloud(DATA / "pcd" / f"pose{pose}_target.pcd").points
        found = segment_plate(full, BOARD_SIZE_M, rng=np.random.default_rng(pose))
        out.append(PoseResult(pose, full, theirs, table[pose - 1, LIDAR_NORMAL_ROW], found))
    return out


def _within(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], tol_m: float) -> float:
    """Fraction of the points a within tol_m of one of the points b."""
    return float(np.mean(cKDTree(b).query(a)[0] <= tol_m))


def test_board_found_in_at_least_18_of_20_full_scans(results: list[PoseResult]) -> None:
    found = [r for r in results if r.found is not None]
    assert len(found) >= 18
    # Where found, it is the authors' board, not some other plate-sized surface of the lab.
    for r in found:
        assert r.found is not None
        assert np.linalg.norm(r.found.centre_m - r.theirs.mean(axis=0)) < 0.1, r.pose


def test_overlap_with_the_authors_board_points(results: list[PoseResult]) -> None:
    for r in results:
        if r.found is None:
            continue
        # Most of their board points are ours, and ours are theirs; inner points nearly all theirs.
        assert _within(r.theirs, r.found.inlier_points, 0.01) > 0.9, r.pose
        assert _within(r.found.inlier_points, r.theirs, 0.01) > 0.95, r.pose
        assert _within(r.found.inner_points, r.theirs, 0.01) > 0.98, r.pose
        assert r.found.inner_points.shape[0] > 0.5 * r.found.inlier_points.shape[0], r.pose


def test_plane_agrees_with_the_published_normal(results: list[PoseResult]) -> None:
    rng = np.random.default_rng(0)
    compared = 0
    for r in results:
        if r.found is None:
            continue
        # poses.csv comes from a later commit than the clouds: trust a row only where it agrees with
        # the authors' own board cloud (pose 1's row does not: it is 26° off).
        theirs, _ = fit_plane_ransac(r.theirs, 0.03, rng)
        published = Plane(r.csv_normal, 1.0)
        if np.rad2deg(theirs.angle_to(published, sign_agnostic=True)) > 3.0:
            continue
        compared += 1
        assert np.rad2deg(r.found.plane.angle_to(published, sign_agnostic=True)) < 3.0, r.pose
        assert np.rad2deg(r.found.plane.angle_to(theirs, sign_agnostic=True)) < 1.0, r.pose
    assert compared >= 15


def test_fit_rms_and_extent_match_the_board(results: list[PoseResult]) -> None:
    for r in results:
        if r.found is None:
            continue
        assert r.found.fit_rms_m < 0.02, r.pose
        assert r.found.ring_count >= 8, r.pose
        short, long = r.found.extent_m
        assert abs(short - BOARD_SIZE_M[0]) < 0.06 and abs(long - BOARD_SIZE_M[1]) < 0.06, r.pose


def test_no_trihedron_in_the_lab(results: list[PoseResult]) -> None:
    for r in results[::5]:
        assert segment_trihedron(r.full, 0.6, rng=np.random.default_rng(r.pose)) is None, r.pose
