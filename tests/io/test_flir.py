"""FLIR files: FFF, SEQ and radiometric JPEG written in FLIR's layout read back the same; bad files refused."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.flir import (
    FlirFrame,
    flir_frame_from_kelvin,
    iter_seq,
    read_flir,
    write_fff,
    write_flir_jpeg,
    write_seq,
)
from thermomap.io.images import read_image
from thermomap.radiometry.flir import FlirModel
from thermomap.testing.flir_folder import DUO_LIKE, T420_LIKE

ROOT = Path(__file__).resolve().parents[2]
REAL = (
    Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data")) / "flir-fff" / "frame_000000.fff"
)


def _frame(model: FlirModel, seed: int = 0, shape: tuple[int, int] = (30, 40)) -> FlirFrame:
    rng = np.random.default_rng(seed)
    kelvin = 280.0 + 60.0 * rng.random(shape)
    return flir_frame_from_kelvin(kelvin, model, {"camera_model": "test camera", "lens_model": "FOL7"})


@pytest.mark.parametrize("model", [DUO_LIKE, T420_LIKE])
@pytest.mark.parametrize("suffix", [".jpg", ".fff"])
def test_round_trip(tmp_path: Path, model: FlirModel, suffix: str) -> None:
    frame = _frame(model, shape=(300, 400))  # larger than one 64 KiB APP1 segment
    path = tmp_path / f"f{suffix}"
    (write_flir_jpeg if suffix == ".jpg" else write_fff)(path, frame)
    back = read_flir(path)
    np.testing.assert_array_equal(back.raw, frame.raw)
    assert back.camera["camera_model"] == "test camera" and back.camera["lens_model"] == "FOL7"
    for got, want in ((back.model.camera, model.camera), (back.model.object, model.object)):
        for name, value in vars(want).items():
            assert getattr(got, name) == pytest.approx(value, rel=1e-6), name  # stored as float32
    image = read_image(path)
    assert image.encoding == "32FC1" and image.image.shape == (300, 400)


def test_real_fff_reads_the_same_through_read_image() -> None:
    if not REAL.is_file():
        pytest.skip(f"real data not found at {REAL} (set THERMOMAP_DATA)")
    frame = read_image(REAL)
    assert frame.encoding == "32FC1" and frame.image.shape == (512, 640)
    assert 280.0 < float(frame.image.min()) < float(frame.image.max()) < 290.0


def test_seq_frames_and_truncation(tmp_path: Path) -> None:
    frames = [_frame(DUO_LIKE, seed=k) for k in range(3)]
    path = tmp_path / "rec.seq"
    write_seq(path, frames)
    back = list(iter_seq(path))
    assert len(back) == 3
    for a, b in zip(back, frames, strict=True):
        np.testing.assert_array_equal(a.raw, b.raw)
    data = path.read_bytes()
    for cut in (len(data) - 100, len(data) - 2 * 40 * 30 - 600, 20):
        short = tmp_path / "short.seq"
        short.write_bytes(data[:cut])
        with pytest.raises(InputError, match="truncated") as err:
            list(iter_seq(short))
        assert "short.seq" in str(err.value)


def test_a_plain_jpeg_stays_a_picture(tmp_path: Path) -> None:
    path = tmp_path / "photo.jpg"
    cv2.imwrite(str(path), np.full((20, 30, 3), 128, np.uint8))
    assert read_image(path).encoding == "bgr8"
    with pytest.raises(InputError, match="without FLIR radiometric data"):
        read_flir(path)


def test_a_flir_jpeg_without_raw_data_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "visual.jpg"
    write_flir_jpeg(path, _frame(DUO_LIKE))
    data = bytearray(path.read_bytes())
    start = data.find(b"FFF\0")
    struct.pack_into(">H", data, start + 64, 0)  # the raw-data directory entry becomes unused
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="a FLIR JPEG without radiometric data"):
        read_image(path)


def test_missing_app1_segment_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "cut.jpg"
    write_flir_jpeg(path, _frame(DUO_LIKE, shape=(300, 400)))
    data = path.read_bytes()
    second = data.find(b"\xff\xe1", data.find(b"FLIR\0") + 10)
    length = int.from_bytes(data[second + 2 : second + 4], "big")
    path.write_bytes(data[:second] + data[second + 2 + length :])
    with pytest.raises(InputError, match="incomplete"):
        read_flir(path)


def test_csq_is_refused_with_the_reason(tmp_path: Path) -> None:
    path = tmp_path / "rec.csq"
    write_fff(path, _frame(DUO_LIKE))
    data = bytearray(path.read_bytes())
    raw_at = struct.unpack_from(">I", data, 64 + 12)[0]
    data[raw_at + 32 : raw_at + 34] = b"\xff\xd8"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="JPEG-LS"):
        read_flir(path)


def test_a_corrupt_raw_png_is_one_error_and_nothing_on_stderr(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "corrupt.jpg"
    write_flir_jpeg(path, _frame(DUO_LIKE))
    data = bytearray(path.read_bytes())
    idat = data.find(b"IDAT")
    data[idat + 8 : idat + 40] = bytes(32)
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="raw thermal PNG is corrupt"):
        read_image(path)
    assert capfd.readouterr().err == ""
