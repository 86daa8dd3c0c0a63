"""FLIR's radiometric files: FFF frames, SEQ sequences of them, and radiometric JPEGs.

Every FLIR radiometric format holds the same *FFF* record structure (documented in ExifTool's FLIR
tag pages):

* a 64-byte header: ``"FFF\\0"``, the creating software (16 bytes), the format version (``100``, whose
  byte order gives the header's), the offset and number of entries of the record directory;
* the directory, 32 bytes an entry: record type, subtype, version, index, offset and length of the
  record (the rest is a parent, an object number and a checksum);
* the records. Two matter here. **RawData** (type 1): the raw thermal image's width and height at
  bytes 2 and 4, then from byte 32 either W·H 16-bit raw values or a 16-bit PNG of them, whose values
  are stored byte-swapped. **CameraInfo** (type 32): the object parameters and the camera's constants
  as 32-bit floats at fixed offsets (emissivity at 0x20, ..., ``PlanckR1`` at 0x58, ``PlanckO`` as a
  32-bit integer at 0x308, ``PlanckR2`` at 0x30C), temperatures in kelvin. The first 16-bit word of
  each record is 2 and tells its byte order.

An ``.fff`` file is one such frame; a ``.seq`` file is FFF frames one after the other; a radiometric
JPEG carries one FFF frame cut into APP1 segments that start ``"FLIR\\0"``, a byte 1, the segment's
number and the number of the last segment. CSQ files compress the raw image with JPEG-LS, which no
library installed here decodes: they are refused with a message saying so.

:func:`read_flir` reads any of them into a :class:`FlirFrame` (the raw counts, the
:class:`~thermomap.radiometry.flir.FlirModel` stored in the file, the camera's identity);
:func:`write_flir_jpeg` and :func:`write_fff` write the same layout (the simulator's FLIR files).
"""

from __future__ import annotations

import io
import logging
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
from PIL import Image

from thermomap.errors import InputError
from thermomap.io.atomic import atomic_path
from thermomap.io.files import existing_file
from thermomap.limits import MAX_IMAGE_SIDE_PX
from thermomap.radiometry.flir import (
    Atmosphere,
    CameraConstants,
    FlirModel,
    ObjectParameters,
    raw_from_temperature,
    temperature_from_raw,
)

__all__ = [
    "FLIR_SUFFIXES",
    "FlirFrame",
    "flir_app1_payload",
    "flir_frame_from_kelvin",
    "flir_kelvin",
    "is_flir_file",
    "iter_seq",
    "parse_fff",
    "read_flir",
    "write_fff",
    "write_flir_jpeg",
    "write_seq",
]

logger = logging.getLogger(__name__)

FLIR_SUFFIXES: tuple[str, ...] = (".fff", ".seq", ".csq", ".jpg", ".jpeg")
_MAGIC = b"FFF\0"
_APP1_MAGIC = b"FLIR\0"
_HEADER_BYTES = 64
_ENTRY_BYTES = 32
_DIRECTORY_ENTRIES = 14
_VERSION = 100
_RAW_DATA, _CAMERA_INFO = 1, 32
_CAMERA_INFO_BYTES = 0x500
_APP1_CHUNK = 65535 - 2 - 8
_PNG = b"\x89PNG\r\n\x1a\n"

# CameraInfo: name -> (offset, struct code). Floats unless noted; temperatures are kelvin.
_FLOATS: dict[str, int] = {
    "emissivity": 0x20,
    "distance_m": 0x24,
    "reflected_k": 0x28,
    "atmosphere_k": 0x2C,
    "window_k": 0x30,
    "window_transmission": 0x34,
    "relative_humidity": 0x3C,
    "R1": 0x58,
    "B": 0x5C,
    "F": 0x60,
    "alpha1": 0x70,
    "alpha2": 0x74,
    "beta1": 0x78,
    "beta2": 0x7C,
    "x": 0x80,
    "range_max_k": 0x90,
    "range_min_k": 0x94,
    "field_of_view_deg": 0x1B4,
    "R2": 0x30C,
}
_PLANCK_O = 0x308  # int32
_STRINGS: dict[str, tuple[int, int]] = {
    "camera_model": (0xD4, 32),
    "camera_part_number": (0xF4, 16),
    "camera_serial_number": (0x104, 16),
    "camera_software": (0x114, 16),
    "lens_model": (0x170, 32),
}


@dataclass(frozen=True)
class FlirFrame:
    """One FLIR radiometric frame as stored.

    Attributes
    ----------
    raw
        (H, W) uint16 raw detector signal.
    model
        The camera constants, atmospheric constants and object parameters stored with it.
    camera
        ``camera_model``, ``camera_serial_number``, ``lens_model``, ... as stored (may be empty strings).
    range_k
        The camera's calibrated temperature range (min, max) in kelvin, when stored.
    """

    raw: npt.NDArray[np.uint16]
    model: FlirModel
    camera: dict[str, str] = field(default_factory=dict)
    range_k: tuple[float, float] | None = None

    @property
    def width(self) -> int:
        return int(self.raw.shape[1])

    @property
    def height(self) -> int:
        return int(self.raw.shape[0])


def flir_kelvin(
    frame: FlirFrame, source: str | os.PathLike[str], model: FlirModel | None = None
) -> np.ndarray:
    """The frame's object temperatures in kelvin with FLIR's full conversion (``model`` or its own).

    Raises
    ------
    InputError
        Naming ``source``: the model leaves no object signal, or some pixels fall outside the
        Planck inversion's domain with these constants.
    """
    model = frame.model if model is None else model
    try:
        kelvin = temperature_from_raw(frame.raw, model)
    except ValueError as err:
        raise InputError(str(err), source) from err
    bad = ~np.isfinite(kelvin)
    if bad.any():
        c = model.camera
        raise InputError(
            f"the Planck inversion is undefined for {int(bad.sum())} of {bad.size} pixels with the "
            f"constants (R1 {c.R1:g}, R2 {c.R2:g}, B {c.B:g}, F {c.F:g}, O {c.O:g}): the object signal is "
            "at or below -O",
            source,
        )
    return kelvin


def flir_frame_from_kelvin(
    kelvin: npt.ArrayLike, model: FlirModel, camera: dict[str, str] | None = None
) -> FlirFrame:
    """The frame a FLIR camera with ``model`` records of objects at ``kelvin``: raw rounded to uint16.

    Raises
    ------
    ValueError
        Some temperature gives a raw value outside 0..65535 (or is not finite) with these constants.
    """
    raw = np.rint(raw_from_temperature(kelvin, model))
    if not np.all(np.isfinite(raw) & (raw >= 0) & (raw <= np.iinfo(np.uint16).max)):
        raise ValueError("the temperatures give raw values outside 0..65535 with these camera constants")
    return FlirFrame(raw.astype(np.uint16), model, dict(camera or {}))


def is_flir_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` starts like an FFF/SEQ/CSQ file or is a JPEG with FLIR APP1 segments."""
    try:
        with Path(path).open("rb") as f:
            head = f.read(4)
            if head == _MAGIC:
                return True
            if head[:2] != b"\xff\xd8":
                return False
            f.seek(0)
            data = f.read(1 << 20)  # APP1 segments precede the image data
    except OSError:
        return False
    return _jpeg_segments(data, None, first_only=True) is not None


def read_flir(path: str | os.PathLike[str]) -> FlirFrame:
    """Read a ``.fff`` frame, a radiometric JPEG, or the first frame of a ``.seq`` file.

    Raises
    ------
    InputError
        Missing or empty file; a JPEG without FLIR data or without a raw thermal image (a FLIR
        JPEG that is not radiometric); a truncated or malformed FFF record; a CSQ file.
    """
    file = existing_file(path)
    data = file.read_bytes()
    if data[:2] == b"\xff\xd8":
        payload = flir_app1_payload(data, file)
        if payload is None:
            raise InputError("a JPEG without FLIR radiometric data (no FLIR APP1 segment)", file)
        return parse_fff(payload, file, jpeg=True)
    if file.suffix.lower() in (".seq", ".csq"):
        return next(iter_seq(file, data))
    return parse_fff(data, file)


def iter_seq(path: str | os.PathLike[str], data: bytes | None = None) -> Iterator[FlirFrame]:
    """The frames of a SEQ file in order (an FFF file is a one-frame SEQ).

    Raises
    ------
    InputError
        The file does not start with an FFF frame, or a frame is cut short.
    """
    file = Path(path)
    if data is None:
        data = existing_file(file).read_bytes()
    start, k = 0, 0
    while start < len(data):
        frame, end = _parse_fff_at(data, start, file, what=f"frame {k} (at byte {start})")
        yield frame
        k += 1
        nxt = data.find(_MAGIC, end)
        if nxt < 0:
            if len(data) - end > _HEADER_BYTES:
                raise InputError(f"{len(data) - end} bytes after frame {k - 1} are not an FFF frame", file)
            return
        start = nxt


def parse_fff(data: bytes, source: str | os.PathLike[str], *, jpeg: bool = False) -> FlirFrame:
    """Parse one FFF frame from ``data`` (``source`` names it in errors)."""
    return _parse_fff_at(data, 0, Path(source), what="the FLIR data" if jpeg else "the FFF frame", jpeg=jpeg)[
        0
    ]


def _order(word: int) -> Literal["<", ">"] | None:
    return "<" if word == 0x0002 else ">" if word == 0x0200 else None


def _parse_fff_at(
    data: bytes, start: int, file: Path, *, what: str, jpeg: bool = False
) -> tuple[FlirFrame, int]:
    head = data[start : start + _HEADER_BYTES]
    if len(head) < _HEADER_BYTES or head[:4] != _MAGIC:
        if head[:4] == _MAGIC:
            raise InputError(f"truncated: {what} has {len(head)} of its {_HEADER_BYTES} header bytes", file)
        raise InputError(f"not a FLIR FFF file: {what} does not start with 'FFF\\0'", file)
    bo: Literal["<", ">"]
    if struct.unpack_from(">I", head, 20)[0] == _VERSION:
        bo = ">"
    elif struct.unpack_from("<I", head, 20)[0] == _VERSION:
        bo = "<"
    else:
        raise InputError(f"{what}: unknown FFF version (expected {_VERSION})", file)
    dir_offset, n_entries = struct.unpack_from(bo + "II", head, 24)
    dir_end = start + dir_offset + _ENTRY_BYTES * n_entries
    if n_entries > 4096 or dir_end > len(data):
        raise InputError(
            f"truncated: {what} needs {dir_end - start} bytes for its record directory, "
            f"{len(data) - start} are left",
            file,
        )
    records: dict[int, bytes] = {}
    end = dir_end
    for i in range(n_entries):
        kind, _sub, _ver, _idx, offset, length = struct.unpack_from(
            bo + "HHIIII", data, start + dir_offset + 32 * i
        )
        if kind == 0:
            continue
        rec_end = start + offset + length
        if rec_end > len(data):
            raise InputError(
                f"truncated: {what} needs {rec_end - start} bytes for record type {kind}, "
                f"{len(data) - start} are left",
                file,
            )
        end = max(end, rec_end)
        records.setdefault(kind, data[start + offset : rec_end])
    if _RAW_DATA not in records:
        kind_of = "a FLIR JPEG without radiometric data" if jpeg else f"{what} is not radiometric"
        raise InputError(f"{kind_of} (no raw thermal image record)", file)
    if _CAMERA_INFO not in records:
        raise InputError(f"{what} has no camera-info record (no Planck constants)", file)
    raw = _raw_image(records[_RAW_DATA], file, what)
    model, camera, range_k = _camera_info(records[_CAMERA_INFO], file, what)
    return FlirFrame(raw, model, camera, range_k), end


def _raw_image(rec: bytes, file: Path, what: str) -> npt.NDArray[np.uint16]:
    bo = _order(struct.unpack_from("<H", rec, 0)[0]) if len(rec) >= 32 else None
    if bo is None:
        raise InputError(f"{what}: malformed raw-data record", file)
    width, height = struct.unpack_from(bo + "HH", rec, 2)
    if not (0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX):
        raise InputError(f"{what}: raw thermal image of {width}x{height} pixels", file)
    body = rec[32:]
    if body[:8] == _PNG:
        # Pillow, not OpenCV: a corrupt PNG raises here instead of libpng printing to stderr.
        try:
            with Image.open(io.BytesIO(body)) as png:
                png.load()
                image = np.asarray(png)
        except (OSError, SyntaxError, ValueError, zlib.error) as err:
            raise InputError(f"{what}: the raw thermal PNG is corrupt ({err})", file) from err
        if image.shape != (height, width) or image.dtype.kind not in "ui" or image.max(initial=0) > 0xFFFF:
            raise InputError(f"{what}: the raw thermal PNG does not decode to {width}x{height} 16-bit", file)
        return np.ascontiguousarray(image.astype(np.uint16).byteswap())  # FLIR stores the values byte-swapped
    if body[:2] == b"\xff\xd8":
        raise InputError(
            f"{what}: the raw thermal image is JPEG-LS compressed (CSQ), which thermomap does not decode; "
            "export the frames as FFF or radiometric JPEG in FLIR's software",
            file,
        )
    need = 2 * width * height
    if len(body) < need:
        raise InputError(f"truncated: {what} has {len(body)} of {need} raw image bytes", file)
    dtype = np.dtype(np.uint16).newbyteorder(bo)
    return np.frombuffer(body[:need], dtype=dtype).reshape(height, width).astype(np.uint16)


def _camera_info(
    rec: bytes, file: Path, what: str
) -> tuple[FlirModel, dict[str, str], tuple[float, float] | None]:
    bo = _order(struct.unpack_from("<H", rec, 0)[0]) if len(rec) >= _PLANCK_O + 8 else None
    if bo is None:
        raise InputError(f"{what}: malformed camera-info record", file)
    v = {name: float(struct.unpack_from(bo + "f", rec, off)[0]) for name, off in _FLOATS.items()}
    v["O"] = float(struct.unpack_from(bo + "i", rec, _PLANCK_O)[0])
    humidity = v["relative_humidity"]
    v["relative_humidity"] = humidity / 100.0 if humidity > 2 else humidity  # some cameras store percent
    try:
        model = FlirModel(
            CameraConstants(R1=v["R1"], R2=v["R2"], B=v["B"], F=v["F"], O=v["O"]),
            Atmosphere(alpha1=v["alpha1"], alpha2=v["alpha2"], beta1=v["beta1"], beta2=v["beta2"], x=v["x"]),
            ObjectParameters(
                emissivity=v["emissivity"],
                distance_m=v["distance_m"],
                reflected_k=v["reflected_k"],
                atmosphere_k=v["atmosphere_k"],
                relative_humidity=v["relative_humidity"],
                window_k=v["window_k"],
                window_transmission=v["window_transmission"],
            ),
        )
    except ValueError as err:
        raise InputError(f"{what}: {err}", file) from err
    camera = {
        name: rec[off : off + n].split(b"\0")[0].decode("latin-1").strip()
        for name, (off, n) in _STRINGS.items()
    }
    lo, hi = v["range_min_k"], v["range_max_k"]
    return model, camera, ((lo, hi) if 0 < lo < hi else None)


def _jpeg_segments(
    data: bytes, file: Path | None, *, first_only: bool = False
) -> dict[int, tuple[int, bytes]] | None:
    """FLIR APP1 segments of a JPEG: ``{number: (last number, chunk)}``; None if there are none."""
    found: dict[int, tuple[int, bytes]] = {}
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            break
        marker = data[pos + 1]
        if marker == 0xFF:
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        if marker in (0xDA, 0xD9):  # image data: no APP segment follows
            break
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        payload = data[pos + 4 : pos + 2 + length]
        if marker == 0xE1 and payload[:5] == _APP1_MAGIC and len(payload) >= 8:
            if first_only:
                return {payload[6]: (payload[7], b"")}
            if len(payload) < length - 2 and file is not None:
                raise InputError("truncated FLIR JPEG: an APP1 segment is cut short", file)
            found[payload[6]] = (payload[7], payload[8:])
        pos += 2 + length
    return found or None


def flir_app1_payload(data: bytes, file: str | os.PathLike[str]) -> bytes | None:
    """The FFF frame carried in a JPEG's FLIR APP1 segments; None when the JPEG has none.

    Raises
    ------
    InputError
        Segments are missing or disagree on their count.
    """
    path = Path(file)
    segments = _jpeg_segments(data, path)
    if segments is None:
        return None
    last = {count for count, _ in segments.values()}
    if len(last) != 1 or sorted(segments) != list(range(next(iter(last)) + 1)):
        raise InputError(
            f"FLIR APP1 segments {sorted(segments)} of {sorted(last)} are incomplete or inconsistent", path
        )
    return b"".join(segments[k][1] for k in sorted(segments))


def _fff_bytes(frame: FlirFrame, *, png: bool, creator: str = "thermomap") -> bytes:
    h, w = frame.raw.shape
    raw = np.ascontiguousarray(frame.raw, dtype=np.uint16)
    if png:
        ok, encoded = cv2.imencode(".png", raw.byteswap())
        if not ok:
            raise OSError("OpenCV could not encode the raw thermal PNG")
        body = encoded.tobytes()
    else:
        body = raw.astype("<u2").tobytes()
    raw_rec = struct.pack("<HHH", 2, w, h).ljust(32, b"\0") + body
    info = bytearray(_CAMERA_INFO_BYTES)
    struct.pack_into("<H", info, 0, 2)
    m = frame.model
    values = {
        **{k: getattr(m.camera, k) for k in ("R1", "R2", "B", "F")},
        **{k: getattr(m.atmosphere, k) for k in ("alpha1", "alpha2", "beta1", "beta2", "x")},
        **{f: getattr(m.object, f) for f in ObjectParameters.__dataclass_fields__},
        "range_min_k": frame.range_k[0] if frame.range_k else 0.0,
        "range_max_k": frame.range_k[1] if frame.range_k else 0.0,
        "field_of_view_deg": 0.0,
    }
    for name, off in _FLOATS.items():
        struct.pack_into("<f", info, off, float(values[name]))
    struct.pack_into("<i", info, _PLANCK_O, round(m.camera.O))
    for name, (off, n) in _STRINGS.items():
        text = frame.camera.get(name, "").encode("latin-1")[: n - 1]
        info[off : off + len(text)] = text
    # Record subtypes: raw data 2 = little-endian values, 3 = PNG; 1 for other records. Cameras reserve
    # a directory of 14 entries and leave the unused ones zero; some readers rely on that.
    records = [(_RAW_DATA, 3 if png else 2, raw_rec), (_CAMERA_INFO, 1, bytes(info))]
    header = bytearray(_HEADER_BYTES)
    header[0:4] = _MAGIC
    header[4:20] = creator.encode("ascii")[:16].ljust(16, b"\0")
    struct.pack_into(">IIII", header, 20, _VERSION, _HEADER_BYTES, _DIRECTORY_ENTRIES, len(records) + 1)
    directory = bytearray(_ENTRY_BYTES * _DIRECTORY_ENTRIES)
    offset = _HEADER_BYTES + len(directory)
    for index, (kind, sub, rec) in enumerate(records, start=1):
        struct.pack_into(
            ">HHIIIIIII",
            directory,
            _ENTRY_BYTES * (index - 1),
            kind,
            sub,
            _VERSION,
            index,
            offset,
            len(rec),
            0,
            0,
            0,
        )
        offset += len(rec)
    return bytes(header) + bytes(directory) + b"".join(rec for _, _, rec in records)


def write_fff(path: str | os.PathLike[str], frame: FlirFrame) -> None:
    """Write one FFF frame (raw values uncompressed), atomically."""
    with atomic_path(Path(path)) as tmp:
        tmp.write_bytes(_fff_bytes(frame, png=False))


def write_seq(path: str | os.PathLike[str], frames: list[FlirFrame]) -> None:
    """Write FFF frames one after the other, as a SEQ file, atomically."""
    with atomic_path(Path(path)) as tmp:
        tmp.write_bytes(b"".join(_fff_bytes(f, png=False) for f in frames))


def write_flir_jpeg(
    path: str | os.PathLike[str], frame: FlirFrame, picture: npt.NDArray[np.uint8] | None = None
) -> None:
    """Write a radiometric JPEG as FLIR cameras do, atomically.

    The visible image is ``picture`` (8-bit grey or BGR) or, by default, the raw image stretched to
    8 bits; the FFF frame (raw values as a byte-swapped 16-bit PNG, camera info) follows the JPEG's
    start in FLIR APP1 segments of at most 64 KiB.
    """
    if picture is None:
        r = frame.raw.astype(np.float64)
        lo, hi = float(r.min()), float(r.max())
        picture = np.round(255.0 * (r - lo) / max(hi - lo, 1.0)).astype(np.uint8)
    ok, encoded = cv2.imencode(".jpg", picture)
    if not ok:
        raise OSError("OpenCV could not encode the JPEG")
    jpeg = encoded.tobytes()
    fff = _fff_bytes(frame, png=True)
    chunks = [fff[i : i + _APP1_CHUNK] for i in range(0, len(fff), _APP1_CHUNK)]
    if len(chunks) > 256:
        raise ValueError(f"a raw image of {frame.width}x{frame.height} does not fit in 256 APP1 segments")
    segments = b"".join(
        b"\xff\xe1"
        + (len(chunk) + 10).to_bytes(2, "big")
        + _APP1_MAGIC
        + bytes((1, k, len(chunks) - 1))
        + chunk
        for k, chunk in enumerate(chunks)
    )
    with atomic_path(Path(path)) as tmp:
        tmp.write_bytes(jpeg[:2] + segments + jpeg[2:])
