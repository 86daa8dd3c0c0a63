"""The CLI: --help, python -m thermomap, and bad input as a new user would try it.

Every bad input gives exactly one line on stderr naming the file, exit code 2, no traceback.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from thermomap.acquisition.dataset import MANIFEST
from thermomap.cli.main import SUBCOMMANDS, main
from thermomap.io.bags import BagWriter
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.io.ros_messages import typestore_for
from thermomap.testing.acquire_runs import plate_dataset
from thermomap.types import PointCloud, ThermalFrame

SEED_CALIBRATION = """%YAML:1.0
calibrationDate: "Mon Jun 13 17:40:09 2016\\n"
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 7.9779318641666737e+02, 0., 3.9059562691094516e+02,
           0., 7.9779318641666737e+02, 2.8346012164769610e+02,
           0., 0., 1. ]
distCoeffs: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -1.1367139173063034e-01, -6.8754577114807203e-01,
            9.9828733379039186e-04, 6.7004617733327334e-03,
            1.8637294421462314e+00 ]
extrinsicRotTrans: !!opencv-matrix
   rows: 3
   cols: 4
   dt: f
   data: [ -2.02291012e-02, -1.30996799e+00, -3.50462832e-03,
            8.42574081e+01, -4.25581560e-02, 5.14101516e-03,
           -9.01831210e-01, -6.02842426e+00, 9.46532905e-01,
           -3.29444781e-02, -4.46327366e-02, 1.28000809e+02 ]
"""


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, path: Path, fragment: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert str(path) in lines[0] and fragment in lines[0], lines[0]


def test_help_lists_the_subcommands() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "thermomap", "--help"], capture_output=True, text=True, check=True
    )
    for name in SUBCOMMANDS:
        assert name in result.stdout


def test_no_subcommand_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli([], capsys)
    assert code == 2 and "usage" in out


def test_seed_calibration_loads_with_warnings(tmp_path: Path) -> None:
    path = tmp_path / "calibration_file.yml"
    path.write_text(SEED_CALIBRATION)
    result = subprocess.run(
        [sys.executable, "-m", "thermomap", "inspect", str(path)], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert "(0.0843, -0.0060, 0.1280) m" in result.stdout
    assert "millimetres" in result.stderr and "nearest rotation" in result.stderr


def test_cloud_and_image_summaries(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cloud = PointCloud(np.array([[1.0, 2, 3], [4, 5, 6]]), {"ring": np.array([0, 15], np.uint16)})
    write_cloud(tmp_path / "c.pcd", cloud)
    code, out, _ = run_cli(["inspect", str(tmp_path / "c.pcd")], capsys)
    assert code == 0 and "2 points" in out and "ring" in out
    frame = ThermalFrame(np.full((4, 6), 30000, np.uint16), "mono16")
    write_image(tmp_path / "f.png", frame)
    code, out, _ = run_cli(["inspect", str(tmp_path / "f.png")], capsys)
    assert code == 0 and "6x4 mono16" in out and "300.00 .. 300.00 K" in out


def test_non_existent_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "missing.bag"
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "no such file")


def test_truncated_pcd(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(1)
    path = tmp_path / "scan.pcd"
    write_cloud(path, PointCloud(rng.normal(size=(500, 3))), encoding="ascii")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "truncated")


def test_malformed_yaml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "target.yml"
    path.write_text("type: plate\nplate_size_m: [0.56, 0.70\n")
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "YAML")


def test_malformed_calibration_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "calibration_file.yml"
    path.write_text(SEED_CALIBRATION.replace("rows: 5", "rows: 4"))
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "matrix data has 5 values, expected 4")


def test_target_whose_pattern_does_not_fit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "target.yml"
    path.write_text(
        "type: plate\nplate_size_m: [0.30, 0.30]\n"
        "pattern: {kind: checkerboard, inner_corners: [7, 9], square_m: 0.06, origin_m: [0.10, 0.08]}\n"
    )
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "fit")


def _write_bag(path: Path, image_msg: Any | None = None) -> None:
    with BagWriter(path) as bag:
        bag.write_cloud("/velodyne_points", PointCloud(np.array([[1.0, 0, 0]]), stamp_ns=10))
        if image_msg is not None:
            bag.write("/camnode/image_raw", "sensor_msgs/msg/Image", 20, image_msg)


def test_bag_without_the_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rec.bag"
    _write_bag(path)
    code, out, _ = run_cli(["inspect", str(path)], capsys)
    assert code == 0 and "/velodyne_points" in out
    code, _, err = run_cli(["inspect", str(path), "--image-topic", "/camnode/image_raw"], capsys)
    assert_one_line_error(code, err, path, "/camnode/image_raw")
    assert "/velodyne_points" in err  # the topics that do exist are listed


def test_image_with_wrong_step(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = typestore_for(1)
    header = store.types["std_msgs/msg/Header"](
        seq=0, stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="thermal"
    )
    msg = store.types["sensor_msgs/msg/Image"](
        header=header,
        height=4,
        width=6,
        encoding="mono16",
        is_bigendian=0,
        step=6,  # a mono16 row of 6 pixels needs 12 bytes
        data=np.zeros(24, np.uint8),
    )
    path = tmp_path / "rec.bag"
    _write_bag(path, msg)
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "step")


def test_random_bytes_are_not_a_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rec.bag"
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert code == 2 and str(path) in err and len(err.strip().splitlines()) == 1


def test_unknown_file_kind(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("hello")
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "unknown kind")


def test_a_dataset_folder_is_described(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset = Path(shutil.copytree(plate_dataset(tmp_path_factory.getbasetemp()), tmp_path / "out" / "ds"))
    manifest = yaml.safe_load((dataset / MANIFEST).read_text())
    manifest["pairs"][0]["status"] = "rejected"  # as a review with thermomap verify --serve leaves it
    (dataset / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False))
    code, out, err = run_cli(["inspect", str(dataset)], capsys)
    assert code == 0, err
    n = len(manifest["pairs"])
    assert n == 6
    assert f"{n} calibration pairs, 1 rejected in review, {n - 1} used by thermomap calibrate" in out
    assert "target: plate" in out
    width, height = manifest["intrinsics"]["width"], manifest["intrinsics"]["height"]
    assert f"intrinsics: pinhole {width}x{height}" in out
    assert f"source: bag {manifest['source']['path']}" in out
    # acquire's --out folder holding the dataset: the same, naming the dataset folder.
    code, out_parent, err = run_cli(["inspect", str(dataset.parent)], capsys)
    assert code == 0, err
    assert f"dataset {dataset}" in out_parent and f"{n} calibration pairs" in out_parent


def test_a_folder_that_is_no_dataset_nor_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "photos"
    path.mkdir()
    (path / "a.png").write_bytes(b"")
    code, _, err = run_cli(["inspect", str(path)], capsys)
    assert_one_line_error(code, err, path, "neither a ROS 2 bag nor a dataset folder")
