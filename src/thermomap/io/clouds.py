"""Point-cloud files: PCD (ascii, binary, binary_compressed) and PLY (ascii, binary).

The PCD header is parsed by ``pypcd4``; its data block is read here with numpy (``loadtxt``
for ascii, which is fast and strict about columns; ``frombuffer`` for binary) so that
truncated and malformed files are reported precisely. PLY goes through ``plyfile``.

Field conventions (see :class:`~thermomap.types.PointCloud`): ``x y z`` become ``points``
(float64 metres); every other field keeps its dtype (``intensity`` float32, ``ring`` uint16,
``time`` float32, ``temperature`` float32 kelvin, ...). ``rgb`` is uint32 packed
``0x00RRGGBB``: a PCD ``rgb`` stored as float (``F 4``, PCL's habit) is reinterpreted as
uint32; PCD files are written with ``rgb`` as ``U 4``; PLY files carry colour as the usual
``red green blue`` uchar properties. PCD fields with ``COUNT k > 1`` are (N, k) arrays.
"""

from __future__ import annotations

import io
import logging
import os
import re
import struct
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
import numpy.typing as npt
import plyfile
from pypcd4.pypcd4 import NUMPY_TYPE_TO_PCD_TYPE, PCD_TYPE_TO_NUMPY_TYPE, Encoding, MetaData
from pypcd4.pypcd4 import PointCloud as PcdCloud

from thermomap.errors import InputError
from thermomap.io.atomic import atomic_path
from thermomap.io.files import existing_file
from thermomap.io.folders import parse_stamp_ns
from thermomap.types import PointCloud, physical_points

__all__ = ["CloudEncoding", "read_cloud", "write_cloud"]

logger = logging.getLogger(__name__)

CloudEncoding = Literal["ascii", "binary", "binary_compressed"]

_MAX_HEADER_LINES = 64
_MAX_HEADER_LINE_BYTES = 65536
_PCD_PADDING_PREFIX = "#$%&~~"  # how pypcd4 renames PCL's "_" padding fields
_RGB_FIELDS = ("rgb", "rgba")
_FIELD_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_PCD_DTYPES = frozenset(np.dtype(t) for t in NUMPY_TYPE_TO_PCD_TYPE)
_PLY_DTYPES = frozenset(np.dtype(t) for t in ("i1", "u1", "i2", "u2", "i4", "u4", "f4", "f8"))
_NUMERIC_HEADER_KEYS = frozenset({"SIZE", "COUNT", "WIDTH", "HEIGHT", "POINTS", "VIEWPOINT"})
_STAMP_COMMENT = "thermomap stamp_ns "
_FRAME_COMMENT = "thermomap frame_id "

Fields = dict[str, npt.NDArray[np.generic]]


def read_cloud(path: str | os.PathLike[str], drop_invalid: bool = True) -> PointCloud:
    """Read a ``.pcd`` or ``.ply`` point cloud.

    Parameters
    ----------
    path
        A PCD file (``DATA ascii``, ``binary`` or ``binary_compressed``) or a PLY file (ascii,
        binary little or big endian) with a ``vertex`` element; the suffix picks the reader.
    drop_invalid
        Drop points with a non-finite coordinate or at the origin (zero range: a VLP-16's "no
        return").

    Returns
    -------
    PointCloud
        ``points`` (N, 3) float64 metres; the other fields as described in the module notes.
        ``stamp_ns`` from a PLY ``comment thermomap stamp_ns`` line, else from a time-stamp file
        name (see :func:`thermomap.io.folders.parse_stamp_ns`), else 0; ``frame_id`` from a PLY
        ``comment thermomap frame_id`` line, else empty. An organised cloud is flattened row by
        row.

    Raises
    ------
    InputError
        The file is missing or empty, its suffix is unknown, its header is malformed, it has no
        ``x y z`` fields, its data is truncated (fewer rows or bytes than the header announces)
        or holds non-numeric values.
    """
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix not in (".pcd", ".ply"):
        raise InputError(f"unknown point-cloud suffix {file.suffix!r}; expected .pcd or .ply", file)
    existing_file(file)
    if suffix == ".pcd":
        points, fields = _read_pcd(file)
        stamp_ns, frame_id = None, ""
    else:
        points, fields, stamp_ns, frame_id = _read_ply(file)
    if stamp_ns is None:
        stamp_ns = parse_stamp_ns(file.stem)
    physical_points(points, file)
    cloud = PointCloud(points, fields, 0 if stamp_ns is None else stamp_ns, frame_id)
    if drop_invalid:
        valid = np.isfinite(points).all(axis=1) & (points != 0.0).any(axis=1)
        if not valid.all():
            logger.debug("%s: dropped %d invalid points", file, int((~valid).sum()))
            cloud = cloud.select(valid)
    logger.debug("read %s: %d points, fields %s", file, len(cloud), list(fields))
    return cloud


def write_cloud(
    path: str | os.PathLike[str],
    cloud: PointCloud,
    *,
    encoding: CloudEncoding = "binary",
    xyz_dtype: Literal["float32", "float64"] = "float32",
) -> None:
    """Write a point cloud atomically as ``.pcd`` or ``.ply`` (picked by the suffix).

    Parameters
    ----------
    path
        Target file.
    cloud
        The cloud; its fields must be (N,) arrays (PCD also takes (N, k), written with
        ``COUNT k``) of a type the format holds: PCD u1..u8, i1..i8, f4, f8; PLY u1, u2, u4,
        i1, i2, i4, f4, f8. ``rgb`` (packed 0x00RRGGBB, integer or float-packed) is written as
        ``U 4`` in PCD and as ``red green blue`` uchar in PLY (the top byte is not kept).
    encoding
        PCD: ``"ascii"``, ``"binary"`` or ``"binary_compressed"`` (pypcd4 falls back to
        ``binary`` when the data does not compress). PLY: ``"binary"`` (little endian) or
        ``"ascii"``. ASCII values are written with enough digits to read back exactly.
    xyz_dtype
        Storage type of ``x y z``. PCD files carry no stamp or frame id; PLY files keep both
        in ``comment thermomap ...`` lines.

    Raises
    ------
    ValueError
        Unknown suffix or encoding, a field name or dtype the format cannot hold.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if xyz_dtype not in ("float32", "float64"):
        raise ValueError(f"xyz_dtype must be 'float32' or 'float64', got {xyz_dtype!r}")
    if suffix == ".pcd":
        if encoding not in ("ascii", "binary", "binary_compressed"):
            raise ValueError(f"PCD encoding must be ascii, binary or binary_compressed, got {encoding!r}")
        pcd = _to_pcd(cloud, np.dtype(xyz_dtype))
        with atomic_path(target) as tmp:
            if encoding == "ascii":
                _save_pcd_ascii(pcd, tmp)
            else:
                pcd.save(tmp, encoding=Encoding(encoding))
    elif suffix == ".ply":
        if encoding not in ("ascii", "binary"):
            raise ValueError(f"PLY encoding must be ascii or binary, got {encoding!r}")
        ply, records = _to_ply(cloud, np.dtype(xyz_dtype), text=encoding == "ascii")
        with atomic_path(target) as tmp:
            if encoding == "ascii":
                with tmp.open("wb") as fp:
                    fp.write(ply.header.encode("ascii") + b"\n")
                    _savetxt(fp, records)
            else:
                ply.write(str(tmp))
    else:
        raise ValueError(f"unknown point-cloud suffix {target.suffix!r}; expected .pcd or .ply")
    logger.debug("wrote %s: %d points (%s)", target, len(cloud), encoding)


# --------------------------------------------------------------------------- PCD reading


def _read_pcd(file: Path) -> tuple[npt.NDArray[np.float64], Fields]:
    with file.open("rb") as fp:
        metadata = _read_pcd_header(fp, file)
        payload = fp.read()
    dtype = _pcd_dtype(metadata, file)
    n = metadata.points
    if n == 0:
        records = np.empty(0, dtype)
    elif metadata.data == Encoding.ASCII:
        records = _pcd_ascii_records(payload, dtype, n, file)
    elif metadata.data == Encoding.BINARY:
        need = n * dtype.itemsize
        if len(payload) < need:
            raise InputError(
                f"truncated: header says POINTS {n} ({need} bytes) but {len(payload)} bytes of data follow",
                file,
            )
        records = np.frombuffer(payload, dtype=dtype.newbyteorder("<"), count=n)
    else:
        records = _pcd_compressed_records(payload, metadata, dtype, file)
    return _pcd_columns(records, metadata, file)


def _read_pcd_header(fp: BinaryIO, file: Path) -> MetaData:
    """Collect the header lines up to ``DATA`` and let pypcd4 parse them."""
    lines: list[str] = []
    for _ in range(_MAX_HEADER_LINES):
        raw = fp.readline(_MAX_HEADER_LINE_BYTES)
        if not raw:
            raise InputError("malformed PCD header: the file ends before a DATA line", file)
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError as err:
            raise InputError("malformed PCD header: binary bytes before the DATA line", file) from err
        if not line or line.startswith("#"):
            continue
        lines.append(line)
        if line.upper().startswith("DATA"):
            break
    else:
        raise InputError(f"malformed PCD header: no DATA line in the first {_MAX_HEADER_LINES} lines", file)
    try:
        metadata = MetaData.parse_header(lines)
    except (ValueError, TypeError) as err:
        raise InputError(f"malformed PCD header: {_describe_header_error(lines, err)}", file) from err
    n_fields = len(metadata.fields)
    for key, values in (("SIZE", metadata.size), ("TYPE", metadata.type), ("COUNT", metadata.count)):
        if len(values) != n_fields:
            raise InputError(
                f"malformed PCD header: FIELDS lists {n_fields} fields but {key} has {len(values)} entries",
                file,
            )
    if len(set(metadata.fields)) != n_fields:
        raise InputError(f"malformed PCD header: repeated field names in {' '.join(metadata.fields)}", file)
    if metadata.width * metadata.height != metadata.points:
        raise InputError(
            f"malformed PCD header: WIDTH {metadata.width} x HEIGHT {metadata.height} "
            f"!= POINTS {metadata.points}",
            file,
        )
    return metadata


def _describe_header_error(lines: list[str], err: Exception) -> str:
    """One line out of pypcd4's complaint: a pydantic ValidationError or a failed number conversion."""
    for line in lines:
        key, *values = line.split()
        if key.upper() in _NUMERIC_HEADER_KEYS and not all(_is_number(v) for v in values):
            return f"{key.upper()} has a non-numeric value in {line!r}"
    errors = getattr(err, "errors", None)
    if callable(errors):
        items: list[dict[str, Any]] = errors()
        return "; ".join(f"{'.'.join(str(p) for p in item['loc']).upper()}: {item['msg']}" for item in items)
    return _one_line(err)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def _pcd_dtype(metadata: MetaData, file: Path) -> np.dtype[np.void]:
    for name, kind, size in zip(metadata.fields, metadata.type, metadata.size, strict=True):
        if (kind, size) not in PCD_TYPE_TO_NUMPY_TYPE:
            raise InputError(
                f"malformed PCD header: field {name!r} has unsupported TYPE {kind} SIZE {size}", file
            )
    return metadata.build_dtype()


def _pcd_ascii_records(payload: bytes, dtype: np.dtype[np.void], n: int, file: Path) -> npt.NDArray[np.void]:
    if n == 0:
        return np.empty(0, dtype)
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError as err:
        raise InputError("non-numeric values: the ascii data holds non-text bytes", file) from err
    if not text.strip():
        raise InputError(f"truncated: header says POINTS {n} but no data rows follow", file)
    try:
        records: npt.NDArray[np.void] = np.loadtxt(io.StringIO(text), dtype=dtype, ndmin=1)
    except ValueError as err:
        raise InputError(_diagnose_ascii(text, dtype, n, err), file) from err
    if len(records) < n:
        raise InputError(f"truncated: header says POINTS {n} but the data has {len(records)} rows", file)
    if len(records) > n:
        raise InputError(f"malformed data: header says POINTS {n} but the data has {len(records)} rows", file)
    return records


def _diagnose_ascii(text: str, dtype: np.dtype[np.void], n: int, err: ValueError) -> str:
    """Say why ``loadtxt`` refused the data: a file cut short, or a bad value (error path only)."""
    rows = [line.split() for line in text.splitlines() if line.strip()]
    n_columns = len(dtype.names or ())
    if len(rows) < n:
        return f"truncated: header says POINTS {n} but the data has {len(rows)} rows"
    if len(rows) == n and len(rows[-1]) < n_columns:
        return f"truncated: the last of the {n} data rows has {len(rows[-1])} of its {n_columns} values"
    return f"non-numeric or malformed values in the data: {_one_line(err).split('; use `usecols`')[0]}"


def _pcd_compressed_records(
    payload: bytes, metadata: MetaData, dtype: np.dtype[np.void], file: Path
) -> npt.NDArray[np.void]:
    need = metadata.points * dtype.itemsize
    if len(payload) < 8:
        raise InputError("truncated: the compressed data block has no size words", file)
    compressed_size, uncompressed_size = struct.unpack("<II", payload[:8])
    if uncompressed_size != need:
        raise InputError(
            f"malformed data: the compressed block unpacks to {uncompressed_size} bytes, "
            f"POINTS {metadata.points} needs {need}",
            file,
        )
    if len(payload) - 8 < compressed_size:
        raise InputError(
            f"truncated: the compressed block has {len(payload) - 8} of its {compressed_size} bytes", file
        )
    stream = io.BytesIO(metadata.compose_header().encode("ascii") + payload)
    try:
        records: npt.NDArray[np.void] = PcdCloud.from_fileobj(stream).pc_data  # type: ignore[arg-type]
    except (ValueError, RuntimeError, TypeError) as err:
        raise InputError(f"corrupt compressed data: {_one_line(err)}", file) from err
    return records


def _pcd_columns(
    records: npt.NDArray[np.void], metadata: MetaData, file: Path
) -> tuple[npt.NDArray[np.float64], Fields]:
    counts = dict(zip(metadata.fields, metadata.count, strict=True))
    missing = [axis for axis in "xyz" if counts.get(axis) != 1]
    if missing:
        raise InputError(
            f"no x/y/z fields (missing or not scalar: {' '.join(missing)}; "
            f"fields: {' '.join(metadata.fields)})",
            file,
        )
    points = np.column_stack([records[axis].astype(np.float64) for axis in "xyz"])
    fields: Fields = {}
    for name, kind, size, count in zip(
        metadata.fields, metadata.type, metadata.size, metadata.count, strict=True
    ):
        if name in ("x", "y", "z") or name.startswith(_PCD_PADDING_PREFIX):
            continue
        if count == 1:
            column = _native(records[name])
        else:
            column = np.column_stack([_native(records[f"{name}__{k:04d}"]) for k in range(count)])
        if name in _RGB_FIELDS and (kind, size) == ("F", 4):
            column = column.view(np.uint32)
        fields[name] = column
    return points, fields


def _native(column: npt.NDArray[Any]) -> npt.NDArray[np.generic]:
    """A contiguous, writable copy in native byte order."""
    return np.array(column, dtype=column.dtype.newbyteorder("="), copy=True)


# --------------------------------------------------------------------------- PLY reading


_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}  # fmt: skip


def _check_ply_counts(file: Path) -> None:
    """Refuse a PLY whose header claims more elements than the file can hold, before allocating them."""
    with file.open("rb") as f:
        head = f.read(65536)
    end = head.find(b"end_header")
    if end < 0:
        return  # plyfile reports the malformed header
    data_bytes = file.stat().st_size - (head.find(b"\n", end) + 1)
    binary, known, needed, claimed = False, False, 0, []
    count, row = 0, 0
    for raw in head[:end].decode("ascii", "replace").splitlines():
        words = raw.split()
        if len(words) >= 2 and words[0] == "format":
            known = words[1] in ("ascii", "binary_little_endian", "binary_big_endian")
            binary = words[1].startswith("binary")
        elif len(words) >= 3 and words[0] == "element" and words[2].isdigit():
            needed += count * row
            count, row = int(words[2]), 0
            claimed.append(f"{count} {words[1]}")
        elif len(words) >= 3 and words[0] == "property":
            # Smallest a row can be: its scalar sizes (binary; a list its count only), 2 characters (ascii).
            row += _PLY_SIZES.get(words[2 if words[1] == "list" else 1], 1) if binary else 2
    needed += count * row
    if known and needed > max(data_bytes, 0):  # (an unknown format: plyfile names the header's fault)
        raise InputError(
            f"truncated or corrupt: the header claims {', '.join(claimed)} (at least {needed} bytes of data), "
            f"the file holds {max(data_bytes, 0)}",
            file,
        )


def _read_ply(file: Path) -> tuple[npt.NDArray[np.float64], Fields, int | None, str]:
    _check_ply_counts(file)
    try:
        ply = plyfile.PlyData.read(str(file))
    except plyfile.PlyHeaderParseError as err:
        raise InputError(f"malformed PLY header: {_one_line(err)}", file) from err
    except plyfile.PlyElementParseError as err:
        if "early end-of-file" in str(err):
            raise InputError(f"truncated: {_one_line(err)}", file) from err
        raise InputError(f"non-numeric or malformed values in the data: {_one_line(err)}", file) from err
    except (ValueError, UnicodeDecodeError) as err:
        raise InputError(f"malformed PLY file: {_one_line(err)}", file) from err
    if "vertex" not in ply:
        raise InputError("the PLY file has no vertex element", file)
    vertex = ply["vertex"]
    lists = [p.name for p in vertex.properties if isinstance(p, plyfile.PlyListProperty)]
    if lists:
        raise InputError(f"list properties are not supported in the vertex element: {' '.join(lists)}", file)
    names = [p.name for p in vertex.properties]
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise InputError(f"no x/y/z fields (missing: {' '.join(missing)}; fields: {' '.join(names)})", file)
    records = vertex.data
    points = np.column_stack([records[axis].astype(np.float64) for axis in "xyz"])
    fields: Fields = {name: _native(records[name]) for name in names if name not in ("x", "y", "z")}
    if "rgb" not in fields and all(
        c in fields and fields[c].dtype == np.uint8 for c in ("red", "green", "blue")
    ):
        red, green, blue = (fields.pop(c).astype(np.uint32) for c in ("red", "green", "blue"))
        fields["rgb"] = (red << 16) | (green << 8) | blue
    del records, vertex
    stamp_ns: int | None = None
    frame_id = ""
    for comment in ply.comments:
        if comment.startswith(_STAMP_COMMENT):
            stamp_ns = parse_stamp_ns(comment[len(_STAMP_COMMENT) :].strip())
        elif comment.startswith(_FRAME_COMMENT):
            frame_id = comment[len(_FRAME_COMMENT) :].strip()
    return points, fields, stamp_ns, frame_id


# --------------------------------------------------------------------------- writing


def _checked_fields(cloud: PointCloud, allowed: frozenset[np.dtype[Any]], fmt: str, max_ndim: int) -> Fields:
    """The cloud's fields with ``rgb`` packed to uint32, checked against what ``fmt`` holds."""
    out: Fields = {}
    for name, values in cloud.fields.items():
        arr = np.asarray(values)
        if not _FIELD_NAME.fullmatch(name) or name in ("x", "y", "z"):
            raise ValueError(
                f"field name {name!r} cannot be written to {fmt}: expected a letter then letters, digits "
                "or '_', and not x, y or z"
            )
        if name in _RGB_FIELDS:
            arr = _packed_rgb(arr, name)
        if arr.ndim > max_ndim:
            shape = "(N,)" if max_ndim == 1 else "(N,) or (N, k)"
            raise ValueError(f"field {name!r} must have shape {shape} for {fmt}, got {arr.shape}")
        if arr.dtype.newbyteorder("=") not in allowed:
            kinds = " ".join(sorted(d.str[1:] for d in allowed))
            raise ValueError(
                f"field {name!r} has dtype {arr.dtype}, which {fmt} cannot hold; expected one of {kinds}"
            )
        out[name] = arr
    return out


def _packed_rgb(arr: npt.NDArray[Any], name: str) -> npt.NDArray[np.uint32]:
    if arr.dtype == np.float32:
        return arr.view(np.uint32)
    if np.issubdtype(arr.dtype, np.integer):
        return arr.astype(np.uint32)
    raise ValueError(f"field {name!r} must be packed uint32 (or float-packed float32), got dtype {arr.dtype}")


def _to_pcd(cloud: PointCloud, xyz_dtype: np.dtype[Any]) -> PcdCloud:
    fields = _checked_fields(cloud, _PCD_DTYPES, "PCD", max_ndim=2)
    columns: dict[str, npt.NDArray[Any]] = {
        axis: cloud.points[:, i].astype(xyz_dtype) for i, axis in enumerate("xyz")
    }
    columns.update(fields)
    kinds_sizes = [NUMPY_TYPE_TO_PCD_TYPE[arr.dtype.newbyteorder("=")] for arr in columns.values()]
    n = len(cloud)
    metadata = MetaData.model_validate(
        {
            "fields": tuple(columns),
            "size": tuple(size for _, size in kinds_sizes),
            "type": tuple(kind for kind, _ in kinds_sizes),
            "count": tuple(1 if arr.ndim == 1 else arr.shape[1] for arr in columns.values()),
            "points": n,
            "width": n,
            "height": 1,
        }
    )
    records = np.empty(n, metadata.build_dtype().newbyteorder("<"))
    for name, arr in columns.items():
        if arr.ndim == 1:
            records[name] = arr
        else:
            for k in range(arr.shape[1]):
                records[f"{name}__{k:04d}"] = arr[:, k]
    return PcdCloud(metadata, records)


def _save_pcd_ascii(pcd: PcdCloud, tmp: Path) -> None:
    """ASCII PCD with round-trip precision (pypcd4 writes floats with 10 decimals only)."""
    with tmp.open("wb") as fp:
        fp.write(pcd.metadata.compose_header(data=Encoding.ASCII).encode("ascii"))
        _savetxt(fp, pcd.pc_data)


def _savetxt(fp: BinaryIO, records: npt.NDArray[np.void]) -> None:
    if records.size == 0:
        return
    assert records.dtype.names is not None
    formats = [_text_format(records.dtype[name]) for name in records.dtype.names]
    np.savetxt(fp, records, fmt=formats, delimiter=" ")


def _text_format(dtype: np.dtype[Any]) -> str:
    if dtype.kind == "f":
        return "%.9g" if dtype.itemsize == 4 else "%.17g"
    return "%d"


def _to_ply(
    cloud: PointCloud, xyz_dtype: np.dtype[Any], *, text: bool
) -> tuple[plyfile.PlyData, npt.NDArray[np.void]]:
    fields = _checked_fields(cloud, _PLY_DTYPES, "PLY", max_ndim=1)
    columns: dict[str, npt.NDArray[Any]] = {
        axis: cloud.points[:, i].astype(xyz_dtype) for i, axis in enumerate("xyz")
    }
    rgb = np.asarray(fields.pop("rgb"), dtype=np.uint32) if "rgb" in fields else None
    columns.update(fields)
    if rgb is not None:
        taken = [c for c in ("red", "green", "blue") if c in columns]
        if taken:
            raise ValueError(f"field 'rgb' is written as red green blue, which clash with fields {taken}")
        for shift, channel in ((16, "red"), (8, "green"), (0, "blue")):
            columns[channel] = ((rgb >> shift) & 0xFF).astype(np.uint8)
    records = np.empty(len(cloud), [(name, arr.dtype.newbyteorder("<")) for name, arr in columns.items()])
    for name, arr in columns.items():
        records[name] = arr
    comments = [f"{_STAMP_COMMENT}{cloud.stamp_ns}"]
    if cloud.frame_id:
        if "\n" in cloud.frame_id or "\r" in cloud.frame_id:
            raise ValueError(f"frame_id must be one line, got {cloud.frame_id!r}")
        comments.append(f"{_FRAME_COMMENT}{cloud.frame_id}")
    element = plyfile.PlyElement.describe(records, "vertex")
    return plyfile.PlyData([element], text=text, byte_order="<", comments=comments), records
