from __future__ import annotations

import os
import struct
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt
import plyfile
import pytest

from thermomap.errors import InputError
from thermomap.io.clouds import read_cloud, write_cloud
from thermomap.types import PointCloud

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("THERMOMAP_DATA", ROOT.parent / "shared" / "data"))
ACFR_PCD = DATA / "acfr-vlp16" / "pcd"

ENCODINGS = [
    (".pcd", "ascii"),
    (".pcd", "binary"),
    (".pcd", "binary_compressed"),
    (".ply", "ascii"),
    (".ply", "binary"),
]


RNG_SEED = 20240613  # seeds the rng fixture of tests/conftest.py


def velodyne_like(rng: np.random.Generator, n: int = 400) -> PointCloud:
    """A cloud with the velodyne layout plus colour and temperature; xyz exact in float32."""
    points = rng.normal(scale=5.0, size=(n, 3)).astype(np.float32).astype(np.float64)
    fields: dict[str, npt.NDArray[np.generic]] = {
        "intensity": rng.integers(0, 256, n).astype(np.float32),
        "ring": np.tile(np.arange(16, dtype=np.uint16), n // 16 + 1)[:n],
        "time": np.linspace(0.0, 0.1, n, dtype=np.float32),
        "rgb": rng.integers(0, 1 << 24, n).astype(np.uint32),
        "temperature": (rng.random(n) * 60.0 + 260.0).astype(np.float32),
    }
    return PointCloud(points, fields, stamp_ns=1_700_000_000_123_456_789, frame_id="velodyne")


def assert_same_cloud(got: PointCloud, want: PointCloud) -> None:
    np.testing.assert_array_equal(got.points, want.points)
    assert got.points.dtype == np.float64
    assert sorted(got.fields) == sorted(want.fields)
    for name, values in want.fields.items():
        assert got.fields[name].dtype == values.dtype, name
        np.testing.assert_array_equal(got.fields[name], values, err_msg=name)


def pcd_header(fields: str, size: str, type_: str, count: str, points: int, data: str) -> bytes:
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT {count}\n"
        f"WIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    ).encode()


def pcd_header_points(path: Path) -> int:
    with path.open("rb") as fp:
        for line in fp:
            if line.startswith(b"POINTS"):
                return int(line.split()[1])
    raise AssertionError(f"{path} has no POINTS line")


def assert_input_error(path: Path, *, match: str) -> InputError:
    with pytest.raises(InputError, match=match) as info:
        read_cloud(path)
    message = str(info.value)
    assert info.value.path == str(path)
    assert str(path) in message and "\n" not in message
    return info.value


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize(("suffix", "encoding"), ENCODINGS)
def test_round_trip_is_exact(tmp_path: Path, rng: np.random.Generator, suffix: str, encoding: str) -> None:
    cloud = velodyne_like(rng)
    path = tmp_path / f"scan{suffix}"
    write_cloud(path, cloud, encoding=encoding)  # type: ignore[arg-type]
    got = read_cloud(path)
    assert_same_cloud(got, cloud)
    if suffix == ".ply":
        assert (got.stamp_ns, got.frame_id) == (cloud.stamp_ns, cloud.frame_id)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


@pytest.mark.parametrize(("suffix", "encoding"), ENCODINGS)
def test_file_declares_the_requested_encoding(
    tmp_path: Path, rng: np.random.Generator, suffix: str, encoding: str
) -> None:
    path = tmp_path / f"scan{suffix}"
    write_cloud(path, velodyne_like(rng), encoding=encoding)  # type: ignore[arg-type]
    head = path.read_bytes()[:400]
    if suffix == ".pcd":
        assert f"\nDATA {encoding}\n".encode() in head
        assert b"\nFIELDS x y z intensity ring time rgb temperature\n" in head
        assert b"\nTYPE F F F F U F U F\n" in head and b"\nSIZE 4 4 4 4 2 4 4 4\n" in head
    else:
        fmt = "ascii" if encoding == "ascii" else "binary_little_endian"
        assert f"\nformat {fmt} 1.0\n".encode() in head
        assert b"property uchar red\nproperty uchar green\nproperty uchar blue\n" in head


@pytest.mark.parametrize(("suffix", "encoding"), ENCODINGS)
def test_float64_xyz_and_invalid_points(
    tmp_path: Path, rng: np.random.Generator, suffix: str, encoding: str
) -> None:
    points = rng.normal(size=(50, 3))
    points[3] = np.nan
    points[7, 1] = np.inf
    points[11] = 0.0
    cloud = PointCloud(points, {"intensity": rng.random(50).astype(np.float32)})
    path = tmp_path / f"c{suffix}"
    write_cloud(path, cloud, encoding=encoding, xyz_dtype="float64")  # type: ignore[arg-type]
    kept = read_cloud(path, drop_invalid=False)
    np.testing.assert_array_equal(kept.points, points)
    valid = np.ones(50, bool)
    valid[[3, 7, 11]] = False
    assert_same_cloud(read_cloud(path), cloud.select(valid))


def test_float32_storage_rounds_xyz_to_float32(tmp_path: Path, rng: np.random.Generator) -> None:
    points = rng.normal(size=(20, 3))
    write_cloud(tmp_path / "c.pcd", PointCloud(points))
    np.testing.assert_array_equal(read_cloud(tmp_path / "c.pcd").points, points.astype(np.float32))


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_pcd_multi_count_field_and_empty_cloud(
    tmp_path: Path, rng: np.random.Generator, encoding: str
) -> None:
    cloud = PointCloud(
        rng.normal(size=(30, 3)).astype(np.float32).astype(np.float64),
        {"descriptor": rng.random((30, 4)), "label": rng.integers(-5, 5, 30).astype(np.int32)},
    )
    write_cloud(tmp_path / "d.pcd", cloud, encoding=encoding)  # type: ignore[arg-type]
    assert b"\nCOUNT 1 1 1 4 1\n" in (tmp_path / "d.pcd").read_bytes()[:300]
    assert_same_cloud(read_cloud(tmp_path / "d.pcd"), cloud)
    empty = PointCloud(np.empty((0, 3)), {"ring": np.empty(0, np.uint16)})
    write_cloud(tmp_path / "e.pcd", empty, encoding=encoding)  # type: ignore[arg-type]
    assert_same_cloud(read_cloud(tmp_path / "e.pcd"), empty)


@pytest.mark.parametrize("data", ["ascii", "binary"])
def test_pcd_float_packed_rgb_reads_as_uint32(tmp_path: Path, rng: np.random.Generator, data: str) -> None:
    n = 40
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    rgb_u32 = rng.integers(0, 1 << 24, n).astype(np.uint32)
    rgb_f32 = rgb_u32.view(np.float32)
    path = tmp_path / "pcl.pcd"
    header = pcd_header("x y z rgb", "4 4 4 4", "F F F F", "1 1 1 1", n, data)
    if data == "ascii":
        rows = "".join(
            f"{x:.9g} {y:.9g} {z:.9g} {c:.9g}\n" for (x, y, z), c in zip(xyz, rgb_f32, strict=True)
        )
        path.write_bytes(header + rows.encode())
    else:
        block = np.column_stack([xyz, rgb_f32[:, None]]).astype("<f4").tobytes()
        path.write_bytes(header + block)
    got = read_cloud(path)
    assert got.fields["rgb"].dtype == np.uint32
    np.testing.assert_array_equal(got.fields["rgb"], rgb_u32)
    np.testing.assert_array_equal(got.points, xyz.astype(np.float64))


def test_pcd_ascii_tolerates_irregular_whitespace_and_skips_padding(tmp_path: Path) -> None:
    path = tmp_path / "messy.pcd"
    header = pcd_header("x y z _ ring", "4 4 4 1 2", "F F F U U", "1 1 1 1 1", 2, "ascii")
    path.write_bytes(header + b"1.5  2 3\t0 7 \n-1 0.25 4e-3 0 15\n")
    got = read_cloud(path)
    np.testing.assert_array_equal(got.points, np.array([[1.5, 2, 3], [-1, 0.25, 4e-3]], np.float32))
    assert list(got.fields) == ["ring"]
    np.testing.assert_array_equal(got.fields["ring"], np.array([7, 15], np.uint16))


@pytest.mark.parametrize("byte_order", ["<", ">"])
def test_ply_written_by_plyfile_in_either_byte_order(
    tmp_path: Path, rng: np.random.Generator, byte_order: str
) -> None:
    n = 60
    vertex = np.empty(
        n,
        [
            ("x", "f8"),
            ("y", "f8"),
            ("z", "f8"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("ring", "u2"),
        ],
    )
    for axis in "xyz":
        vertex[axis] = rng.normal(size=n)
    for channel in ("red", "green", "blue"):
        vertex[channel] = rng.integers(0, 256, n)
    vertex["ring"] = rng.integers(0, 16, n)
    face = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    ply = plyfile.PlyData(
        [plyfile.PlyElement.describe(vertex, "vertex"), plyfile.PlyElement.describe(face, "face")],
        byte_order=byte_order,
    )
    path = tmp_path / "mesh.ply"
    ply.write(str(path))
    assert (b"big" if byte_order == ">" else b"little") in path.read_bytes()[:40]
    got = read_cloud(path)
    np.testing.assert_array_equal(got.points, np.column_stack([vertex["x"], vertex["y"], vertex["z"]]))
    want_rgb = (
        (vertex["red"].astype(np.uint32) << 16) | (vertex["green"].astype(np.uint32) << 8) | vertex["blue"]
    )
    np.testing.assert_array_equal(got.fields["rgb"], want_rgb)
    assert got.fields["ring"].dtype == np.uint16 and got.fields["ring"].dtype.isnative
    np.testing.assert_array_equal(got.fields["ring"], vertex["ring"])
    assert sorted(got.fields) == ["rgb", "ring"] and got.stamp_ns == 0


def test_stamp_from_time_stamp_file_name(tmp_path: Path, rng: np.random.Generator) -> None:
    cloud = PointCloud(rng.normal(size=(5, 3)))
    write_cloud(tmp_path / "1700000000987654321.pcd", cloud)
    assert read_cloud(tmp_path / "1700000000987654321.pcd").stamp_ns == 1_700_000_000_987_654_321
    write_cloud(tmp_path / "scan.pcd", cloud)
    assert read_cloud(tmp_path / "scan.pcd").stamp_ns == 0


# --------------------------------------------------------------------------- the real VLP-16 files


@pytest.mark.skipif(not ACFR_PCD.is_dir(), reason=f"real data not found at {ACFR_PCD} (set THERMOMAP_DATA)")
@pytest.mark.parametrize("name", ["pose1_full.pcd", "pose1_target.pcd", "pose20_full.pcd"])
def test_acfr_vlp16_ascii_pcd(name: str) -> None:
    path = ACFR_PCD / name
    start = time.perf_counter()
    cloud = read_cloud(path, drop_invalid=False)
    elapsed_s = time.perf_counter() - start
    assert elapsed_s < 0.5
    assert len(cloud) == pcd_header_points(path)
    assert sorted(cloud.fields) == ["intensity", "ring"]
    assert cloud.fields["intensity"].dtype == np.float32 and cloud.fields["ring"].dtype == np.uint16
    rings = np.unique(cloud.fields["ring"])
    assert rings.min() >= 0 and rings.max() <= 15
    if name.endswith("_full.pcd"):
        np.testing.assert_array_equal(rings, np.arange(16))
        assert len(cloud) > 20_000
        range_m = np.linalg.norm(cloud.points, axis=1)
        assert 0.3 < np.median(range_m) < 100.0
    first = path.read_text().split("DATA ascii\n", 1)[1].split("\n", 1)[0].split()
    np.testing.assert_array_equal(cloud.points[0], np.array(first[:3], np.float32).astype(np.float64))
    assert cloud.fields["ring"][0] == int(first[4])


# --------------------------------------------------------------------------- bad input


def test_missing_file_and_unknown_suffix(tmp_path: Path) -> None:
    assert_input_error(tmp_path / "nowhere.pcd", match="no such file")
    other = tmp_path / "scan.xyz"
    other.write_text("1 2 3\n")
    assert_input_error(other, match="unknown point-cloud suffix")
    (tmp_path / "folder.pcd").mkdir()
    assert_input_error(tmp_path / "folder.pcd", match="not a file")


@pytest.mark.parametrize("suffix", [".pcd", ".ply"])
def test_empty_file(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.touch()
    assert_input_error(path, match="empty file")


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("1 2 3\n" * 999, "truncated: header says POINTS 1000 but the data has 999 rows"),
        ("1 2 3\n" * 999 + "1 2\n", "truncated: the last of the 1000 data rows has 2 of its 3 values"),
        ("", "truncated: header says POINTS 1000 but no data rows"),
        ("1 2 3\n" * 1001, "malformed data: header says POINTS 1000 but the data has 1001 rows"),
        ("1 2 3\n" * 500 + "1 abc 3\n" + "1 2 3\n" * 499, "non-numeric or malformed values.*abc"),
    ],
)
def test_bad_ascii_pcd_data(tmp_path: Path, body: str, match: str) -> None:
    path = tmp_path / "bad.pcd"
    path.write_bytes(pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1000, "ascii") + body.encode())
    assert_input_error(path, match=match)


@pytest.mark.parametrize("encoding", ["binary", "binary_compressed"])
def test_truncated_binary_pcd(tmp_path: Path, rng: np.random.Generator, encoding: str) -> None:
    path = tmp_path / "cut.pcd"
    write_cloud(path, velodyne_like(rng, 1000), encoding=encoding)  # type: ignore[arg-type]
    assert f"DATA {encoding}".encode() in path.read_bytes()[:400]
    path.write_bytes(path.read_bytes()[:-37])
    assert_input_error(path, match="truncated")


def test_corrupt_compressed_pcd(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "bits.pcd"
    write_cloud(path, velodyne_like(rng, 1000), encoding="binary_compressed")
    raw = bytearray(path.read_bytes())
    start = raw.index(b"DATA binary_compressed\n") + len("DATA binary_compressed\n")
    compressed_size, _ = struct.unpack("<II", raw[start : start + 8])
    raw[start + 8 : start + 8 + compressed_size] = bytes(compressed_size)
    path.write_bytes(bytes(raw))
    assert_input_error(path, match="corrupt compressed data")


@pytest.mark.parametrize(
    ("header", "match"),
    [
        (
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nPOINTS 1\n",
            "the file ends before a DATA line",
        ),
        (pcd_header("x y z", "4 4", "F F F", "1 1 1", 1, "ascii"), "SIZE has 2 entries"),
        (
            pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1, "ascii").replace(b"POINTS 1", b"POINTS lots"),
            "POINTS",
        ),
        (pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1, "text"), "malformed PCD header: DATA"),
        (pcd_header("x y z", "4 4 3", "F F F", "1 1 1", 1, "ascii"), "unsupported TYPE F SIZE 3"),
        (
            pcd_header("x y z", "4 4 4", "F F F", "1 1 1", 1, "ascii").replace(b"WIDTH 1", b"WIDTH 2"),
            "WIDTH 2",
        ),
        (b"\x89PNG\r\n\x1a\n\xff\xfe" + bytes(range(256)), "binary bytes before the DATA line"),
    ],
)
def test_malformed_pcd_header(tmp_path: Path, header: bytes, match: str) -> None:
    path = tmp_path / "header.pcd"
    path.write_bytes(header + b"1 2 3\n")
    assert_input_error(path, match=match)


def test_pcd_without_xyz(tmp_path: Path) -> None:
    path = tmp_path / "noxyz.pcd"
    path.write_bytes(pcd_header("x y intensity", "4 4 4", "F F F", "1 1 1", 1, "ascii") + b"1 2 3\n")
    error = assert_input_error(path, match="no x/y/z fields")
    assert "z" in error.reason and "intensity" in error.reason


def ply_text(body: str, header_extra: str = "", count: int = 3) -> bytes:
    return (
        f"ply\nformat ascii 1.0\n{header_extra}element vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n" + body
    ).encode()


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (ply_text("1 2 3\n4 5 6\n"), "truncated"),
        (ply_text("1 2 3\n4 five 6\n7 8 9\n"), "non-numeric or malformed values"),
        (ply_text("1 2 3\n").replace(b"format ascii 1.0", b"format weird 1.0"), "malformed PLY header"),
        (b"plyx\nformat ascii 1.0\nend_header\n", "malformed PLY header"),
        (
            b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nproperty float y\nproperty float z\n"
            b"end_header\n1 2 3\n",
            "no vertex element",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            "no x/y/z fields",
        ),
    ],
)
def test_bad_ply(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    assert_input_error(path, match=match)


def test_truncated_binary_ply(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "cut.ply"
    write_cloud(path, velodyne_like(rng, 200))
    path.write_bytes(path.read_bytes()[:-5])
    assert_input_error(path, match="truncated")


# --------------------------------------------------------------------------- bad output requests


def test_write_refuses_what_the_format_cannot_hold(tmp_path: Path, rng: np.random.Generator) -> None:
    points = rng.normal(size=(4, 3))
    with pytest.raises(ValueError, match="unknown point-cloud suffix"):
        write_cloud(tmp_path / "c.las", PointCloud(points))
    with pytest.raises(ValueError, match="PLY encoding must be ascii or binary"):
        write_cloud(tmp_path / "c.ply", PointCloud(points), encoding="binary_compressed")
    with pytest.raises(ValueError, match="xyz_dtype must be"):
        write_cloud(tmp_path / "c.pcd", PointCloud(points), xyz_dtype="int32")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dtype bool"):
        write_cloud(tmp_path / "c.pcd", PointCloud(points, {"mask": np.ones(4, bool)}))
    with pytest.raises(ValueError, match="dtype int64, which PLY cannot hold"):
        write_cloud(tmp_path / "c.ply", PointCloud(points, {"id": np.arange(4)}))
    with pytest.raises(ValueError, match=r"shape \(N,\) for PLY"):
        write_cloud(tmp_path / "c.ply", PointCloud(points, {"normal": np.zeros((4, 3), np.float32)}))
    with pytest.raises(ValueError, match="field name 'bad name'"):
        write_cloud(tmp_path / "c.pcd", PointCloud(points, {"bad name": np.zeros(4, np.float32)}))
    with pytest.raises(ValueError, match="clash"):
        write_cloud(
            tmp_path / "c.ply",
            PointCloud(points, {"rgb": np.zeros(4, np.uint32), "red": np.zeros(4, np.uint8)}),
        )
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_the_file(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "c.pcd"
    write_cloud(path, PointCloud(rng.normal(size=(10, 3))))
    second = velodyne_like(rng, 20)
    write_cloud(path, second, encoding="ascii")
    assert_same_cloud(read_cloud(path), second)
    assert [p.name for p in tmp_path.iterdir()] == ["c.pcd"]
