"""Thermal image files: 16-bit PNG/TIFF counts, float32 TIFF kelvin, 8-bit pictures.

Radiometric frames stay lossless end to end: ``mono16`` is written only to 16-bit PNG or
TIFF and ``32FC1`` only to float32 TIFF; anything that would squeeze them is refused.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from thermomap.errors import InputError
from thermomap.io.atomic import atomic_path
from thermomap.io.files import existing_file
from thermomap.io.flir import flir_kelvin, is_flir_file, read_flir
from thermomap.io.folders import parse_stamp_ns
from thermomap.limits import MAX_IMAGE_SIDE_PX
from thermomap.radiometry.flir import FlirSettings, flir_model_from_dict
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, ThermalFrame

__all__ = ["check_frame_image", "header_size", "read_image", "write_image", "write_png8"]

logger = logging.getLogger(__name__)

# A corrupt file is reported once, by the InputError naming it; OpenCV's codecs (libtiff, libpng) would
# also print their own lines on stderr.
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)

Pixels = npt.NDArray[np.integer[Any] | np.floating[Any]]

_LOSSLESS_8BIT = (".png", ".tif", ".tiff")
_SUFFIXES_BY_ENCODING: dict[str, tuple[str, ...]] = {
    "mono16": (".png", ".tif", ".tiff"),
    "32FC1": (".tif", ".tiff"),
    "mono8": (*_LOSSLESS_8BIT, ".jpg", ".jpeg"),
    "bgr8": (*_LOSSLESS_8BIT, ".jpg", ".jpeg"),
    "rgb8": (*_LOSSLESS_8BIT, ".jpg", ".jpeg"),
}
_DTYPE_BY_ENCODING: dict[str, type[np.generic]] = {
    "mono16": np.uint16,
    "32FC1": np.float32,
    "mono8": np.uint8,
    "bgr8": np.uint8,
    "rgb8": np.uint8,
}


def read_image(
    path: str | os.PathLike[str],
    kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
    *,
    flir_settings: FlirSettings | None = None,
) -> ThermalFrame:
    """Read an image file as a :class:`~thermomap.types.ThermalFrame`.

    Parameters
    ----------
    path
        A FLIR radiometric file (``.fff``, the first frame of a ``.seq``, or a JPEG with FLIR's
        radiometric APP1 data) -> ``32FC1`` object temperatures in kelvin, converted with the
        camera constants and object parameters stored in the file (:mod:`thermomap.io.flir`).
        Otherwise any format OpenCV reads; the encoding follows the pixel type: 16-bit single channel
        (PNG, TIFF) -> ``mono16`` counts; float single channel (TIFF) -> ``32FC1`` kelvin (float64
        files are narrowed to float32); 8-bit single channel -> ``mono8``; 8-bit colour ->
        ``bgr8`` (an alpha channel is dropped).
    kelvin_per_count
        Scale of ``mono16`` counts, kelvin per count (> 0).
    flir_settings
        FLIR files: values that replace the stored ones (see
        :func:`~thermomap.radiometry.flir.load_flir_settings`); ``None``: the file's own.

    Returns
    -------
    ThermalFrame
        ``image`` (H, W) or (H, W, 3); ``stamp_ns`` parsed from a time-stamp file name
        (``1700000000123456789.png`` or ``1700000000.123.png``), else 0; ``frame_id`` empty.

    Raises
    ------
    InputError
        The file is missing, empty, unreadable or corrupt, claims (in its PNG/TIFF header) or has more than
        :data:`~thermomap.limits.MAX_IMAGE_SIDE_PX` pixels a side, or its pixel type is not one above.
    ValueError
        ``kelvin_per_count`` is not a positive finite number.
    """
    if not (math.isfinite(kelvin_per_count) and kelvin_per_count > 0):
        raise ValueError(f"kelvin_per_count must be a positive finite number, got {kelvin_per_count}")
    file = Path(path)
    existing_file(file)
    if file.suffix.lower() in (".fff", ".seq", ".csq") or (
        file.suffix.lower() in (".jpg", ".jpeg") and is_flir_file(file)
    ):
        return _read_flir_frame(file, flir_settings)
    claimed = header_size(file)
    if claimed is not None:
        _check_size(claimed, file, "its header claims ")
    try:
        image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
    except cv2.error as err:  # OpenCV's own limits (e.g. CV_IO_MAX_IMAGE_PIXELS), other formats' headers
        reason = str(err).strip().splitlines()[-1] if str(err).strip() else "decoder error"
        raise InputError(f"OpenCV could not decode the image ({reason})", file) from err
    if image is None:
        raise InputError("unreadable or corrupt image (OpenCV could not decode it)", file)
    image = np.asarray(image)
    _check_size((int(image.shape[1]), int(image.shape[0])), file, "")
    channels = 1 if image.ndim == 2 else int(image.shape[2])
    encoding: str
    if image.dtype == np.uint16 and channels == 1:
        encoding = "mono16"
    elif image.dtype in (np.float32, np.float64) and channels == 1:
        encoding, image = "32FC1", image.astype(np.float32, copy=False)
    elif image.dtype == np.uint8 and channels == 1:
        encoding = "mono8"
    elif image.dtype == np.uint8 and channels in (3, 4):
        encoding, image = "bgr8", np.ascontiguousarray(image[:, :, :3])
    else:
        raise InputError(
            f"unsupported pixel type: {channels} channel(s) of {image.dtype} "
            "(expected 16-bit or float single channel, or 8-bit grey or colour)",
            file,
        )
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    stamp_ns = parse_stamp_ns(file.stem)
    logger.debug("read %s: %s %s", file, encoding, image.shape)
    return ThermalFrame(
        image=image,
        encoding=encoding,
        stamp_ns=0 if stamp_ns is None else stamp_ns,
        kelvin_per_count=kelvin_per_count,
    )


def _read_flir_frame(file: Path, settings: FlirSettings | None) -> ThermalFrame:
    """A FLIR radiometric file as ``32FC1`` kelvin, converted with the file's constants and settings."""
    flir = read_flir(file)
    model = flir.model
    if settings:
        try:
            model = flir_model_from_dict(settings, base=model)
        except (TypeError, ValueError) as err:
            raise InputError(f"the FLIR settings given do not apply: {err}", file) from err
    kelvin = flir_kelvin(flir, file, model)
    stamp_ns = parse_stamp_ns(file.stem)
    logger.debug("read %s: FLIR %s %dx%d", file, flir.camera.get("camera_model", ""), flir.width, flir.height)
    return ThermalFrame(
        image=kelvin.astype(np.float32), encoding="32FC1", stamp_ns=0 if stamp_ns is None else stamp_ns
    )


def _check_size(size: tuple[int, int], file: Path, what: str) -> None:
    w, h = size
    if max(w, h) > MAX_IMAGE_SIDE_PX or min(w, h) < 1:
        raise InputError(
            f"{what}{w}x{h} pixels; images of 1 to {MAX_IMAGE_SIDE_PX} pixels a side are read", file
        )


def header_size(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """The ``(width, height)`` a PNG or TIFF file's header claims, read before decoding; None for other files.

    A header claiming an absurd size is then refused without allocating it. A TIFF's first image is read.
    """
    try:
        with Path(path).open("rb") as f:
            head = f.read(24)
            if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24 and head[12:16] == b"IHDR":
                return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            if head[:4] in (b"II*\x00", b"MM\x00*"):
                return _tiff_size(f, "little" if head[:2] == b"II" else "big", head)
    except OSError:
        return None
    return None


def _tiff_size(f: Any, order: Literal["little", "big"], head: bytes) -> tuple[int, int] | None:
    f.seek(int.from_bytes(head[4:8], order))
    n = int.from_bytes(f.read(2), order)
    size: dict[int, int] = {}
    for _ in range(min(n, 4096)):
        entry = f.read(12)
        if len(entry) < 12:
            break
        tag, kind = int.from_bytes(entry[0:2], order), int.from_bytes(entry[2:4], order)
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT (3) or LONG (4)
            size[tag] = int.from_bytes(entry[8:10] if kind == 3 else entry[8:12], order)
    if 256 in size and 257 in size:
        return size[256], size[257]
    return None


def write_image(path: str | os.PathLike[str], frame: ThermalFrame) -> None:
    """Write a frame losslessly, atomically, in the format given by the suffix.

    ``mono16`` -> 16-bit ``.png`` (or ``.tif``/``.tiff``); ``32FC1`` -> float32 ``.tif``/``.tiff``;
    ``mono8``/``bgr8``/``rgb8`` -> ``.png``, ``.tif``/``.tiff`` or ``.jpg``/``.jpeg`` (``rgb8`` is
    stored in OpenCV's BGR order and reads back as ``bgr8``). The stamp and frame id are not
    stored; name the file ``<stamp_ns>.png`` to keep the stamp.

    Parameters
    ----------
    path
        Target file; its suffix picks the format.
    frame
        The frame; see :func:`check_frame_image` for the accepted image shapes and dtypes.

    Raises
    ------
    ValueError
        The suffix cannot hold the encoding without loss (``mono16`` to ``.jpg``, ``32FC1`` to
        ``.png``), the encoding is unknown, or the image does not match it.
    OSError
        OpenCV failed to write the file.
    """
    target = Path(path)
    image = check_frame_image(frame.image, frame.encoding)
    suffix = target.suffix.lower()
    allowed = _SUFFIXES_BY_ENCODING[frame.encoding]
    if suffix not in allowed:
        kind = "radiometric " if frame.is_radiometric else ""
        raise ValueError(
            f"cannot write a {kind}{frame.encoding} frame to {target.name!r} without loss; "
            f"use one of {', '.join(allowed)}"
        )
    if frame.encoding == "rgb8":
        image = np.ascontiguousarray(image[:, :, ::-1])
    _imwrite(target, image)


def write_png8(path: str | os.PathLike[str], image_u8: npt.ArrayLike, *, bgr: bool = False) -> None:
    """Write an 8-bit display picture (a colour-mapped overlay, a detection view) as PNG.

    Parameters
    ----------
    path
        Target ``.png`` file.
    image_u8
        (H, W) grey or (H, W, 3) colour, uint8; colour in RGB order unless ``bgr``.
    bgr
        The colour channels are in OpenCV's BGR order.

    Raises
    ------
    ValueError
        The suffix is not ``.png``, or the image is not (H, W) or (H, W, 3) uint8.
    """
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise ValueError(f"write_png8 writes .png files, got {target.name!r}")
    image: Pixels = np.asarray(image_u8)
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(
            f"image_u8 must be (H, W) or (H, W, 3) uint8, got shape {image.shape} dtype {image.dtype}"
        )
    if image.ndim == 3 and not bgr:
        image = image[:, :, ::-1]
    _imwrite(target, np.ascontiguousarray(image))


def check_frame_image(image: npt.ArrayLike, encoding: str) -> Pixels:
    """Check that an image matches its encoding and return it as an array.

    Expected: ``mono16`` (H, W) uint16; ``32FC1`` (H, W) floating (returned as float32);
    ``mono8`` (H, W) uint8; ``bgr8``/``rgb8`` (H, W, 3) uint8. H and W must be positive.

    Raises
    ------
    ValueError
        Naming the expected and the received shape and dtype.
    """
    if encoding not in _DTYPE_BY_ENCODING:
        raise ValueError(f"unknown encoding {encoding!r}; expected one of {', '.join(_DTYPE_BY_ENCODING)}")
    arr = np.asarray(image)
    colour = encoding in ("bgr8", "rgb8")
    want_shape = "(H, W, 3)" if colour else "(H, W)"
    shape_ok = (arr.ndim == 3 and arr.shape[2] == 3) if colour else arr.ndim == 2
    want_dtype = np.dtype(_DTYPE_BY_ENCODING[encoding])
    dtype_ok = np.issubdtype(arr.dtype, np.floating) if encoding == "32FC1" else arr.dtype == want_dtype
    if not (shape_ok and dtype_ok and arr.size > 0):
        raise ValueError(
            f"a {encoding} image must be {want_shape} {want_dtype} with H, W > 0, "
            f"got shape {arr.shape} dtype {arr.dtype}"
        )
    if encoding == "32FC1":
        return arr.astype(np.float32, copy=False)
    return arr


def _imwrite(target: Path, image: Pixels) -> None:
    with atomic_path(target) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"{target}: OpenCV could not write the image")
    logger.debug("wrote %s: %s %s", target, image.dtype, image.shape)
