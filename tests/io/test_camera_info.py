"""ROS camera_info YAML: both layouts, the acfr data set's file, round trips, bad files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from thermomap.camera.intrinsics import Intrinsics
from thermomap.errors import InputError
from thermomap.io.camera_info import read_camera_info, write_camera_info

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data"))
ACFR_CAMERA_INFO = DATA / "acfr-vlp16" / "camera_info.yaml"

# What ROS camera_calibration saves (camera_calibration_parsers' YAML writer).
ROS_FILE = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [423.9, 0, 320.5, 0, 422.7, 242.8, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.33, 0.12, 0.0005, -0.0004, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [350.1, 0, 318.2, 0, 0, 380.5, 240.1, 0, 0, 0, 1, 0]
"""


@pytest.mark.skipif(
    not ACFR_CAMERA_INFO.is_file(), reason=f"real data not found at {ACFR_CAMERA_INFO} (set THERMOMAP_DATA)"
)
def test_reads_the_acfr_flat_fisheye_file() -> None:
    intrinsics = read_camera_info(ACFR_CAMERA_INFO)
    assert intrinsics.model == "fisheye" and intrinsics.size == (1920, 1208)
    np.testing.assert_array_equal(
        intrinsics.K, [[1176.93, 0.0, 962.275], [0.0, 1177.72, 612.725], [0.0, 0.0, 1.0]]
    )
    np.testing.assert_array_equal(intrinsics.dist, [-0.0540096, -0.0784275, 0.0959641, -0.0515253])


def test_reads_the_ros_layout(tmp_path: Path) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(ROS_FILE, encoding="utf-8")
    intrinsics = read_camera_info(path)
    assert intrinsics.model == "pinhole" and intrinsics.size == (640, 480)
    assert (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy) == (423.9, 422.7, 320.5, 242.8)
    np.testing.assert_array_equal(intrinsics.dist, [-0.33, 0.12, 0.0005, -0.0004, 0.0])


def test_reads_the_ros2_lowercase_flat_layout(tmp_path: Path) -> None:
    path = tmp_path / "camera.yaml"
    text = "width: 320\nheight: 256\ndistortion_model: plumb_bob\nd: []\n"
    text += "k: [300, 0, 160, 0, 301, 128, 0, 0, 1]\n"
    path.write_text(text, encoding="utf-8")
    intrinsics = read_camera_info(path)
    assert intrinsics.size == (320, 256) and intrinsics.fy == 301.0
    np.testing.assert_array_equal(intrinsics.dist, np.zeros(5))


@pytest.mark.parametrize("model", ["pinhole", "fisheye"])
def test_round_trip(tmp_path: Path, model: str) -> None:
    rng = np.random.default_rng(21)
    K = np.array(
        [[rng.uniform(200, 900), 0.0, rng.uniform(150, 170)], [0, 0, rng.uniform(120, 130)], [0, 0, 1]]
    )
    K[1, 1] = K[0, 0] * 1.01
    dist = rng.normal(scale=0.1, size=4 if model == "fisheye" else 5)
    intrinsics = Intrinsics(model, K, dist, 320, 256)  # type: ignore[arg-type]
    path = tmp_path / "camera_info.yaml"
    write_camera_info(path, intrinsics, camera_name="flir_boson")
    back = read_camera_info(path)
    assert back.model == model and back.size == (320, 256)
    np.testing.assert_array_equal(back.K, K)
    np.testing.assert_array_equal(back.dist, dist)

    raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert raw["camera_name"] == "flir_boson"
    assert raw["distortion_model"] == ("equidistant" if model == "fisheye" else "plumb_bob")
    assert (raw["distortion_coefficients"]["rows"], raw["distortion_coefficients"]["cols"]) == (1, dist.size)
    np.testing.assert_array_equal(np.reshape(raw["rectification_matrix"]["data"], (3, 3)), np.eye(3))
    np.testing.assert_array_equal(
        np.reshape(raw["projection_matrix"]["data"], (3, 4)), np.hstack([K, np.zeros((3, 1))])
    )


def _ros(**changes: object) -> str:
    content = yaml.safe_load(ROS_FILE)
    for key, value in changes.items():
        if value is None:
            del content[key]
        else:
            content[key] = value
    return yaml.safe_dump(content)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("[1, 2]\n", "mapping"),
        ("image_width: 640\ncamera_matrix: {rows: 3\n", "line"),
        (_ros(camera_matrix=None, distortion_coefficients=None), "camera_matrix"),
        (_ros(camera_matrix={"rows": 3, "cols": 3, "data": [1, 2, 3]}), "expected rows*cols = 9"),
        (_ros(camera_matrix={"rows": 2, "cols": 2, "data": [1, 0, 0, 1]}), "camera_matrix must be 3x3"),
        (_ros(camera_matrix={"rows": 3, "cols": 3}), "rows, cols and data"),
        (
            _ros(camera_matrix={"rows": 3, "cols": 3, "data": [1, 0, 0, 0, 1, 0, 0, 0, float("nan")]}),
            "non-finite",
        ),
        (_ros(camera_matrix={"rows": 3, "cols": 3, "data": [1, 0, 0, 0, 1, 0, 0, 0, "x"]}), "numbers"),
        (
            _ros(camera_matrix={"rows": 3, "cols": 3, "data": [1, 0, 0, 0, 1, 0, 1, 0, 1]}),
            "camera matrix must be",
        ),
        (_ros(camera_matrix={"rows": 3, "cols": 3, "data": [-1, 0, 0, 0, 1, 0, 0, 0, 1]}), "focal"),
        (_ros(distortion_model="rational_polynomial"), "unsupported distortion_model"),
        (_ros(distortion_model="equidistant"), "fisheye needs 0 or 4"),
        (_ros(image_width=-640), "image_width"),
        (_ros(image_height="480"), "image_height"),
        ("width: 10\nheight: 10\nK: [1, 0, 0, 0, 1, 0]\n", "9 values"),
        ("width: 10\nheight: 10\nD: [0, 0, 0, 0, 0]\n", "camera_matrix"),
    ],
)
def test_bad_files_raise_input_error_naming_the_file(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "camera_info.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as info:
        read_camera_info(path)
    assert str(path) in str(info.value) and needle in str(info.value)


def test_missing_file_raises_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        read_camera_info(tmp_path / "absent.yaml")
