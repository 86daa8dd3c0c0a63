"""The Calibration object: file round trip, camera, refusals, and its ring-offset corrections."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import thermomap
from thermomap.camera import Intrinsics
from thermomap.cli.simulate import SCENARIOS as CLI_SCENARIOS
from thermomap.errors import InputError
from thermomap.geometry import Transform, rotation_from_rpy
from thermomap.io.calibration_file import RingRangeOffsets, read_calibration
from thermomap.pipeline import SCENARIOS, Calibration
from thermomap.types import PointCloud


def _intrinsics(width: int = 640, height: int = 480) -> Intrinsics:
    K = np.array([[520.0, 0.0, 322.5], [0.0, 518.0, 241.0], [0.0, 0.0, 1.0]])
    return Intrinsics("pinhole", K, np.array([-0.3, 0.1, 1e-3, -1e-3, 0.0]), width, height)


def _offsets() -> RingRangeOffsets:
    offsets = np.linspace(-0.02, 0.02, 16)
    offsets[[0, 15]] = 0.0
    return RingRangeOffsets(
        np.arange(-15.0, 16.0, 2.0), offsets, np.full(16, 1e-3), np.full(16, 50, dtype=np.int64), "test gauge"
    )


def _calibration() -> Calibration:
    T = Transform(rotation_from_rpy(-1.6, 0.02, -1.55), np.array([0.02, 0.11, -0.01]))
    covariance = np.diag([1e-6, 2e-6, 3e-6, 1e-6, 1e-6, 4e-6])
    return Calibration(
        _intrinsics(), T, covariance, _offsets(), provenance={"pairs": 12, "parentFrame": "lidar_top"}
    )


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    cal = _calibration()
    path = cal.save(tmp_path / "calibration_file.yml")
    back = Calibration.load(path)
    assert back.source == path
    assert back.T_cam_lidar is not None and cal.T_cam_lidar is not None
    np.testing.assert_allclose(back.T_cam_lidar.matrix, cal.T_cam_lidar.matrix, atol=1e-12)
    np.testing.assert_allclose(back.covariance, cal.covariance)  # type: ignore[arg-type]
    np.testing.assert_allclose(back.intrinsics.K, cal.intrinsics.K)
    assert back.ring_offsets is not None
    np.testing.assert_allclose(back.ring_offsets.offsets_m, _offsets().offsets_m)
    assert back.provenance["pairs"] == 12
    assert back.static_transform().parent_frame == "lidar_top"  # the frames it was calibrated in
    # the file is the contract's: the plain reader sees the same extrinsic
    assert np.allclose(read_calibration(path).T_cam_lidar, cal.T_cam_lidar.matrix)  # type: ignore[arg-type]


def test_intrinsics_only_calibration_refuses_what_needs_an_extrinsic(tmp_path: Path) -> None:
    path = Calibration(_intrinsics(), rms_px=0.2).save(tmp_path / "thermal_intrinsics.yml")
    cal = Calibration.load(path)
    assert not cal.has_extrinsic and cal.rms_px == pytest.approx(0.2)
    with pytest.raises(
        InputError, match=r"thermal_intrinsics.yml: has no extrinsicRotTrans .* mapping needs"
    ):
        cal.extrinsic("mapping")
    with pytest.raises(InputError, match="no such calibration file"):
        Calibration.load(tmp_path / "missing.yml")
    with pytest.raises(InputError, match="is a folder"):
        cal.save(tmp_path)


def test_camera_for_takes_the_image_size_only_when_the_file_has_none() -> None:
    cal = _calibration()
    assert cal.camera_for(640, 480) is cal.camera()
    with pytest.raises(InputError, match="images are 320x240 but the calibration is for 640x480"):
        cal.camera_for(320, 240)
    sizeless = Calibration(_intrinsics(0, 0))
    camera = sizeless.camera_for(320, 240)
    assert (camera.width, camera.height) == (320, 240)
    assert sizeless.camera_for(320, 240) is camera  # built once per size


def test_lidar_points_moves_every_point_along_its_ray_by_its_rings_offset() -> None:
    rng = np.random.default_rng(20261222)
    cal = _calibration()
    ring = rng.integers(0, 16, 500).astype(np.uint16)
    elevation = np.radians(-15.0 + 2.0 * ring)
    azimuth = rng.uniform(-np.pi, np.pi, 500)
    rng_m = rng.uniform(1.0, 20.0, 500)
    points = rng_m[:, None] * np.column_stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    cloud = PointCloud(points, {"ring": ring}, 7, "velodyne")
    corrected = cal.lidar_points(cloud)
    moved = np.linalg.norm(points, axis=1) - np.linalg.norm(corrected.points, axis=1)
    np.testing.assert_allclose(moved, _offsets().offsets_m[ring], atol=1e-12)
    assert (corrected.stamp_ns, corrected.frame_id) == (7, "velodyne")
    assert cal.ring_offsets_applied == 14
    plain = Calibration(cal.intrinsics, cal.T_cam_lidar)
    assert plain.lidar_points(cloud) is cloud  # no offsets: no cost
    with pytest.raises(
        InputError, match=r"scan.pcd: cloud at 7 ns: ring field holds rings 20 … 20, .* cover rings 0 … 15"
    ):
        cal.lidar_points(PointCloud(points, {"ring": np.full(500, 20, np.uint16)}, 7), "scan.pcd")


def test_map_frame_reads_the_temperature_where_each_point_projects() -> None:
    rng = np.random.default_rng(20261223)
    cal = Calibration(_intrinsics(), _calibration().T_cam_lidar)
    T = cal.extrinsic()
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    image_k = 290.0 + 0.02 * u + 0.01 * v  # a linear image: bilinear reading is exact
    pixels = np.column_stack([rng.uniform(50, 590, 300), rng.uniform(50, 430, 300)])
    rays = cal.camera().unproject(pixels)
    points_cam = rays * rng.uniform(2.0, 6.0, (300, 1)) / rays[:, 2:3]
    cloud = PointCloud(T.inverse().apply(points_cam))
    mapped = thermomap.map_frame(cloud, image_k, cal, occlusion=False)
    expected = 290.0 + 0.02 * pixels[:, 0] + 0.01 * pixels[:, 1]
    np.testing.assert_allclose(mapped.cloud.fields["temperature"], expected, atol=1e-6)
    np.testing.assert_allclose(mapped.cloud.points, cloud.points)
    with pytest.raises(InputError, match="has no extrinsicRotTrans"):
        thermomap.map_frame(cloud, image_k, Calibration(_intrinsics()))


def test_the_top_package_exports_every_stage_lazily() -> None:
    for name in thermomap.__all__:
        assert getattr(thermomap, name) is not None
    assert {"acquire", "calibrate", "verify", "map_frame", "simulate", "Calibration"} <= set(dir(thermomap))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = thermomap.nope  # type: ignore[attr-defined]
    # the top package imports nothing heavy until a stage is used (the CLI's --help stays instant)
    code = "import sys, thermomap; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_cli_offers_the_simulators_scenarios() -> None:
    assert tuple(CLI_SCENARIOS) == tuple(SCENARIOS)
