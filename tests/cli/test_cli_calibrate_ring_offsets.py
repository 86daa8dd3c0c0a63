"""``thermomap calibrate --ring-offsets``: per-laser range offsets in the summary and in calibration_file.yml.

The dataset is written by hand in the documented format (docs/acquisition.md) from simulated VLP-16 plate
scans with known offsets (:mod:`thermomap.testing.ring_offset_plates`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from thermomap.calib import PlaneObservation
from thermomap.calib.dataset_solve import errors_to
from thermomap.camera import Intrinsics
from thermomap.cli.main import main
from thermomap.geometry import Transform
from thermomap.io.calibration_file import read_calibration
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.targets import CheckerboardPattern, PlateTarget, target_to_dict
from thermomap.testing.ring_offset_plates import gauge_free_truth, simulate_plates
from thermomap.types import PointCloud, ThermalFrame

CAMERA = Intrinsics("pinhole", np.array([[80.0, 0, 31.5], [0, 80.0, 23.5], [0, 0, 1]]), np.zeros(5), 64, 48)
TARGET = PlateTarget((0.8, 1.0), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08)))


def write_dataset(root: Path, observations: list[Any]) -> Path:
    """A dataset folder with one plate pair per observation (LiDAR points, camera plane and its σ)."""
    for sub in ("pointclouds", "pattern_points", "raw_images"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    entries = []
    for k, o in enumerate(observations):
        pid = f"pose_{k:03d}"
        write_cloud(root / f"pointclouds/{pid}_plane0.pcd", PointCloud(o.points_lidar), xyz_dtype="float64")
        plane = {
            "plane": 0,
            "normal": o.normal_cam.tolist(),
            "distance_m": o.distance_cam_m,
            "sigma_m": o.sigma_cam_m,
            "sigma_rad": o.sigma_cam_rad,
        }
        (root / f"pattern_points/{pid}.yml").write_text(yaml.safe_dump({"planes_cam": [plane]}))
        image = ThermalFrame(np.full((48, 64), 30000, np.uint16), "mono16")
        write_image(root / f"raw_images/{pid}.png", image)
        entries.append(
            {
                "id": pid,
                "planes": [{"plane": 0, "file": f"pointclouds/{pid}_plane0.pcd", "points": o.num_points}],
                "pattern_points": f"pattern_points/{pid}.yml",
                "raw_image": f"raw_images/{pid}.png",
            }
        )
    intrinsics = {"model": "pinhole", "K": CAMERA.K.tolist(), "dist": [0.0] * 5, "width": 64, "height": 48}
    manifest = {
        "format": "thermomap-dataset 1",
        "target": target_to_dict(TARGET),
        "intrinsics": intrinsics,
        "pairs": entries,
    }
    (root / "dataset.yml").write_text(yaml.safe_dump(manifest))
    return root


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    seed = 4
    zero = simulate_plates(np.random.default_rng(seed), np.zeros(16))
    truth = gauge_free_truth(np.random.default_rng(2000 + seed), zero)
    plates = simulate_plates(np.random.default_rng(seed), truth)
    return write_dataset(tmp_path_factory.mktemp("ring_ds"), plates.observations), plates


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["-q", "calibrate", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_ring_offsets_are_printed_and_stored(
    simulated: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset, plates = simulated
    out = tmp_path / "calibration_file.yml"
    code, stdout, err = _run([str(dataset), "--out", str(out), "--overlays", "0", "--ring-offsets"], capsys)
    assert code == 0, err
    calib = read_calibration(out)
    rings = calib.ring_offsets
    assert rings is not None and calib.T_cam_lidar is not None
    np.testing.assert_array_equal(rings.elevations_deg, np.arange(-15.0, 16.0, 2.0))
    # The simulated ±1 cm come back (the test in tests/calib measures the tolerance).
    assert np.abs(rings.offsets_m - plates.offsets_by_ring_m).max() < 0.002
    assert np.all(rings.std_m < 0.001) and rings.points.sum() == sum(
        o.num_points for o in plates.observations
    )
    assert "no common offset and no linear trend" in rings.gauge
    rms_with = float(str(calib.extra["pointToPlaneRmsM"]))
    rms_without = float(str(calib.extra["pointToPlaneRmsWithoutRingOffsetsM"]))
    assert rms_with < rms_without - 0.001
    rotation_deg, translation_m = errors_to(Transform.from_matrix(calib.T_cam_lidar), plates.T_true)
    assert rotation_deg < 0.3 and translation_m < 0.01
    assert "ring range offsets (gauge: no common offset" in stdout
    k = int(np.argmax(np.abs(rings.offsets_m)))
    assert f"ring {k:2d} ({rings.elevations_deg[k]:+5.1f}°): {1000 * rings.offsets_m[k]:+6.1f} ±" in stdout
    assert f"RMS {1000 * rms_without:.2f} mm without ring offsets, {1000 * rms_with:.2f} mm with" in stdout


def test_without_the_option_nothing_changes(
    simulated: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset, _ = simulated
    out = tmp_path / "calibration_file.yml"
    code, stdout, err = _run([str(dataset), "--out", str(out), "--overlays", "0"], capsys)
    assert code == 0, err
    assert read_calibration(out).ring_offsets is None
    assert "lidarRingRangeOffsets" not in out.read_text() and "ring range offsets" not in stdout


def _one_line(code: int, err: str, *fragments: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("thermomap calibrate: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_points_that_are_not_vlp16_returns_are_refused(
    simulated: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, plates = simulated
    tilted = [
        PlaneObservation(
            o.normal_cam,
            o.distance_cam_m,
            o.points_lidar * np.array([1.0, 1.0, 1.06]),  # 6 % taller: 0.5° off at 9° elevation
            pair_id=o.pair_id,
        )
        for o in plates.observations
    ]
    dataset = write_dataset(tmp_path / "ds", tilted)
    out = tmp_path / "c.yml"
    code, _, err = _run([str(dataset), "--out", str(out), "--overlays", "0", "--ring-offsets"], capsys)
    _one_line(code, err, "not within 0.4° of a laser elevation", "give the clouds' ring field")
    assert not out.exists()


def test_too_few_rings_are_refused(
    simulated: tuple[Path, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, plates = simulated
    elevation = [
        np.degrees(np.arcsin(o.points_lidar[:, 2] / np.linalg.norm(o.points_lidar, axis=1)))
        for o in plates.observations
    ]
    narrow = [
        PlaneObservation(o.normal_cam, o.distance_cam_m, o.points_lidar[np.abs(e) < 2], pair_id=o.pair_id)
        for o, e in zip(plates.observations, elevation, strict=True)
        if (np.abs(e) < 2).sum() >= 3
    ]
    dataset = write_dataset(tmp_path / "ds", narrow)
    out = tmp_path / "c.yml"
    code, _, err = _run([str(dataset), "--out", str(out), "--overlays", "0", "--ring-offsets"], capsys)
    _one_line(code, err, "only 2 laser rings have >= 50 points", "ring offsets need more than 2")
    assert not out.exists()
