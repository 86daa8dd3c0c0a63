"""The calibration's per-laser range offsets applied to incoming clouds (pipeline.lidar_corrections) and
``map_recording`` with them, end to end on a simulated VLP-16 whose lasers carry known range offsets."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from thermomap.calib.ring_offsets import VLP16_RING_ELEVATIONS_DEG
from thermomap.camera import Intrinsics, PinholeCamera
from thermomap.errors import InputError
from thermomap.io.calibration_file import CalibrationFile, RingRangeOffsets, write_calibration
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.io.images import write_image
from thermomap.pipeline.lidar_corrections import (
    RingOffsetCorrector,
    correct_ring_offsets,
    ring_offset_corrector,
)
from thermomap.pipeline.mapping import MapRunOptions, map_recording
from thermomap.radiometry import DEFAULT_CONSTANTS
from thermomap.sim.lidar import VLP16
from thermomap.sim.materials import Material
from thermomap.sim.primitives import Box
from thermomap.sim.rig import random_T_cam_lidar
from thermomap.sim.scene import Scene
from thermomap.sim.textures import Texture
from thermomap.sim.thermal import render_thermal
from thermomap.types import PointCloud, ThermalFrame

FloatArray = npt.NDArray[np.float64]
TABLE_DEG = np.array(VLP16_RING_ELEVATIONS_DEG)


def ring_table(offsets_m: npt.ArrayLike) -> RingRangeOffsets:
    """A calibration's entry with these (L,) offsets; rings with offset 0 count as not estimated."""
    offsets = np.asarray(offsets_m, dtype=np.float64)
    estimated = offsets != 0
    return RingRangeOffsets(
        TABLE_DEG, offsets, np.where(estimated, 7e-4, np.nan), np.where(estimated, 200, 0), "test"
    )


def rays_on_rings(rng: np.random.Generator, n: int) -> tuple[npt.NDArray[np.uint16], FloatArray]:
    """(n,) rings and (n, 3) unit rays at the VLP-16 elevations, any azimuth."""
    ring = rng.integers(0, TABLE_DEG.size, n).astype(np.uint16)
    el, az = np.radians(TABLE_DEG[ring]), rng.uniform(-np.pi, np.pi, n)
    return ring, np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


RNG_SEED = 20260601  # seeds the rng fixture of tests/conftest.py


def test_corrected_exactly_along_the_rays(rng: np.random.Generator) -> None:
    ring, rays = rays_on_rings(rng, 5000)
    true_range_m = rng.uniform(0.5, 40.0, ring.size)
    offsets = rng.uniform(-0.03, 0.03, TABLE_DEG.size)
    offsets[[0, 15]] = 0.0  # rings the calibration did not estimate
    measured = (true_range_m + offsets[ring])[:, None] * rays
    intensity = rng.uniform(0, 100, ring.size).astype(np.float32)
    cloud = PointCloud(measured, {"ring": ring, "intensity": intensity}, 123, "velodyne")
    out = ring_offset_corrector(ring_table(offsets))(cloud)
    np.testing.assert_allclose(out.points, true_range_m[:, None] * rays, rtol=0, atol=1e-12)
    untouched = np.isin(ring, [0, 15])
    assert untouched.any()
    np.testing.assert_array_equal(out.points[untouched], measured[untouched])
    assert out is not cloud and out.stamp_ns == 123 and out.frame_id == "velodyne"
    assert out.fields.keys() == cloud.fields.keys() and out.fields["ring"] is ring
    np.testing.assert_array_equal(cloud.points, measured)  # the input is not modified
    # Without the ring field the rings come from the elevations: the same correction.
    bare = PointCloud(measured, {"intensity": intensity}, 123, "velodyne")
    inferred = correct_ring_offsets(bare, ring_table(offsets))
    np.testing.assert_allclose(inferred.points, out.points, rtol=0, atol=1e-12)
    assert set(inferred.fields) == {"intensity"}


def test_no_offsets_is_the_same_object_and_the_log_line_comes_once(
    rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    ring, rays = rays_on_rings(rng, 100)
    cloud = PointCloud(3.0 * rays, {"ring": ring})
    assert ring_offset_corrector(None)(cloud) is cloud
    assert correct_ring_offsets(cloud, None) is cloud
    assert ring_offset_corrector(ring_table(np.zeros(16)))(cloud) is cloud  # nothing to apply
    offsets = np.zeros(16)
    offsets[3:9] = 0.01
    with caplog.at_level(logging.INFO, logger="thermomap.pipeline.lidar_corrections"):
        correct = ring_offset_corrector(ring_table(offsets), "calibration_file.yml")
        for _ in range(3):
            correct(cloud)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "calibration_file.yml" in lines[0] and "6 of 16 rings" in lines[0], lines
    assert isinstance(correct, RingOffsetCorrector) and correct.num_applied == 6


def test_unknown_rings_are_refused_naming_the_input(rng: np.random.Generator) -> None:
    correct = ring_offset_corrector(ring_table(np.full(16, 0.01)))
    ring, rays = rays_on_rings(rng, 50)
    off = rays.copy()
    off[7] = [np.cos(0.0), 0.0, np.sin(0.0)]  # 0° elevation: 1° from the nearest laser
    with pytest.raises(InputError, match=r"scan\.pcd: cloud at 5 ns: 1 of 50 points .*give the clouds' ring"):
        correct(PointCloud(4.0 * off, stamp_ns=5), "scan.pcd")
    with pytest.raises(InputError, match=r"scan\.pcd: .*rings 0 … 31, but the calibration's offsets cover"):
        correct(PointCloud(4.0 * rays, {"ring": np.arange(50) % 32}), "scan.pcd")
    with pytest.raises(InputError, match=r"scan\.pcd: .*ring must hold laser numbers \(whole numbers >= 0\)"):
        correct(PointCloud(4.0 * rays, {"ring": ring + 0.5}), "scan.pcd")


# ------------------------------------------------------------------------- end to end, simulated VLP-16

BLACK = Material("black", n=1.0, k=0.0, lidar_reflectivity=0.5)
CAMERA = Intrinsics(
    "pinhole", np.array([[400.0, 0.0, 161.0], [0.0, 401.0, 118.5], [0.0, 0.0, 1.0]]), np.zeros(5), 320, 240
)
#: Range offsets of the 16 lasers, firing order (laser id 0 first), metres; laser 5 has none.
LASER_OFFSETS_M = (
    0.04,
    -0.03,
    0.025,
    -0.04,
    0.035,
    0.0,
    -0.02,
    0.03,
    -0.035,
    0.04,
    -0.025,
    0.02,
    -0.04,
    0.03,
)
LASER_OFFSETS_M = (*LASER_OFFSETS_M, -0.03, 0.035)


def _room() -> Scene:
    """A 3.5 m × 3 m room around the rig, its walls in a 10 K peak-to-peak pattern of 12-15 cm periods: the
    millimetre or two of parallax a few centimetres of range offset give move a point's temperature by a
    tenth of a kelvin."""

    def stripes(s: FloatArray, t: FloatArray) -> FloatArray:
        return 300.0 + 5.0 * np.sin(2 * np.pi * s / 0.12) * np.cos(2 * np.pi * t / 0.15)

    pose = np.eye(4)
    pose[:3, 3] = (-1.5, -1.5, -0.9)
    return Scene([Box((3.5, 3.0, 2.3), Texture(0, stripes), pose)], 295.0, (BLACK,))


def _write_pair(folder: Path, cloud: PointCloud, frame_k: FloatArray) -> Path:
    folder.mkdir()
    write_image(folder / "pose1.tiff", ThermalFrame(frame_k.astype(np.float32), "32FC1", 0, "thermal_camera"))
    write_cloud(folder / "pose1.pcd", cloud, xyz_dtype="float64")
    return folder


def _mapped_k(folder: Path, calibration: Path, out: Path) -> tuple[FloatArray, FloatArray, dict[str, object]]:
    import yaml

    result = map_recording(folder, calibration, out, MapRunOptions(range_k=(290.0, 310.0)))
    (name,) = sorted((out / "pointcloud_intensity").iterdir())
    cloud = read_cloud(name, drop_invalid=False)
    summary = yaml.safe_load((out / "summary.yml").read_text())
    assert result.ring_offsets_applied == summary["ring_offsets_applied"]
    return cloud.fields["temperature"].astype(np.float64), cloud.points, summary


def test_map_with_the_files_ring_offsets_matches_the_offset_free_scan(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    T_cam_lidar = random_T_cam_lidar(rng)
    scene, camera = _room(), PinholeCamera(CAMERA)
    frame = render_thermal(
        scene, camera, T_cam_lidar.inverse().matrix, DEFAULT_CONSTANTS, rng, reflections=False, supersample=1
    ).noisy_k
    clean_lidar, biased_lidar = VLP16(), VLP16(range_offsets_m=LASER_OFFSETS_M)
    clean = clean_lidar.scan(scene, np.eye(4), rng=np.random.default_rng(11)).to_point_cloud()
    biased = biased_lidar.scan(scene, np.eye(4), rng=np.random.default_rng(11)).to_point_cloud()
    np.testing.assert_array_equal(clean.fields["ring"], biased.fields["ring"])  # the same firings
    # The calibration file stores them in ring order (ring 0 the lowest beam).
    ring_offsets = np.zeros(16)
    ring_offsets[biased_lidar.rings] = LASER_OFFSETS_M
    calib = CalibrationFile(CAMERA, T_cam_lidar.matrix, ring_offsets=ring_table(ring_offsets))
    with_offsets, without = tmp_path / "with.yml", tmp_path / "without.yml"
    write_calibration(with_offsets, calib)
    write_calibration(without, CalibrationFile(CAMERA, T_cam_lidar.matrix))
    clean_dir = _write_pair(tmp_path / "clean", clean, frame)
    # The ring field dropped: the rings come from the points' elevations.
    biased_dir = _write_pair(tmp_path / "biased", PointCloud(biased.points, {}), frame)

    ref_k, ref_points, ref_summary = _mapped_k(clean_dir, without, tmp_path / "ref")
    got_k, got_points, got_summary = _mapped_k(biased_dir, with_offsets, tmp_path / "got")
    raw_k, raw_points, _ = _mapped_k(biased_dir, without, tmp_path / "raw")
    assert ref_summary["ring_offsets_applied"] == 0 and got_summary["ring_offsets_applied"] == 15
    # Written clouds hold the corrected points (float32 in the output PCD).
    np.testing.assert_allclose(got_points, ref_points, rtol=0, atol=1e-5)
    assert np.abs(raw_points - ref_points).max() > 0.03
    seen = np.isfinite(ref_k)
    assert seen.sum() > 2000
    np.testing.assert_array_equal(np.isfinite(got_k), seen)
    # Measured (3254 points seen): the corrected scan maps to within 3.1e-5 K of the offset-free one (one
    # float32 step at 300 K); without the offsets the points are off by 0.14 K median, 0.28 K at the 90th
    # percentile, 0.40 K at worst.
    assert np.abs(got_k[seen] - ref_k[seen]).max() < 1e-3
    both = seen & np.isfinite(raw_k)
    raw_err = np.abs(raw_k[both] - ref_k[both])
    assert np.median(raw_err) > 0.05 and raw_err.max() > 0.2, (np.median(raw_err), raw_err.max())
