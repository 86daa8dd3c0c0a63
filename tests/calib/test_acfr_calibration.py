"""The real acfr VLP-16 board set: our board segmentation of the whole scans, the authors' camera planes.

Isolates the LiDAR side and the solver from our fisheye board detection (``tests/acquisition/test_acquire_acfr.py``
runs the whole chain). The authors' camera plane of pose 1 is 26° from ours and from the LiDAR's board
(``docs/calibration.md``), so poses 2–20 are used. Skipped when the data are absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thermomap.calib import ExtrinsicResult, PlaneObservation
from thermomap.detect.cloud_planes import segment_plate
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.io.clouds import read_cloud

BOARD_SIZE_M = (0.61, 0.85)


@pytest.fixture(scope="module")
def planes(acfr_data: Path) -> list[PlaneObservation]:
    folder = acfr_data
    blocks = np.loadtxt(folder / "poses.csv", delimiter=",").reshape(-1, 19, 3)
    out = []
    for k in range(2, 21):
        centre_cam_m, normal_cam = blocks[k - 1, 0] / 1000.0, blocks[k - 1, 1]
        cloud = read_cloud(folder / "pcd" / f"pose{k}_full.pcd")
        board = segment_plate(cloud, BOARD_SIZE_M, rng=np.random.default_rng(k))
        assert board is not None, k
        out.append(
            PlaneObservation(
                normal_cam, float(normal_cam @ centre_cam_m), board.inner_points, pair_id=f"pose{k}"
            )
        )
    return out


def authors_T_cam_lidar(folder: Path) -> Transform:
    """The mean of the authors' 50 results (camera → LiDAR, ``R = Rz(yaw) Ry(pitch) Rx(roll)``), inverted."""
    authors = np.loadtxt(folder / "calibration_quickstart.csv", delimiter=",", skiprows=1)
    roll, pitch, yaw = authors[:, :3].mean(axis=0)
    return Transform(rotation_from_rpy(roll, pitch, yaw), authors[:, 3:].mean(axis=0)).inverse()


def test_uncertainty_weighting_brings_the_rotation_within_half_a_degree(
    planes: list[PlaneObservation], acfr_data: Path
) -> None:
    """Measured: 0.37° (GLS, the default) against 0.47° with every plane weighted equally and 0.54° with
    every point counted once; the camera position differs by (2, 10, 29) mm, the authors' own spread across
    pose subsets being (4, 18, 30) mm."""
    reference = authors_T_cam_lidar(acfr_data)
    angle_deg = {}
    for weighting in ("gls", "planes"):
        result = ExtrinsicResult.from_estimate(planes, weighting=weighting)  # type: ignore[arg-type]
        angle_deg[weighting] = float(np.degrees(result.T_cam_lidar.rotation_angle_to(reference)))
        if weighting == "gls":
            position_m = result.T_cam_lidar.inverse().t - reference.inverse().t
            assert np.all(np.abs(position_m) < [0.01, 0.02, 0.04])
            # The reported σ covers the rotation difference (total σ about 0.27°).
            assert angle_deg["gls"] < 2.0 * result.std_rotation_total_deg
    assert angle_deg["gls"] < 0.45
    assert angle_deg["gls"] < angle_deg["planes"] - 0.05
