from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.images import check_frame_image, read_image, write_image, write_png8
from thermomap.types import ThermalFrame

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data"))
ACFR_IMAGES = DATA / "acfr-vlp16" / "images"


RNG_SEED = 7  # seeds the rng fixture of tests/conftest.py


def assert_input_error(path: Path, match: str) -> None:
    with pytest.raises(InputError, match=match) as info:
        read_image(path)
    assert info.value.path == str(path) and "\n" not in str(info.value)


@pytest.mark.parametrize("suffix", [".png", ".tif", ".tiff"])
def test_mono16_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator, suffix: str) -> None:
    counts = rng.integers(0, 65536, size=(24, 32), dtype=np.uint16)
    counts[0, :2] = (0, 65535)
    path = tmp_path / f"frame{suffix}"
    write_image(path, ThermalFrame(counts, "mono16"))
    got = read_image(path, kelvin_per_count=0.04)
    assert got.encoding == "mono16" and got.image.dtype == np.uint16
    np.testing.assert_array_equal(got.image, counts)
    np.testing.assert_array_equal(got.temperature_k(), counts * 0.04)
    assert got.kelvin_per_count == 0.04 and got.stamp_ns == 0


@pytest.mark.parametrize("suffix", [".tif", ".tiff"])
def test_float_kelvin_tiff_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator, suffix: str) -> None:
    kelvin = (rng.random((20, 30)) * 80.0 + 250.0).astype(np.float32)
    kelvin[3, 4] = np.nan
    path = tmp_path / f"kelvin{suffix}"
    write_image(path, ThermalFrame(kelvin, "32FC1"))
    got = read_image(path)
    assert got.encoding == "32FC1" and got.image.dtype == np.float32
    np.testing.assert_array_equal(got.image, kelvin)
    np.testing.assert_array_equal(got.temperature_k(), kelvin.astype(np.float64))


def test_float64_kelvin_is_stored_as_float32(tmp_path: Path, rng: np.random.Generator) -> None:
    kelvin = rng.random((5, 6)) * 10.0 + 290.0
    write_image(tmp_path / "k.tif", ThermalFrame(kelvin, "32FC1"))
    np.testing.assert_array_equal(read_image(tmp_path / "k.tif").image, kelvin.astype(np.float32))


def test_eight_bit_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    grey = rng.integers(0, 256, (10, 12), dtype=np.uint8)
    colour = rng.integers(0, 256, (10, 12, 3), dtype=np.uint8)
    write_image(tmp_path / "grey.png", ThermalFrame(grey, "mono8"))
    write_image(tmp_path / "bgr.png", ThermalFrame(colour, "bgr8"))
    write_image(tmp_path / "rgb.png", ThermalFrame(colour, "rgb8"))
    got_grey = read_image(tmp_path / "grey.png")
    assert got_grey.encoding == "mono8" and not got_grey.is_radiometric
    np.testing.assert_array_equal(got_grey.image, grey)
    got_bgr = read_image(tmp_path / "bgr.png")
    assert got_bgr.encoding == "bgr8"
    np.testing.assert_array_equal(got_bgr.image, colour)
    np.testing.assert_array_equal(read_image(tmp_path / "rgb.png").image, colour[:, :, ::-1])
    with pytest.raises(InputError, match="not radiometric"):
        got_bgr.temperature_k()


def test_alpha_channel_is_dropped(tmp_path: Path, rng: np.random.Generator) -> None:
    bgra = rng.integers(0, 256, (6, 7, 4), dtype=np.uint8)
    assert cv2.imwrite(str(tmp_path / "a.png"), bgra)
    got = read_image(tmp_path / "a.png")
    assert got.encoding == "bgr8"
    np.testing.assert_array_equal(got.image, bgra[:, :, :3])


@pytest.mark.parametrize(
    ("name", "stamp_ns"),
    [
        ("1700000000123456789.png", 1_700_000_000_123_456_789),
        ("1700000000.5.png", 1_700_000_000_500_000_000),
        ("frame_0001.png", 0),
    ],
)
def test_stamp_from_file_name(tmp_path: Path, name: str, stamp_ns: int) -> None:
    path = tmp_path / name
    write_image(path, ThermalFrame(np.full((4, 4), 30000, np.uint16), "mono16"))
    assert read_image(path).stamp_ns == stamp_ns


def test_radiometric_frames_are_never_squeezed(tmp_path: Path) -> None:
    counts = ThermalFrame(np.zeros((4, 4), np.uint16), "mono16")
    kelvin = ThermalFrame(np.zeros((4, 4), np.float32), "32FC1")
    with pytest.raises(ValueError, match=r"radiometric mono16 .* without loss"):
        write_image(tmp_path / "a.jpg", counts)
    with pytest.raises(ValueError, match=r"radiometric 32FC1 .* without loss"):
        write_image(tmp_path / "a.png", kelvin)
    with pytest.raises(ValueError, match="without loss"):
        write_image(tmp_path / "a.bmp", ThermalFrame(np.zeros((4, 4), np.uint8), "mono8"))
    assert list(tmp_path.iterdir()) == []


def test_check_frame_image_names_expected_and_received() -> None:
    with pytest.raises(
        ValueError, match=r"mono16 image must be \(H, W\) uint16.*got shape \(4, 4\) dtype int32"
    ):
        check_frame_image(np.zeros((4, 4), np.int32), "mono16")
    with pytest.raises(ValueError, match=r"bgr8 image must be \(H, W, 3\) uint8.*got shape \(4, 4\)"):
        check_frame_image(np.zeros((4, 4), np.uint8), "bgr8")
    with pytest.raises(ValueError, match="H, W > 0"):
        check_frame_image(np.zeros((0, 4), np.uint16), "mono16")
    with pytest.raises(ValueError, match="unknown encoding 'yuv422'"):
        check_frame_image(np.zeros((4, 4), np.uint8), "yuv422")
    assert check_frame_image(np.zeros((2, 3)), "32FC1").dtype == np.float32


def test_unreadable_files(tmp_path: Path, rng: np.random.Generator) -> None:
    assert_input_error(tmp_path / "missing.png", "no such file")
    (tmp_path / "empty.png").touch()
    assert_input_error(tmp_path / "empty.png", "empty file")
    (tmp_path / "garbage.png").write_bytes(b"not an image at all" * 20)
    assert_input_error(tmp_path / "garbage.png", "unreadable or corrupt")
    write_image(
        tmp_path / "whole.png", ThermalFrame(rng.integers(0, 65536, (64, 64), dtype=np.uint16), "mono16")
    )
    (tmp_path / "cut.png").write_bytes((tmp_path / "whole.png").read_bytes()[:300])
    assert_input_error(tmp_path / "cut.png", "unreadable or corrupt")
    (tmp_path / "dir.png").mkdir()
    assert_input_error(tmp_path / "dir.png", "not a file")


def test_sixteen_bit_colour_is_refused(tmp_path: Path) -> None:
    assert cv2.imwrite(str(tmp_path / "c16.png"), np.zeros((4, 4, 3), np.uint16))
    assert_input_error(tmp_path / "c16.png", "unsupported pixel type: 3 channel")


def test_bad_kelvin_per_count(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="kelvin_per_count"):
        read_image(tmp_path / "x.png", kelvin_per_count=0.0)


def test_write_png8_takes_rgb_or_bgr(tmp_path: Path, rng: np.random.Generator) -> None:
    rgb = rng.integers(0, 256, (8, 9, 3), dtype=np.uint8)
    write_png8(tmp_path / "rgb.png", rgb)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "rgb.png")), rgb[:, :, ::-1])
    write_png8(tmp_path / "bgr.png", rgb, bgr=True)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "bgr.png")), rgb)
    grey = rng.integers(0, 256, (8, 9), dtype=np.uint8)
    write_png8(tmp_path / "grey.png", grey)
    np.testing.assert_array_equal(read_image(tmp_path / "grey.png").image, grey)
    with pytest.raises(ValueError, match=r"writes \.png"):
        write_png8(tmp_path / "x.jpg", grey)
    with pytest.raises(ValueError, match=r"uint8, got shape \(8, 9\) dtype uint16"):
        write_png8(tmp_path / "x.png", grey.astype(np.uint16))


@pytest.mark.skipif(
    not ACFR_IMAGES.is_dir(), reason=f"real data not found at {ACFR_IMAGES} (set THERMOMAP_DATA)"
)
def test_acfr_palette_png_reads_as_bgr8() -> None:
    frame = read_image(ACFR_IMAGES / "pose1.png")
    assert frame.encoding == "bgr8" and frame.image.shape == (1208, 1920, 3) and frame.image.dtype == np.uint8
    np.testing.assert_array_equal(frame.image, cv2.imread(str(ACFR_IMAGES / "pose1.png"), cv2.IMREAD_COLOR))
