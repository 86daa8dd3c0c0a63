"""``thermomap map`` refuses what it cannot map: one line on stderr, exit 2, nothing under ``--out``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from thermomap.cli.main import main
from thermomap.geometry import Transform
from thermomap.io.clouds import write_cloud
from thermomap.io.images import write_image
from thermomap.pipeline.calibration import Calibration
from thermomap.types import PointCloud, ThermalFrame


def _one_line_exit_2(code: int, err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


@pytest.fixture(scope="module")
def calibration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from thermomap.sim.recording import write_recording
    from thermomap.sim.scenarios import SceneOptions, simulate_scene

    rec = simulate_scene(SceneOptions(stops=2, hold_s=0.3, move_s=0.3), seed=7)
    return write_recording(rec, tmp_path_factory.mktemp("cal") / "scene") / "true_calibration.yml"


def _sphere(n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(n, 3))
    return 5.0 * d / np.linalg.norm(d, axis=1, keepdims=True)


def _folder(tmp: Path, calibration: Path, image_k: np.ndarray | None, points: np.ndarray) -> Path:
    cal = Calibration.load(calibration)
    w, h = cal.intrinsics.width, cal.intrinsics.height
    folder = tmp / "in"
    folder.mkdir()
    for stem in ("a", "b"):
        img = np.full((h, w), 300.0) if image_k is None else np.broadcast_to(image_k, (h, w))
        write_image(folder / f"{stem}.tiff", ThermalFrame(img.astype(np.float32), "32FC1"))
        write_cloud(folder / f"{stem}.pcd", PointCloud(points.astype(np.float32)))
    return folder


def _map(folder: Path, calibration: Path, out: Path, *extra: str) -> int:
    return main(["-q", "map", str(folder), "--calibration", str(calibration), "--out", str(out), *extra])


def test_a_good_folder_maps(calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _folder(tmp_path, calibration, None, _sphere())
    assert _map(folder, calibration, tmp_path / "out") == 0, capsys.readouterr().err


@pytest.mark.parametrize(
    "points",
    [
        np.full((100, 3), np.nan),
        np.full((100, 3), np.inf),
        np.zeros((0, 3)),
        np.zeros((100, 3)),
    ],
    ids=["nan", "inf", "empty", "zero"],
)
def test_map_refuses_clouds_of_which_no_point_gets_a_temperature(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], points: np.ndarray
) -> None:
    folder = _folder(tmp_path, calibration, None, points)
    out = tmp_path / "out"
    code = _map(folder, calibration, out)
    _one_line_exit_2(code, capsys.readouterr().err, str(folder / "a.pcd"), "holds no valid point")
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["in"]


def test_map_refuses_nan_images(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _folder(tmp_path, calibration, np.array(np.nan), _sphere())
    code = _map(folder, calibration, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, str(folder / "a.tiff"), "holds no finite temperature")
    assert not (tmp_path / "out").exists()


def test_map_refuses_a_calibration_that_puts_no_point_in_the_image(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _folder(tmp_path, calibration, None, _sphere())
    cal = Calibration.load(calibration)
    assert cal.T_cam_lidar is not None
    far = tmp_path / "far.yml"
    moved = Transform(cal.T_cam_lidar.R, cal.T_cam_lidar.t + 3e3)  # 5 km away, within the stated 10 km
    dataclasses.replace(cal, T_cam_lidar=moved, source=None).save(far)
    code = _map(folder, far, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, "no point of any cloud got a temperature")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kelvin", [0.0, -50.0])
def test_map_refuses_temperatures_at_or_below_absolute_zero(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], kelvin: float
) -> None:
    folder = _folder(tmp_path, calibration, np.array(kelvin), _sphere())
    code = _map(folder, calibration, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, "absolute zero", f"{kelvin:g} K")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--kelvin-per-count", "0"),
        ("--kelvin-per-count", "-1"),
        ("--kelvin-per-count", "nan"),
        ("--voxel-m", "nan"),
        ("--voxel-m", "1e-9"),
        ("--voxel-m", "-1"),
        ("--max-dt-ms", "nan"),
        ("--max-dt-ms", "inf"),
    ],
)
def test_map_refuses_numeric_options_out_of_range(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: str, value: str
) -> None:
    folder = _folder(tmp_path, calibration, None, _sphere(100))
    code = _map(folder, calibration, tmp_path / "out", "--fuse", option, value)
    _one_line_exit_2(code, capsys.readouterr().err, option, "must be a finite number")
    assert not (tmp_path / "out").exists()


def test_map_recording_checks_its_options_for_library_callers(calibration: Path, tmp_path: Path) -> None:
    from thermomap.errors import InputError
    from thermomap.pipeline.mapping import MapRunOptions, map_recording

    folder = _folder(tmp_path, calibration, None, _sphere(100))
    with pytest.raises(InputError, match="--voxel-m"):
        map_recording(folder, calibration, tmp_path / "out", MapRunOptions(voxel_m=float("nan")))
    with pytest.raises(InputError, match="--kelvin-per-count"):
        map_recording(folder, calibration, tmp_path / "out", MapRunOptions(kelvin_per_count=-1.0))
    assert not (tmp_path / "out").exists()


def test_map_refuses_an_image_whose_header_claims_100000_pixels_a_side(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import struct
    import zlib

    import cv2

    folder = _folder(tmp_path, calibration, None, _sphere(100))
    _, buf = cv2.imencode(".png", np.zeros((4, 4), np.uint16))
    data = bytearray(buf.tobytes())
    data[16:24] = struct.pack(">II", 100_000, 100_000)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    (folder / "b.tiff").unlink()
    (folder / "b.png").write_bytes(bytes(data))
    code = _map(folder, calibration, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, str(folder / "b.png"), "100000x100000")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("k1", [1e6, -1e6, 1e300])
def test_map_refuses_an_absurd_distortion(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], k1: float
) -> None:
    folder = _folder(tmp_path, calibration, None, _sphere())
    cal = Calibration.load(calibration)
    dist = cal.intrinsics.dist.copy()
    dist[0] = k1
    absurd = tmp_path / "absurd.yml"
    intr = dataclasses.replace(cal.intrinsics, dist=dist)
    dataclasses.replace(cal, intrinsics=intr, source=None).save(absurd)
    code = _map(folder, absurd, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, str(absurd))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fmt", ["binary_little_endian", "ascii"])
def test_map_refuses_a_ply_claiming_1e14_vertices(
    calibration: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str
) -> None:
    folder = _folder(tmp_path, calibration, None, _sphere(100))
    (folder / "b.pcd").unlink()
    ply = folder / "b.ply"
    header = f"ply\nformat {fmt} 1.0\nelement vertex 100000000000000\n"
    header += "property float x\nproperty float y\nproperty float z\nend_header\n"
    ply.write_bytes(header.encode() + b"\0" * 1200)
    code = _map(folder, calibration, tmp_path / "out")
    _one_line_exit_2(code, capsys.readouterr().err, str(ply), "100000000000000 vertex", "the file holds 1200")
    assert not (tmp_path / "out").exists()
