"""Images whose header claims an absurd size, and 1×1 images: one line, exit 2, in every verb reading images."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from thermomap.cli.main import main
from thermomap.errors import InputError
from thermomap.io.images import header_size, read_image
from thermomap.limits import MAX_IMAGE_SIDE_PX
from thermomap.targets import CheckerboardPattern, PlateTarget, save_target


def _png_claiming(path: Path, width: int, height: int) -> Path:
    ok, buf = cv2.imencode(".png", np.zeros((4, 4), np.uint16))
    assert ok
    data = bytearray(buf.tobytes())
    ihdr = bytes(data[12:16]) + struct.pack(">II", width, height) + bytes(data[24:29])
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(ihdr))
    path.write_bytes(bytes(data))
    return path


def _tiff_claiming(path: Path, width: int, height: int) -> Path:
    ok, buf = cv2.imencode(".tiff", np.zeros((4, 4), np.float32))
    assert ok
    path.write_bytes(buf.tobytes())
    assert header_size(path) == (4, 4)
    data = bytearray(buf.tobytes())
    order = "<" if data[:2] == b"II" else ">"
    (ifd,) = struct.unpack(order + "I", data[4:8])
    (n,) = struct.unpack(order + "H", data[ifd : ifd + 2])
    for i in range(n):
        at = ifd + 2 + 12 * i
        (tag,) = struct.unpack(order + "H", data[at : at + 2])
        if tag in (256, 257):
            value = width if tag == 256 else height
            data[at + 2 : at + 12] = struct.pack(order + "HII", 4, 1, value)
    path.write_bytes(bytes(data))
    return path


def _one_line_exit_2(code: int, err: str, *fragments: str) -> None:
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def test_read_image_refuses_headers_beyond_the_limit(tmp_path: Path) -> None:
    png = _png_claiming(tmp_path / "huge.png", 100_000, 100_000)
    tif = _tiff_claiming(tmp_path / "huge.tiff", 100_000, 3)
    assert header_size(png) == (100_000, 100_000) and header_size(tif) == (100_000, 3)
    for path in (png, tif):
        with pytest.raises(InputError, match=f"1 to {MAX_IMAGE_SIDE_PX} pixels") as err:
            read_image(path)
        assert str(path) in str(err.value)


def test_inspect_refuses_a_huge_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = _png_claiming(tmp_path / "huge.png", 100_000, 100_000)
    code = main(["-q", "inspect", str(png)])
    _one_line_exit_2(code, capsys.readouterr().err, str(png), "100000x100000")


def test_intrinsics_refuses_a_huge_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    png = _png_claiming(folder / "0001.png", 100_000, 100_000)
    target = tmp_path / "target.yml"
    save_target(target, PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))))
    out = tmp_path / "o.yml"
    code = main(["-q", "intrinsics", str(folder), "--target", str(target), "--out", str(out)])
    _one_line_exit_2(code, capsys.readouterr().err, str(png), "100000x100000")
    assert not out.exists()


def test_intrinsics_refuses_1x1_images(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((1, 1), 30000, np.uint16))
    target = tmp_path / "target.yml"
    save_target(target, PlateTarget((0.56, 0.70), CheckerboardPattern((7, 9), 0.06, (0.10, 0.08))))
    out = tmp_path / "o.yml"
    code = main(["-q", "intrinsics", str(folder), "--target", str(target), "--out", str(out)])
    _one_line_exit_2(code, capsys.readouterr().err, str(folder / "0.png"), "1x1 image")
    assert not out.exists()
