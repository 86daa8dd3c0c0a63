"""FLIR radiometric files through the commands: ``inspect`` on a file, a SEQ and a folder, ``map`` on a folder of
radiometric JPEGs from two different cameras, and the bad files refused with one line and exit 2."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest

from thermomap.camera import Intrinsics
from thermomap.cli.main import main
from thermomap.geometry import Transform
from thermomap.io.clouds import read_cloud
from thermomap.io.flir import FlirFrame, flir_frame_from_kelvin, write_fff, write_flir_jpeg, write_seq
from thermomap.io.images import write_image
from thermomap.pipeline.calibration import Calibration
from thermomap.radiometry.flir import CameraConstants, FlirModel
from thermomap.testing.flir_folder import DUO_LIKE, T420_LIKE, write_flir_folder
from thermomap.types import PointCloud, ThermalFrame

ROOT = Path(__file__).resolve().parents[2]
REAL = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data")) / "flir-fff"


def _one_line_exit_2(code: int, err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A calibration, a folder of FLIR JPEGs from two cameras, and the same frames as kelvin TIFFs.

    An 80x60 pinhole camera at the LiDAR's origin looks at a wall 4 m away whose temperature varies
    smoothly from 285 to 335 K; the second frame is the first shifted, from the other camera.
    """
    root = tmp_path_factory.mktemp("flir")
    w, h = 80, 60
    K = np.array([[60.0, 0.0, 40.0], [0.0, 60.0, 30.0], [0.0, 0.0, 1.0]])
    calibration = Calibration(Intrinsics("pinhole", K, np.zeros(5), w, h), Transform.identity()).save(
        root / "calibration.yml"
    )
    u, v = np.meshgrid(np.linspace(-3.0, 3.0, 60), np.linspace(-2.2, 2.2, 45))
    cloud = PointCloud(np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 4.0)]).astype(np.float32))
    yy, xx = np.mgrid[0:h, 0:w]
    frames = [
        (285.0 + 50.0 * np.exp(-((xx - 30.0 - 12 * k) ** 2 + (yy - 28.0) ** 2) / 400.0), cloud)
        for k in range(2)
    ]
    flir = root / "flir"
    pairs = write_flir_folder(frames, flir, [DUO_LIKE, T420_LIKE])
    kelvin = root / "kelvin"
    kelvin.mkdir()
    for pair in pairs:
        write_image(kelvin / f"{pair.stem}.tiff", ThermalFrame(pair.kelvin.astype(np.float32), "32FC1"))
        (kelvin / f"{pair.stem}.pcd").write_bytes((flir / f"{pair.stem}.pcd").read_bytes())
    return calibration, flir, kelvin


def test_inspect_a_flir_jpeg_and_the_folder(
    scene: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _, flir, _ = scene
    assert main(["inspect", str(flir / "pair01.jpg")]) == 0
    out = capsys.readouterr().out
    for fragment in (
        "simulated camera 1",
        "Planck R1 16125.788",
        "O -5588",
        "emissivity 0.9",
        "window 290.00 K",
        "transmission 0.9",
        "distance 8 m",
        "temperature ",
    ):
        assert fragment in out, out
    assert main(["inspect", str(flir)]) == 0
    out = capsys.readouterr().out
    assert "2 FLIR radiometric files, 2 clouds" in out and "2 different sets" in out, out
    settings = flir.parent / "settings.yml"
    settings.write_text(
        "object: {emissivity: 1.0, distance_m: 0, window_transmission: 1}\n", encoding="utf-8"
    )
    assert main(["inspect", str(flir / "pair01.jpg"), "--flir-settings", str(settings)]) == 0
    out = capsys.readouterr().out
    assert "emissivity 1, distance 0 m" in out, out
    settings.write_text("object: {emisivity: 1.0}\n", encoding="utf-8")
    code = main(["inspect", str(flir / "pair01.jpg"), "--flir-settings", str(settings)])
    _one_line_exit_2(code, capsys.readouterr().err, str(settings), "unknown key(s) emisivity")


def test_inspect_the_real_frames_and_a_seq(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    if not REAL.is_dir():
        pytest.skip(f"real data not found at {REAL} (set THERMOMAP_DATA)")
    assert main(["inspect", str(REAL)]) == 0
    out = capsys.readouterr().out
    assert "Duo Pro R 640x512" in out and "FLIR T420" in out, out
    assert main(["inspect", str(REAL / "frame_000000.fff")]) == 0
    out = capsys.readouterr().out
    assert "Planck R1 364058 R2 1 B 1428 F 1 O -228" in out and "distance 50 m" in out, out
    assert "temperature 282.71 .. 285.73 K" in out, out
    seq = tmp_path / "two.seq"
    seq.write_bytes((REAL / "frame_000000.fff").read_bytes() * 2)
    assert main(["inspect", str(seq)]) == 0
    assert "2 FLIR frames" in capsys.readouterr().out


def test_map_a_folder_of_flir_jpegs(
    scene: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    calibration, flir, kelvin = scene
    outs = {}
    for name, folder in (("flir", flir), ("kelvin", kelvin)):
        outs[name] = tmp_path / name
        code = main(["-q", "map", str(folder), "--calibration", str(calibration), "--out", str(outs[name])])
        assert code == 0, capsys.readouterr().err
    for k in range(2):  # each file converted with its own camera's constants and settings
        a, b = (
            read_cloud(sorted((outs[n] / "pointcloud_intensity").iterdir())[k], drop_invalid=False)
            for n in ("flir", "kelvin")
        )
        ta, tb = (c.fields["temperature"].astype(np.float64) for c in (a, b))
        seen = np.isfinite(tb)
        assert seen.sum() > 1500 and np.array_equal(seen, np.isfinite(ta))
        assert np.max(np.abs(ta[seen] - tb[seen])) < 0.05
        assert np.ptp(tb[seen]) > 30.0
    # Settings that replace the stored ones: emissivity 1, no air, no window gives the apparent temperature,
    # colder than the object on the hot spot (emissivity 0.94 and 0.9 in the files).
    settings = tmp_path / "apparent.yml"
    settings.write_text(
        "object: {emissivity: 1.0, distance_m: 0, window_transmission: 1}\n", encoding="utf-8"
    )
    out = tmp_path / "apparent"
    code = main(
        [
            "-q",
            "map",
            str(flir),
            "--calibration",
            str(calibration),
            "--out",
            str(out),
            "--flir-settings",
            str(settings),
        ]
    )
    assert code == 0, capsys.readouterr().err
    a, b = (
        read_cloud(sorted((o / "pointcloud_intensity").iterdir())[0], drop_invalid=False)
        for o in (out, outs["kelvin"])
    )
    ta, tb = (c.fields["temperature"].astype(np.float64) for c in (a, b))
    hot = tb > 330.0
    assert hot.sum() > 10 and np.all(ta[hot] < tb[hot] - 1.0)


def _raw_frame(model: FlirModel, raw_value: int = 3000) -> FlirFrame:
    return FlirFrame(np.full((20, 30), raw_value, np.uint16), model, {"camera_model": "bad"})


def test_bad_flir_files_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A FLIR JPEG without radiometric data: the FLIR segments hold no raw thermal image.
    visual = tmp_path / "visual.jpg"
    write_flir_jpeg(visual, flir_frame_from_kelvin(np.full((20, 30), 300.0), DUO_LIKE))
    data = bytearray(visual.read_bytes())
    struct.pack_into(">H", data, data.find(b"FFF\0") + 64, 0)
    visual.write_bytes(bytes(data))
    # A truncated SEQ.
    seq = tmp_path / "cut.seq"
    write_seq(seq, [_raw_frame(DUO_LIKE)] * 3)
    seq.write_bytes(seq.read_bytes()[:-700])
    # Raw signal below the Planck curve's offset: the inversion is undefined for every pixel.
    below = tmp_path / "below.fff"
    write_fff(below, _raw_frame(DUO_LIKE, raw_value=100))
    # A zero PlanckR1 in the camera info.
    zero = tmp_path / "zero_r1.fff"
    write_fff(zero, _raw_frame(FlirModel(CameraConstants(R1=1000.0))))
    data = bytearray(zero.read_bytes())
    info = struct.unpack_from(">I", data, 64 + 32 + 12)[0]
    struct.pack_into("<f", data, info + 0x58, 0.0)
    zero.write_bytes(bytes(data))
    cases = {
        visual: "a FLIR JPEG without radiometric data",
        seq: "truncated",
        below: "the Planck inversion is undefined for 600 of 600 pixels",
        zero: "R1, R2 and B must be positive",
    }
    for path, fragment in cases.items():
        code = main(["inspect", str(path)])
        _one_line_exit_2(code, capsys.readouterr().err, str(path), fragment)
    # The same refusals where a folder of images is mapped.
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "a.jpg").write_bytes(visual.read_bytes())
    (folder / "a.pcd").write_bytes(b"not used")
    code = main(
        ["-q", "map", str(folder), "--calibration", str(tmp_path / "none.yml"), "--out", str(tmp_path / "o")]
    )
    assert code == 2 and "Traceback" not in capsys.readouterr().err
