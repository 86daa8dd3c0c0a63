"""``thermomap acquire`` as a new user would try it: bad input gives one line and exit code 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from thermomap.camera import Intrinsics
from thermomap.cli.main import main
from thermomap.io.bags import BagWriter
from thermomap.io.calibration_file import write_intrinsics
from thermomap.targets import CheckerboardPattern, PlateTarget, save_target
from thermomap.types import PointCloud, ThermalFrame

CAMERA = Intrinsics("pinhole", np.array([[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]), np.zeros(5), 32, 24)


RNG_SEED = 2  # seeds the rng fixture of tests/conftest.py


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    target = tmp_path / "target.yml"
    save_target(target, PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))))
    intrinsics = tmp_path / "thermal_intrinsics.yml"
    write_intrinsics(intrinsics, CAMERA)
    return {"target": target, "intrinsics": intrinsics}


def _bag(path: Path, rng: np.random.Generator, clouds: bool = True, n: int = 4) -> Path:
    """A ROS 1 bag (``*.bag``) or a ROS 2 mcap bag folder of blank frames and random clouds."""
    start = 1_700_000_000_000_000_000
    with BagWriter(path) as bag:
        for k in range(n):
            counts = (30000 + rng.normal(0, 3, (24, 32))).astype(np.uint16)
            bag.write_image("/camnode/image_raw", ThermalFrame(counts, "mono16", start + k * 100_000_000))
            if clouds:
                points = rng.uniform(-5, 5, (500, 3))
                bag.write_cloud(
                    "/velodyne_points", PointCloud(points, stamp_ns=start + k * 100_000_000 + 5_000_000)
                )
    return path


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code: int, err: str, *fragments: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("thermomap acquire: error: ")
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def _args(bag: Path, files: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return [
        "-q",
        "acquire",
        str(bag),
        "--target",
        str(files["target"]),
        "--intrinsics",
        str(files["intrinsics"]),
        "--out",
        str(out),
        *extra,
    ]


def test_help_lists_the_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "acquire" in out and "calibrate" in out


def test_missing_topic(
    tmp_path: Path, files: dict[str, Path], rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _bag(tmp_path / "images_only.bag", rng, clouds=False)
    code, _, err = _run(_args(bag, files, tmp_path / "out"), capsys)
    _one_line(
        code, err, str(bag), "/velodyne_points is not in the bag", "--cloud-topic", "/camnode/image_raw"
    )
    code, _, err = _run(_args(bag, files, tmp_path / "out", "--image-topic", "/thermal/image"), capsys)
    _one_line(code, err, "/thermal/image is not in the bag")


def test_no_valid_pair_gives_the_rejection_summary(
    tmp_path: Path, files: dict[str, Path], rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _bag(tmp_path / "clutter.bag", rng)
    out = tmp_path / "out"
    code, _, err = _run(_args(bag, files, out), capsys)
    _one_line(code, err, "no valid pair", "0 calibration pairs from 0 of 4", "4 target not found in the scan")
    assert not out.exists() or not any(out.iterdir())  # no dataset folder for nothing
    ros2 = _bag(tmp_path / "clutter_ros2", rng, n=3)  # a ROS 2 bag folder reads the same way
    code, _, err = _run(_args(ros2, files, out), capsys)
    _one_line(code, err, "no valid pair", "0 calibration pairs from 0 of 3")


@pytest.mark.parametrize("value", ["0", "-5", "1500", "nan", "inf"])
def test_out_of_range_max_dt(
    value: str,
    tmp_path: Path,
    files: dict[str, Path],
    rng: np.random.Generator,
    capsys: pytest.CaptureFixture[str],
) -> None:
    bag = _bag(tmp_path / "x.bag", rng, n=1)
    code, _, err = _run(_args(bag, files, tmp_path / "out", "--max-dt-ms", value), capsys)
    _one_line(code, err, "--max-dt-ms must be in (0, 1000] milliseconds")


@pytest.mark.parametrize("value", ["-1", str(2**40)])
def test_out_of_range_seed(
    value: str,
    tmp_path: Path,
    files: dict[str, Path],
    rng: np.random.Generator,
    capsys: pytest.CaptureFixture[str],
) -> None:
    bag = _bag(tmp_path / "x.bag", rng, n=1)
    code, _, err = _run(_args(bag, files, tmp_path / "out", "--seed", value), capsys)
    _one_line(code, err, "--seed must be an integer in 0..4294967295")
    assert not (tmp_path / "out").exists()


def test_bad_files(
    tmp_path: Path, files: dict[str, Path], rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _bag(tmp_path / "x.bag", rng, n=1)
    missing = tmp_path / "nothing.bag"
    code, _, err = _run(_args(missing, files, tmp_path / "out"), capsys)
    _one_line(code, err, str(missing), "no such file or folder")
    junk = tmp_path / "intrinsics.yml"
    junk.write_text("hello: world\n")
    code, _, err = _run(_args(bag, {**files, "intrinsics": junk}, tmp_path / "out"), capsys)
    _one_line(code, err, str(junk), "neither an OpenCV intrinsics file", "nor a camera_info YAML")
    code, _, err = _run(_args(bag, {**files, "target": tmp_path / "none.yml"}, tmp_path / "out"), capsys)
    _one_line(code, err, "none.yml")
    empty = tmp_path / "empty_folder"
    empty.mkdir()
    code, _, err = _run(_args(empty, files, tmp_path / "out"), capsys)
    _one_line(code, err, str(empty), "no images")


def test_camera_info_intrinsics_and_a_folder_without_pairs(
    tmp_path: Path, files: dict[str, Path], rng: np.random.Generator, capsys: pytest.CaptureFixture[str]
) -> None:
    info = tmp_path / "camera_info.yaml"
    info.write_text(
        "distortion_model: fisheye\nwidth: 32\nheight: 24\nD: [0.0, 0.0, 0.0, 0.0]\n"
        "K: [40.0, 0.0, 15.5, 0.0, 40.0, 11.5, 0.0, 0.0, 1.0]\n"
    )
    bag = _bag(tmp_path / "clutter.bag", rng, n=2)
    code, _, err = _run(_args(bag, {**files, "intrinsics": info}, tmp_path / "out"), capsys)
    _one_line(code, err, "no valid pair")  # the camera_info file was accepted; the recording holds no target
