"""``thermomap calibrate`` on dataset folders written by hand in the documented format (docs/acquisition.md).

Good input gives the truth back; a degenerate set is refused with exit code 1 and one line naming the weak
direction; anything that is not a dataset gives one line and exit code 2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from thermomap.calib.dataset_solve import errors_to
from thermomap.cli.main import main
from thermomap.geometry import Transform, so3_exp
from thermomap.io.calibration_file import read_calibration
from thermomap.testing.plate_dataset import R_NOMINAL, spread_planes, write_plate_dataset

REJECTIONS = {"target moved": 7}  # the acquisition summary of the hand-written datasets


RNG_SEED = 9  # seeds the rng fixture of tests/conftest.py


@pytest.fixture
def truth(rng: np.random.Generator) -> Transform:
    return Transform(so3_exp(rng.normal(0, 0.05, 3)) @ R_NOMINAL, np.array([0.02, 0.1, -0.03]))


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["-q", "calibrate", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code: int, err: str, expected_code: int, *fragments: str) -> None:
    assert code == expected_code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("thermomap calibrate: error: ")
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_a_good_dataset_gives_the_truth_back(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = write_plate_dataset(tmp_path / "ds", spread_planes(rng, 8), truth, rng, REJECTIONS)
    out = tmp_path / "calibration_file.yml"
    code, stdout, err = _run([str(dataset), "--out", str(out), "--leave-one-out", "--overlays", "1"], capsys)
    assert code == 0, err
    calib = read_calibration(out)
    assert calib.T_cam_lidar is not None
    rotation_deg, translation_m = errors_to(Transform.from_matrix(calib.T_cam_lidar), truth)
    assert rotation_deg < 0.3 and translation_m < 0.006
    assert "uncertainty (1 σ)" in stdout and "leave-one-out" in stdout and "rosrun tf2_ros" in stdout
    assert "least determined: " in stdout
    assert (tmp_path / "calibration_file.launch").is_file()
    assert len(list(tmp_path.glob("calibration_file_overlay_*.png"))) == 1


def test_pairs_rejected_in_review_are_skipped(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = write_plate_dataset(tmp_path / "ds", spread_planes(rng, 7), truth, rng, REJECTIONS)
    manifest = yaml.safe_load((dataset / "dataset.yml").read_text())
    # A reviewer rejected pose_003, whose camera plane is 10 cm off (thermomap verify writes `status`).
    bad = dataset / "pattern_points" / "pose_003.yml"
    pattern = yaml.safe_load(bad.read_text())
    pattern["planes_cam"][0]["distance_m"] += 0.10
    bad.write_text(yaml.safe_dump(pattern))
    manifest["pairs"][3]["status"] = "rejected"
    (dataset / "dataset.yml").write_text(yaml.safe_dump(manifest))
    out = tmp_path / "calibration_file.yml"
    code, stdout, err = _run([str(dataset), "--out", str(out), "--overlays", "0"], capsys)
    assert code == 0, err
    assert "skipped 1 pair(s) rejected in review: pose_003" in stdout
    calib = read_calibration(out)
    assert calib.T_cam_lidar is not None and calib.extra["pairs"] == 6
    rotation_deg, translation_m = errors_to(Transform.from_matrix(calib.T_cam_lidar), truth)
    assert rotation_deg < 0.3 and translation_m < 0.006
    for entry in manifest["pairs"]:
        entry["status"] = "rejected"
    (dataset / "dataset.yml").write_text(yaml.safe_dump(manifest))
    code, _, err = _run([str(dataset), "--out", str(out), "--overwrite"], capsys)
    _one_line(code, err, 2, "every calibration pair was rejected in review")


def test_an_existing_out_or_launch_is_refused_unless_overwrite(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = write_plate_dataset(tmp_path / "ds", spread_planes(rng, 6), truth, rng, REJECTIONS)
    out = tmp_path / "calibration_file.yml"
    for existing in (out, out.with_suffix(".launch")):
        existing.write_text("keep me\n")
        code, _, err = _run([str(dataset), "--out", str(out), "--overlays", "0"], capsys)
        _one_line(code, err, 2, str(existing), "exists already", "--overwrite")
        assert existing.read_text() == "keep me\n"
        existing.unlink()
    out.write_text("keep me\n")
    code, _, err = _run([str(dataset), "--out", str(out), "--overlays", "0", "--overwrite"], capsys)
    assert code == 0, err
    assert read_calibration(out).T_cam_lidar is not None


def test_all_poses_facing_the_same_way_are_refused(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    # The plate moved back and forth but always faced the sensors the same way.
    facing = [(np.array([-1.0, 0.05, 0.0]), np.array([1.5 + 0.4 * k, 0.1 * k, 0.0])) for k in range(5)]
    dataset = write_plate_dataset(tmp_path / "ds", facing, truth, rng, REJECTIONS)
    out = tmp_path / "calibration_file.yml"
    code, _, err = _run([str(dataset), "--out", str(out)], capsys)
    _one_line(code, err, 1, "unobservable")
    assert "translation" in err or "rotation" in err
    assert not out.exists()


def test_things_that_are_not_a_dataset(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "calibration_file.yml")
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = _run([str(empty), "--out", out], capsys)
    _one_line(code, err, 2, str(empty), "not a dataset folder")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    code, _, err = _run([str(a_file), "--out", out], capsys)
    _one_line(code, err, 2, "not a dataset folder")
    code, _, err = _run([str(tmp_path / "missing"), "--out", out], capsys)
    _one_line(code, err, 2, "no such dataset folder")

    dataset = write_plate_dataset(tmp_path / "ds", spread_planes(rng, 4), truth, rng, REJECTIONS)
    manifest = yaml.safe_load((dataset / "dataset.yml").read_text())
    code, _, err = _run([str(dataset), "--out", str(tmp_path / "calib.txt")], capsys)
    _one_line(code, err, 2, "--out must be a .yml file")

    (dataset / "pointclouds" / "pose_002_plane0.pcd").unlink()
    code, _, err = _run([str(dataset), "--out", out], capsys)
    _one_line(code, err, 2, "pose_002_plane0.pcd", "missing")

    (dataset / "dataset.yml").write_text(yaml.safe_dump({**manifest, "format": "something else"}))
    code, _, err = _run([str(dataset), "--out", out], capsys)
    _one_line(code, err, 2, "unknown dataset format")

    (dataset / "dataset.yml").write_text("pairs: [unclosed\n")
    code, _, err = _run([str(dataset), "--out", out], capsys)
    _one_line(code, err, 2, "dataset.yml", "not valid YAML")

    (dataset / "dataset.yml").write_text(yaml.safe_dump({**manifest, "pairs": []}))
    code, _, err = _run([str(dataset), "--out", out], capsys)
    _one_line(code, err, 2, "holds no calibration pairs", "7 target moved")


def test_too_few_plates(
    tmp_path: Path, truth: Transform, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = write_plate_dataset(tmp_path / "ds", spread_planes(rng, 2), truth, rng, REJECTIONS)
    code, _, err = _run([str(dataset), "--out", str(tmp_path / "c.yml")], capsys)
    _one_line(code, err, 2, "need at least 3", str(dataset))
