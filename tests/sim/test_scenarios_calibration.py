"""The calibration scenarios against physics, OpenCV and the project's own readers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from thermomap.camera import camera_from_intrinsics
from thermomap.geometry import Transform
from thermomap.io.bags import BagReader
from thermomap.io.calibration_file import read_calibration
from thermomap.sim.recording import write_recording
from thermomap.sim.scenarios import (
    CalibrationOptions,
    IntrinsicsOptions,
    simulate_calibration,
    simulate_intrinsics,
)
from thermomap.targets import PlateTarget, load_target
from thermomap.topics import DEFAULT_CLOUD_TOPIC as CLOUD_TOPIC
from thermomap.topics import DEFAULT_IMAGE_TOPIC as IMAGE_TOPIC


@pytest.fixture(scope="module")
def plate_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = simulate_calibration("plate", CalibrationOptions(poses=3, hold_s=0.5, move_s=0.4), seed=3)
    return write_recording(rec, tmp_path_factory.mktemp("sim") / "plate", ros2=True)


@pytest.fixture(scope="module")
def intrinsics_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = simulate_intrinsics(IntrinsicsOptions(poses=8, hold_s=0.12, move_s=0.08), seed=5)
    return write_recording(rec, tmp_path_factory.mktemp("sim") / "intr")


def _truth(run: Path) -> tuple[dict[str, Any], Any]:
    return yaml.safe_load((run / "ground_truth.yml").read_text()), np.load(run / "ground_truth.npz")


def test_outputs_and_both_bags_read_back(plate_run: Path) -> None:
    truth, arrays = _truth(plate_run)
    assert {p.name for p in plate_run.iterdir()} >= {
        "plate.bag",
        "plate_ros2",
        "target.yml",
        "ground_truth.yml",
        "ground_truth.npz",
        "true_intrinsics.yml",
        "true_calibration.yml",
    }
    for bag_path in (plate_run / "plate.bag", plate_run / "plate_ros2"):
        with AnyReader([bag_path]) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts[IMAGE_TOPIC] == len(arrays["image_stamps_ns"]) == truth["counts"]["images"]
        assert counts[CLOUD_TOPIC] == len(arrays["cloud_stamps_ns"]) == truth["counts"]["clouds"]
        with BagReader(bag_path) as bag:
            stamps = [f.stamp_ns for f in bag.images(IMAGE_TOPIC)]
            cloud_stamps = [c.stamp_ns for c in bag.clouds(CLOUD_TOPIC)]
        np.testing.assert_array_equal(stamps, arrays["image_stamps_ns"])
        np.testing.assert_array_equal(cloud_stamps, arrays["cloud_stamps_ns"])
    calib = read_calibration(plate_run / "true_calibration.yml")
    assert calib.T_cam_lidar is not None
    np.testing.assert_allclose(calib.T_cam_lidar, np.array(truth["T_cam_lidar"]), atol=1e-12)


def test_clocks_and_static_flags(plate_run: Path) -> None:
    _, arrays = _truth(plate_run)
    image_dt = np.diff(arrays["image_stamps_ns"]) / 1e9
    cloud_dt = np.diff(arrays["cloud_stamps_ns"]) / 1e9
    assert abs(np.median(image_dt) - 0.04) < 0.002 and abs(np.median(cloud_dt) - 0.1) < 0.003
    assert image_dt.min() > 0 and cloud_dt.min() > 0
    # Both static and moving stamps; images taken during a static cloud's sweep show the same pose.
    idx = arrays["cloud_pose_index"]
    assert (idx >= 0).any() and (idx < 0).any()
    img_idx = arrays["image_pose_index"]
    for k in np.flatnonzero(idx >= 0):
        start = arrays["cloud_stamps_ns"][k]
        during = (arrays["image_stamps_ns"] >= start) & (arrays["image_stamps_ns"] <= start + 100_000_000)
        assert during.sum() >= 2 and (img_idx[during] == idx[k]).all()


def test_static_clouds_lie_on_the_true_plate_plane(plate_run: Path) -> None:
    _, arrays = _truth(plate_run)
    target = load_target(plate_run / "target.yml")
    assert isinstance(target, PlateTarget)
    with BagReader(plate_run / "plate.bag") as bag:
        clouds = list(bag.clouds(CLOUD_TOPIC))
    residuals = []
    for cloud, pose, T in zip(
        clouds, arrays["cloud_pose_index"], arrays["T_lidar_target_clouds"], strict=True
    ):
        if pose < 0:
            continue
        local = Transform.from_matrix(T).inverse().apply(cloud.points)
        w, h = target.plate_size_m
        inside = (
            (local[:, 0] > 0.03) & (local[:, 0] < w - 0.03) & (local[:, 1] > 0.03) & (local[:, 1] < h - 0.03)
        )
        on = inside & (np.abs(local[:, 2]) < 0.1)
        assert on.sum() > 40
        assert set(np.unique(cloud.fields["ring"][on])).__len__() >= 4
        residuals.append(local[on, 2])
    r = np.concatenate(residuals)
    # Range noise (1.5 cm) along rays at an angle to the plate: the out-of-plane spread stays below it.
    assert abs(r.mean()) < 0.003 and 0.005 < r.std() < 0.016


def test_ring_elevations_are_the_vlp16_table(plate_run: Path) -> None:
    with BagReader(plate_run / "plate.bag") as bag:
        cloud = next(iter(bag.clouds(CLOUD_TOPIC)))
    p, ring = cloud.points, cloud.fields["ring"]
    elevation = np.degrees(np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])))
    for r in range(16):
        # Noise along the ray leaves the elevation untouched (the room is > 1 m away).
        np.testing.assert_allclose(np.median(elevation[ring == r]), -15.0 + 2.0 * r, atol=0.02)
    assert len(cloud) > 16 * 1700  # a closed room returns nearly every firing


def test_checkerboard_corners_found_by_opencv_agree_with_truth(intrinsics_run: Path) -> None:
    _, arrays = _truth(intrinsics_run)
    target = load_target(intrinsics_run / "target.yml")
    assert isinstance(target, PlateTarget)
    calib = read_calibration(intrinsics_run / "true_calibration.yml")
    camera = camera_from_intrinsics(calib.intrinsics)
    with BagReader(intrinsics_run / "intrinsics.bag") as bag:
        frames = list(bag.images(IMAGE_TOPIC))
    errors = []
    seen = set()
    for frame, kind, pose, T in zip(
        frames, arrays["image_kind"], arrays["image_pose_index"], arrays["T_cam_target_images"], strict=True
    ):
        if kind != "full" or pose in seen:
            continue
        seen.add(pose)
        kelvin = frame.temperature_k()
        lo, hi = np.percentile(kelvin, [0.5, 99.5])
        img8 = np.clip((kelvin - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
        big = cv2.resize(img8, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
        found, corners = cv2.findChessboardCornersSB(
            big, target.pattern.inner_corners, flags=cv2.CALIB_CB_ACCURACY
        )
        assert found
        detected = (corners.reshape(-1, 2) + 0.5) / 2 - 0.5
        expected, _ = camera.project(Transform.from_matrix(T).apply(target.object_points()))
        if np.linalg.norm(detected[0] - expected[0]) > np.linalg.norm(detected[0] - expected[-1]):
            detected = detected[::-1]  # the symmetric board's 180° ambiguity
        errors.append(np.linalg.norm(detected - expected, axis=1))
    err = np.concatenate(errors)
    assert len(errors) >= 4
    assert err.mean() < 0.15 and err.max() < 0.3, (err.mean(), err.max())


def test_intrinsics_truth_marks_bad_views(intrinsics_run: Path) -> None:
    _, arrays = _truth(intrinsics_run)
    kinds = set(arrays["image_kind"].tolist())
    assert kinds == {"full", "cut", "small", "absent", "moving"}
