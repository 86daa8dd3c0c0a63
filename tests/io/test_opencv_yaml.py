"""OpenCV FileStorage YAML: the seed's Appendix A, cv2.FileStorage in both directions, bad files."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from thermomap.errors import InputError
from thermomap.io.opencv_yaml import read_opencv_yaml, write_opencv_yaml

# The seed's Appendix A, calibration_file.yml, verbatim.
SEED_CALIBRATION = """\
%YAML:1.0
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

WRITABLE_DTYPES = (np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float32, np.float64)


def _random_matrix(rng: np.random.Generator, dtype: Any, shape: tuple[int, int]) -> np.ndarray:
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        return rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=dtype)
    values = rng.normal(size=shape) * 10.0 ** rng.integers(-8, 8, size=shape)
    values.flat[0] = 0.0
    values.flat[-1] = -3.0  # an integral value, printed "-3."
    return values.astype(dtype)


def test_seed_example_parses(tmp_path: Path) -> None:
    path = tmp_path / "calibration_file.yml"
    path.write_text(SEED_CALIBRATION, encoding="utf-8")
    entries = read_opencv_yaml(path)
    assert list(entries) == ["calibrationDate", "cameraMatrix", "distCoeffs", "extrinsicRotTrans"]
    assert entries["calibrationDate"] == "Mon Jun 13 17:40:09 2016\n"
    K = entries["cameraMatrix"]
    assert isinstance(K, np.ndarray) and K.dtype == np.float64 and K.shape == (3, 3)
    assert K[0, 0] == 7.9779318641666737e02 and K[1, 2] == 2.8346012164769610e02 and K[2, 2] == 1.0
    dist = entries["distCoeffs"]
    assert isinstance(dist, np.ndarray) and dist.shape == (5, 1) and dist[4, 0] == 1.8637294421462314
    Rt = entries["extrinsicRotTrans"]
    assert isinstance(Rt, np.ndarray) and Rt.dtype == np.float32 and Rt.shape == (3, 4)
    assert Rt[0, 3] == np.float32(84.2574081) and Rt[2, 3] == np.float32(128.000809)


def test_writing_the_seed_values_reproduces_the_seed_text(tmp_path: Path) -> None:
    source = tmp_path / "seed.yml"
    source.write_text(SEED_CALIBRATION, encoding="utf-8")
    out = tmp_path / "out.yml"
    write_opencv_yaml(out, read_opencv_yaml(source))
    assert out.read_text(encoding="utf-8") == SEED_CALIBRATION


def test_round_trip_through_our_reader_and_cv2(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    shapes = rng.integers(1, 9, size=(len(WRITABLE_DTYPES), 2))
    entries: dict[str, object] = {
        f"m_{np.dtype(dtype).name}": _random_matrix(rng, dtype, (int(rows), int(cols)))
        for dtype, (rows, cols) in zip(WRITABLE_DTYPES, shapes, strict=True)
    }
    entries["special"] = np.array([[math.nan, math.inf, -math.inf, 1e20, -0.0, 2.0**40]])
    entries["empty"] = np.zeros((0, 0))
    entries["count"] = -42
    entries["ratio"] = 0.1
    entries["whole"] = 3.0
    entries["date"] = 'Mon Jun 13 17:40:09 2016\n "quoted" back\\slash\ttab'
    entries["number_like"] = "123"
    entries["imageSize"] = [640, 512]
    entries["nested"] = {"model": "fisheye", "rms": 0.25, "inner": {"k": 1}}
    path = tmp_path / "all.yml"
    write_opencv_yaml(path, entries)

    back = read_opencv_yaml(path)
    assert list(back) == list(entries)
    for key, value in entries.items():
        if isinstance(value, np.ndarray):
            got = back[key]
            assert isinstance(got, np.ndarray) and got.dtype == value.dtype, key
            np.testing.assert_array_equal(got, value, err_msg=key)
        else:
            assert back[key] == value and type(back[key]) is type(value), key

    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        for key, value in entries.items():
            node = storage.getNode(key)
            if isinstance(value, np.ndarray):
                if value.size:
                    mat = node.mat()
                    assert mat.dtype == value.dtype, key
                    np.testing.assert_array_equal(mat.reshape(value.shape), value, err_msg=key)
            elif isinstance(value, str):
                assert node.string() == value
            elif isinstance(value, (int, float)):
                assert node.real() == value
        size = storage.getNode("imageSize")
        assert [int(size.at(i).real()) for i in range(size.size())] == [640, 512]
        assert storage.getNode("nested").getNode("inner").getNode("k").real() == 1
        assert storage.getNode("nested").getNode("model").string() == "fisheye"
    finally:
        storage.release()


def test_written_data_lines_wrap_like_the_seed(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "wide.yml"
    small = rng.normal(size=(3, 4)).astype(np.float32)
    write_opencv_yaml(path, {"big": rng.normal(size=(6, 6)), "small": small})
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "%YAML:1.0"
    assert lines[1:5] == ["big: !!opencv-matrix", "   rows: 6", "   cols: 6", "   dt: d"]
    assert lines[5].startswith("   data: [ ")
    data_lines = [line for line in lines if not line.endswith(":") and line.startswith("    ")]
    assert data_lines and all(len(line) <= 64 for line in lines)
    assert all(line[:11].isspace() and line[11] in "- " for line in data_lines)


def test_reads_what_opencv5_filestorage_writes(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    path = tmp_path / "cv2.yml"
    matrices = {f"m_{np.dtype(d).name}": _random_matrix(rng, d, (3, 5)) for d in WRITABLE_DTYPES}
    three_channel = rng.normal(size=(2, 3, 3)).astype(np.float32)
    nd = rng.normal(size=(2, 3, 4))
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in matrices.items():
        storage.write(key, value)
    storage.write("special", np.array([[math.nan, math.inf, -math.inf, 1e20, 1e-5]]))
    storage.write("three_channel", three_channel)
    storage.write("nd", nd)
    storage.write("count", 5)
    storage.write("ratio", 2.5)
    storage.write("name", "thermal camera")
    storage.release()
    assert path.read_text(encoding="utf-8").startswith("%YAML 1.2")

    back = read_opencv_yaml(path)
    for key, value in matrices.items():
        got = back[key]
        assert isinstance(got, np.ndarray) and got.dtype == value.dtype, key
        np.testing.assert_array_equal(got, value, err_msg=key)
    special = back["special"]
    assert isinstance(special, np.ndarray)
    np.testing.assert_array_equal(special, [[math.nan, math.inf, -math.inf, 1e20, 1e-5]])
    np.testing.assert_array_equal(back["three_channel"], three_channel)
    np.testing.assert_array_equal(back["nd"], nd)
    assert back["count"] == 5 and back["ratio"] == 2.5 and back["name"] == "thermal camera"


def test_opencv4_header_with_document_marker_and_plain_scalars(tmp_path: Path) -> None:
    path = tmp_path / "cv4.yml"
    path.write_text(
        "%YAML:1.0\n---\nflag: yes\nleading_zero: 012\nnothing:\nreal: 1e+20\nm: !!opencv-matrix\n"
        "   rows: 1\n   cols: 2\n   dt: u\n   data: [ 0, 255 ]\n",
        encoding="utf-8",
    )
    back = read_opencv_yaml(path)
    assert back["flag"] == "yes"  # OpenCV has no booleans
    assert back["leading_zero"] == 12  # decimal, as OpenCV reads it
    assert back["nothing"] is None
    assert back["real"] == 1e20
    np.testing.assert_array_equal(back["m"], np.array([[0, 255]], dtype=np.uint8))


MATRIX = "m: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: {dt}\n   data: {data}\n"


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("%YAML:1.0\n", "empty"),
        ("- 1\n- 2\n", "mapping"),
        ("%YAML:1.0\na: 1\n  b: [\n", "line 3"),
        ("a: 1\nb: [1, 2\n", "line "),
        (MATRIX.format(rows=2, cols=2, dt="d", data="[ 1., 2., 3. ]"), "3 values, expected 4"),
        (MATRIX.format(rows=1, cols=2, dt="q", data="[ 1, 2 ]"), "unknown matrix dt"),
        (MATRIX.format(rows=1, cols=2, dt="d", data="[ 1., abc ]"), "numbers"),
        (MATRIX.format(rows=1, cols=2, dt="u", data="[ 1, 256 ]"), "out of range"),
        (MATRIX.format(rows=1, cols=2, dt="i", data="[ 1, 2.5 ]"), "non-integer"),
        (MATRIX.format(rows=-1, cols=2, dt="d", data="[]"), "non-negative"),
        ("m: !!opencv-matrix [1, 2]\n", "mapping"),
        ("m: !!opencv-nd-matrix\n   sizes: 3\n   dt: d\n   data: [ 1., 2., 3. ]\n", "sizes"),
        ("m: !!something-else\n   a: 1\n", "line 1"),
    ],
)
def test_malformed_files_raise_input_error_naming_the_file(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as info:
        read_opencv_yaml(path)
    message = str(info.value)
    assert str(path) in message and needle in message
    assert "\n" not in message


def test_matrix_error_gives_its_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yml"
    path.write_text("a: 1\nb: 2\n" + MATRIX.format(rows=2, cols=2, dt="d", data="[ 1. ]"), encoding="utf-8")
    with pytest.raises(InputError, match="line 3"):
        read_opencv_yaml(path)


def test_missing_and_binary_files_raise_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        read_opencv_yaml(tmp_path / "absent.yml")
    binary = tmp_path / "binary.yml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError, match="cannot read"):
        read_opencv_yaml(binary)


@pytest.mark.parametrize(
    ("entries", "error"),
    [
        ({"flag": True}, TypeError),
        ({"nothing": None}, TypeError),
        ({"m": np.zeros((2, 2), dtype=np.int64)}, ValueError),
        ({"m": np.zeros((2, 2, 2))}, ValueError),
        ({"bad key": 1}, ValueError),
        ({"ctrl": "a\x01b"}, ValueError),
        ({"nested": {"m": np.eye(2)}}, ValueError),
    ],
)
def test_writer_rejects_what_opencv_cannot_store(
    tmp_path: Path, entries: dict[str, object], error: type[Exception]
) -> None:
    path = tmp_path / "out.yml"
    with pytest.raises(error):
        write_opencv_yaml(path, entries)
    assert not path.exists() and list(tmp_path.iterdir()) == []


def test_one_dimensional_arrays_are_written_as_columns(tmp_path: Path) -> None:
    path = tmp_path / "vec.yml"
    write_opencv_yaml(path, {"v": np.array([1.5, -2.0, 3.25])})
    back = read_opencv_yaml(path)["v"]
    assert isinstance(back, np.ndarray) and back.shape == (3, 1)
    np.testing.assert_array_equal(back[:, 0], [1.5, -2.0, 3.25])


def test_byte_order_mark_before_the_header_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.yml"
    path.write_bytes(b"\xef\xbb\xbf%YAML:1.0\nwidth: 640\n")
    assert read_opencv_yaml(path) == {"width": 640}
