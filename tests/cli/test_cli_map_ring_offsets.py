"""``thermomap map`` with a calibration file carrying per-laser range offsets (``lidarRingRangeOffsets``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import yaml

from thermomap.calib.ring_offsets import VLP16_RING_ELEVATIONS_DEG
from thermomap.camera import Intrinsics
from thermomap.cli.main import main
from thermomap.io.calibration_file import CalibrationFile, RingRangeOffsets, write_calibration
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.sim.rig import R_CAM_LIDAR_NOMINAL
from thermomap.types import PointCloud, ThermalFrame

CAMERA = Intrinsics(
    "pinhole", np.array([[200.0, 0.0, 79.5], [0.0, 200.0, 59.5], [0.0, 0.0, 1.0]]), np.zeros(5), 160, 120
)
TABLE_DEG = np.array(VLP16_RING_ELEVATIONS_DEG)


def _calibration(path: Path, rng: np.random.Generator) -> Path:
    offsets = rng.uniform(-0.03, 0.03, TABLE_DEG.size)
    offsets[0] = 0.0  # not estimated
    estimated = offsets != 0
    rings = RingRangeOffsets(
        TABLE_DEG, offsets, np.where(estimated, 1e-3, np.nan), np.where(estimated, 300, 0), "test"
    )
    T = np.eye(4)
    T[:3, :3] = R_CAM_LIDAR_NOMINAL
    write_calibration(path, CalibrationFile(CAMERA, T, ring_offsets=rings))
    return path


def _pair(folder: Path, rng: np.random.Generator, elevations_deg: npt.NDArray[np.float64]) -> Path:
    """A wall 3 m ahead scanned at ``elevations_deg``, and a frame with a horizontal gradient."""
    folder.mkdir()
    el = np.radians(elevations_deg)
    az = rng.uniform(-0.6, 0.6, el.size)
    rays = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    points = 3.0 / rays[:, :1] * rays
    write_cloud(folder / "pose1.pcd", PointCloud(points), xyz_dtype="float64")
    frame_k = np.broadcast_to(
        np.linspace(295.0, 305.0, CAMERA.width, dtype=np.float32), (CAMERA.height, CAMERA.width)
    )
    write_image(
        folder / "pose1.tiff", ThermalFrame(np.ascontiguousarray(frame_k), "32FC1", 0, "thermal_camera")
    )
    return folder


RNG_SEED = 31  # seeds the rng fixture of tests/conftest.py


def test_map_says_it_applies_the_ring_offsets(tmp_path: Path, rng: np.random.Generator) -> None:
    calib = _calibration(tmp_path / "calibration_file.yml", rng)
    folder = _pair(tmp_path / "scan", rng, TABLE_DEG[rng.integers(0, 16, 4000)])
    out = tmp_path / "mapped"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "thermomap",
            "-v",
            "map",
            str(folder),
            "--calibration",
            str(calib),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "frames mapped" in run.stdout
    assert "range offsets of the calibration applied on 15 rings" in run.stdout
    said = [line for line in run.stderr.splitlines() if "per-laser range offsets" in line]
    assert len(said) == 1 and "15 of 16 rings" in said[0] and str(calib) in said[0], run.stderr
    assert yaml.safe_load((out / "summary.yml").read_text())["ring_offsets_applied"] == 15


def test_map_refuses_a_cloud_whose_rings_are_unknown(
    tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    calib = _calibration(tmp_path / "calibration_file.yml", rng)
    folder = _pair(tmp_path / "scan", rng, rng.uniform(-15.0, 15.0, 500))  # no ring field, off the lasers
    code = main(["map", str(folder), "--calibration", str(calib), "--out", str(tmp_path / "mapped")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(folder) in err and "give the clouds' ring field" in err
    assert not (tmp_path / "mapped").exists()
