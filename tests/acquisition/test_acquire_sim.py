"""``thermomap acquire`` and ``thermomap calibrate`` on simulated recordings, scored against the truth."""

from __future__ import annotations

import contextlib
import io
import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from thermomap.acquisition.dataset import read_dataset
from thermomap.calib.dataset_solve import errors_to
from thermomap.cli.main import main
from thermomap.geometry import Plane, Transform, rotation_from_quat_xyzw
from thermomap.io.calibration_file import CalibrationFile, read_calibration
from thermomap.io.clouds import read_cloud
from thermomap.testing.acquire_runs import SimRun


def _pattern(run: SimRun, entry: dict[str, Any]) -> dict[str, Any]:
    loaded: dict[str, Any] = yaml.safe_load((run.dataset / entry["pattern_points"]).read_text())
    return loaded


def _pose_of(run: SimRun, entry: dict[str, Any]) -> int:
    """The one static pose every scan and every averaged image of a pair was taken at."""
    cloud_pose = {int(run.arrays["cloud_pose_index"][c]) for c in entry["clouds"]}
    image_pose = {int(run.arrays["image_pose_index"][i]) for i in _pattern(run, entry)["image_indices"]}
    assert len(cloud_pose) == 1 and cloud_pose == image_pose, (entry["id"], cloud_pose, image_pose)
    (pose,) = cloud_pose
    assert pose >= 0, entry["id"]
    return pose


def _angle_deg(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b)))))


@pytest.mark.parametrize("name", ["plate_run", "trihedron_run"])
def test_static_poses_become_pairs_and_moving_scans_never_do(
    name: str, request: pytest.FixtureRequest
) -> None:
    run: SimRun = request.getfixturevalue(name)
    manifest = run.manifest()
    n_poses = len(run.truth["poses"])
    poses = [_pose_of(run, entry) for entry in manifest["pairs"]]
    # One pair per static pose, at least 90 % of them found.
    assert len(set(poses)) == len(poses)
    assert len(poses) >= math.ceil(0.9 * n_poses)
    cloud_pose = run.arrays["cloud_pose_index"]
    synchronised = manifest["synchronised"]
    assert len(synchronised) == len(cloud_pose)
    valid = [s for s in synchronised if s["status"] == "valid"]
    assert valid and all(cloud_pose[s["cloud"]] >= 0 for s in valid)
    assert all(s["pair"] is not None for s in valid)
    rejected = [s for s in synchronised if s["status"] == "rejected"]
    assert all(s["reason"] and s["pair"] is None for s in rejected)
    # Every scan taken while the target moved is rejected, with a reason about motion or the target.
    moving = [s for s in synchronised if cloud_pose[s["cloud"]] < 0]
    assert moving and all(s["status"] == "rejected" for s in moving)
    # The synchronised image is the nearest one, within 20 ms.
    stamps = run.arrays["image_stamps_ns"]
    for s in valid:
        assert abs(s["dt_ns"]) <= 20_000_000
        assert s["image_stamp_ns"] == stamps[s["image"]]
        assert abs(s["dt_ns"]) == np.min(np.abs(stamps - s["cloud_stamp_ns"]))
    summary = manifest["summary"]
    assert summary["calibration_pairs"] == len(poses) and summary["valid_pairs"] == len(valid)
    assert sum(summary["rejections"].values()) == len(rejected)
    assert f"{len(poses)} calibration pairs from {len(valid)} of {len(synchronised)}" in run.stdout
    assert re.search(r"processed [\d.]+ s of recording in [\d.]+ s \([\d.]+x real time", run.stdout)


@pytest.mark.parametrize("name", ["plate_run", "trihedron_run"])
def test_plane_equations_agree_with_the_truth(name: str, request: pytest.FixtureRequest) -> None:
    run: SimRun = request.getfixturevalue(name)
    for entry in run.manifest()["pairs"]:
        truth = run.truth["poses"][_pose_of(run, entry)]
        cam_truth = [Plane(p["normal"], p["distance_m"]) for p in truth["planes_cam"]]
        lidar_truth = [Plane(p["normal"], p["distance_m"]) for p in truth["planes_lidar"]]
        pattern = _pattern(run, entry)
        assert pattern["images_averaged"] >= 5
        for plane, files in zip(pattern["planes_cam"], entry["planes"], strict=True):
            cam = Plane(plane["normal"], plane["distance_m"])
            # The camera face and the LiDAR face stored as plane j are the same physical face.
            face = int(np.argmin([cam.angle_to(t, sign_agnostic=True) for t in cam_truth]))
            points = read_cloud(run.dataset / files["file"]).points
            lidar = Plane.from_points(points)
            assert int(np.argmin([lidar.angle_to(t, sign_agnostic=True) for t in lidar_truth])) == face
            # Camera: the mean of >= 5 frames; errors of hundredths of a degree and tenths of a millimetre.
            assert math.degrees(cam.angle_to(cam_truth[face], sign_agnostic=True)) < 0.1
            assert abs(cam.distance - cam_truth[face].distance) < 0.002
            # LiDAR: hundreds to thousands of points with 1.5 cm range noise, all on the face (no bias); the
            # fitted plane's tilt within 4 of its standard errors (noise over the points' narrowest spread).
            residuals = lidar_truth[face].signed_distance(points)
            rms = float(np.sqrt(np.mean(residuals**2)))
            assert abs(float(np.mean(residuals))) < 0.003 and rms < 0.02
            spread = np.sqrt(np.linalg.eigvalsh(np.cov(points.T))[1])  # narrowest in-plane spread
            sigma_tilt_rad = rms / (np.sqrt(points.shape[0]) * spread)
            assert lidar.angle_to(lidar_truth[face], sign_agnostic=True) < 4 * sigma_tilt_rad + math.radians(
                0.05
            )
            scans = read_cloud(run.dataset / files["file"]).fields["scan"]
            assert set(np.unique(scans).tolist()) <= set(entry["clouds"])


def _calibrate(run: SimRun, out: Path, *extra: str) -> tuple[Transform, CalibrationFile, str]:
    stream = io.StringIO()
    with contextlib.redirect_stdout(stream):
        assert main(["-q", "calibrate", str(run.dataset), "--out", str(out), *extra]) == 0
    calib = read_calibration(out)
    assert calib.T_cam_lidar is not None
    return Transform.from_matrix(calib.T_cam_lidar), calib, stream.getvalue()


@pytest.mark.parametrize(
    ("name", "max_rotation_deg", "max_translation_m"),
    [("plate_run", 0.5, 0.015), ("trihedron_run", 0.2, 0.006)],
)
def test_calibration_against_the_truth(
    name: str,
    max_rotation_deg: float,
    max_translation_m: float,
    request: pytest.FixtureRequest,
    tmp_path: Path,
) -> None:
    run: SimRun = request.getfixturevalue(name)
    out = tmp_path / "calibration_file.yml"
    T, calib, stdout = _calibrate(run, out, "--leave-one-out")
    rotation_deg, translation_m = errors_to(T, run.T_true)
    std_rot = np.asarray(calib.extra["stdRotationDeg"], dtype=float)
    std_t = np.asarray(calib.extra["stdTranslationM"], dtype=float)
    print(
        f"{name}: error {rotation_deg:.3f} deg / {1000 * translation_m:.1f} mm; sigma {std_rot} deg, {std_t} m"
    )
    assert rotation_deg < max_rotation_deg
    assert translation_m < max_translation_m
    # The reported sigma is not optimistic: the error is within 3 sigma of the total.
    assert rotation_deg < 3 * float(np.linalg.norm(std_rot))
    assert translation_m < 3 * float(np.linalg.norm(std_t))
    assert calib.covariance is not None and np.all(np.linalg.eigvalsh(calib.covariance) > 0)
    assert "leave-one-out" in stdout and "uncertainty (1 σ)" in stdout
    assert np.asarray(calib.extra["leaveOneOutStdRotationDeg"]).shape == (3,)


def test_outputs_beside_the_calibration_file(plate_run: SimRun, tmp_path: Path) -> None:
    out = tmp_path / "calib" / "calibration_file.yml"
    T, calib, stdout = _calibrate(plate_run, out, "--overlays", "2")
    # The file is in the contract format: LiDAR→camera [R | t] in metres.
    text = out.read_text()
    assert text.startswith("%YAML:1.0") and "extrinsicRotTrans" in text and 'translationUnit: "m"' in text
    assert float(str(calib.extra["pointToPlaneRmsM"])) < 0.02
    # The launch snippet publishes the camera's pose in the LiDAR frame: the inverse of T_cam_lidar.
    launch = (tmp_path / "calib" / "calibration_file.launch").read_text()
    args = re.search(r'args="([^"]+)"', launch)
    assert args is not None
    values = args.group(1).split()
    assert values[7:] == ["velodyne", "thermal_camera"]
    t = np.array(values[:3], dtype=float)
    R = rotation_from_quat_xyzw(np.array(values[3:7], dtype=float))
    T_lidar_cam = T.inverse()
    np.testing.assert_allclose(t, T_lidar_cam.t, atol=2e-6)
    np.testing.assert_allclose(R, T_lidar_cam.R, atol=1e-6)
    assert "inverse" in launch and "static_transform_publisher" in stdout
    overlays = sorted((tmp_path / "calib").glob("calibration_file_overlay_*.png"))
    assert len(overlays) == 2
    picture = cv2.imread(str(overlays[0]), cv2.IMREAD_COLOR)
    # the 640x480 frame, unscaled, inside a picture with a title and a colour bar of the range
    assert picture is not None and picture.shape[0] > 480 and picture.shape[1] > 640 and picture.shape[2] == 3
    assert (picture.std(axis=2) > 10).mean() > 0.005  # coloured LiDAR points were drawn


def test_dataset_reads_back(plate_run: SimRun) -> None:
    dataset = read_dataset(plate_run.dataset.parent)  # the --out folder: its newest dataset
    assert dataset.root == plate_run.dataset
    manifest = plate_run.manifest()
    assert [p.pair_id for p in dataset.pairs] == [e["id"] for e in manifest["pairs"]]
    for pair, entry in zip(dataset.pairs, manifest["pairs"], strict=True):
        pattern = _pattern(plate_run, entry)
        np.testing.assert_allclose(pair.planes.normals_cam[0], pattern["planes_cam"][0]["normal"])
        assert pair.planes.points_lidar[0].shape[0] == entry["planes"][0]["points"]
        frame = pair.read_image()
        assert frame.encoding == "mono16" and frame.image.shape == (480, 640)
        assert pair.mean_image is not None and pair.mean_image.suffix == ".tiff"
        scan = pair.read_scan()
        assert scan is not None and len(scan) > 10_000


def test_per_scan_pairs(plate_run: SimRun, tmp_path: Path, acquire_cli: Any) -> None:
    dataset, _ = acquire_cli(plate_run.folder, "plate", tmp_path, "--per-scan")
    manifest = yaml.safe_load((dataset / "dataset.yml").read_text())
    aggregated = plate_run.manifest()
    assert len(manifest["pairs"]) > len(aggregated["pairs"])
    cloud_pose = plate_run.arrays["cloud_pose_index"]
    for entry in manifest["pairs"]:
        assert len(entry["clouds"]) == 1 and entry["images"] == 1 and entry["mean_image"] is None
        assert cloud_pose[entry["clouds"][0]] >= 0


def test_every_radiometric_raw_image_has_a_viewable_false_colour_copy(plate_run: SimRun) -> None:
    manifest = plate_run.manifest()
    for entry in manifest["pairs"]:
        view = plate_run.dataset / entry["view_image"]
        picture = cv2.imread(str(view), cv2.IMREAD_UNCHANGED)
        raw = cv2.imread(str(plate_run.dataset / entry["raw_image"]), cv2.IMREAD_UNCHANGED)
        assert raw.dtype == np.uint16 and picture.dtype == np.uint8
        assert picture.shape == (*raw.shape, 3)
        assert picture.std() > 20  # the plate stands out, not a blank grey picture
