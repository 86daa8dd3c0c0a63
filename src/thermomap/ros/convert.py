"""Conversions between rospy (genpy) messages and thermomap's types, without importing rospy.

rospy hands the nodes *genpy* messages, whose ``time`` fields are ``genpy.Time`` with ``secs`` and
``nsecs`` and whose ``uint8[]`` fields are ``bytes``. The layouts and conventions are those of
:mod:`thermomap.io.ros_messages` (the same bytes as the bag writers); only the copies differ:

- decoding views the message's ``data`` through a numpy dtype built from its own layout: an image
  is a read-only view of the message buffer (no pixel copied), a cloud's ``x y z`` are converted to
  float64 in one pass per axis and each extra field is one contiguous copy (invalid points are left
  out in the same pass). Unusual layouts (big-endian, padded rows, organised clouds with row
  padding) go through :func:`thermomap.io.ros_messages.decode_pointcloud2` / ``decode_image``.
- encoding writes the points (or pixels) once, straight into a ``bytearray`` that becomes the
  message's ``data`` (genpy serialises ``bytearray`` like ``bytes``); the header and field list are
  copied from the ``rosbags`` message of :mod:`thermomap.io.ros_messages` (:func:`to_genpy`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from thermomap.io.ros_messages import (
    decode_image,
    decode_pointcloud2,
    encode_image,
    encode_pointcloud2,
    pointcloud2_dtype,
    typestore_for,
)
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, PointCloud, ThermalFrame

__all__ = [
    "cloud_from_genpy",
    "cloud_to_genpy",
    "image_from_genpy",
    "image_to_genpy",
    "stamp_ns_of",
    "to_genpy",
]

MessageClassLookup = Callable[[str], Any]
"""``"sensor_msgs/PointField"`` → the genpy class (``genpy.message.get_message_class``)."""

_NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class _Stamp:
    sec: int
    nanosec: int


@dataclass(frozen=True)
class _Header:
    stamp: _Stamp
    frame_id: str


class _View:
    """The message's own attributes, except ``header`` with ``sec``/``nanosec`` stamp names."""

    def __init__(self, msg: Any) -> None:
        self._msg = msg
        stamp = msg.header.stamp
        sec = getattr(stamp, "secs", None)
        if sec is None:
            sec, nsec = stamp.sec, stamp.nanosec
        else:
            nsec = stamp.nsecs
        self.header = _Header(_Stamp(int(sec), int(nsec)), str(msg.header.frame_id))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._msg, name)


def stamp_ns_of(msg: Any) -> int:
    """Header stamp of a genpy (``secs``/``nsecs``) or rosbags (``sec``/``nanosec``) message, ns."""
    stamp = _View(msg).header.stamp
    return stamp.sec * _NS_PER_S + stamp.nanosec


_PIXEL_DTYPES: dict[str, np.dtype[Any]] = {
    "mono8": np.dtype("u1"),
    "mono16": np.dtype("<u2"),
    "32FC1": np.dtype("<f4"),
}
_XYZ = ("x", "y", "z")


def image_from_genpy(msg: Any, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT) -> ThermalFrame:
    """Decode a rospy ``sensor_msgs/Image`` (see :func:`thermomap.io.ros_messages.decode_image`).

    Unpadded little-endian ``mono8``/``mono16``/``32FC1`` images (every camera driver's layout)
    come back as a read-only (H, W) view of ``msg.data``; other layouts as an owned copy.

    Raises
    ------
    InputError
        Unknown encoding or inconsistent layout.
    ValueError
        ``kelvin_per_count`` not a positive finite number.
    """
    pixel = _PIXEL_DTYPES.get(str(msg.encoding))
    height, width = int(msg.height), int(msg.width)
    data = msg.data
    if (
        pixel is None
        or (msg.is_bigendian and pixel.itemsize > 1)
        or int(msg.step) != width * pixel.itemsize
        or not isinstance(data, bytes | bytearray | memoryview)
        or len(data) < height * width * pixel.itemsize
        or not (np.isfinite(kelvin_per_count) and kelvin_per_count > 0)
    ):
        return decode_image(_View(msg), kelvin_per_count)
    image = np.frombuffer(data, dtype=pixel, count=height * width).reshape(height, width)
    view = _View(msg)
    return ThermalFrame(
        image,
        str(msg.encoding),
        stamp_ns=view.header.stamp.sec * _NS_PER_S + view.header.stamp.nanosec,
        frame_id=view.header.frame_id,
        kelvin_per_count=float(kelvin_per_count),
    )


def cloud_from_genpy(msg: Any, drop_invalid: bool = True) -> PointCloud:
    """Decode a rospy ``sensor_msgs/PointCloud2`` (see :func:`thermomap.io.ros_messages.decode_pointcloud2`).

    Parameters
    ----------
    msg
        The message; unorganised or unpadded little-endian clouds take the one-pass path.
    drop_invalid
        Leave out points with a non-finite coordinate or exactly (0, 0, 0) (no return).

    Returns
    -------
    PointCloud
        ``points`` (N, 3) float64 metres; extra fields contiguous, native byte order, packed
        ``rgb``/``rgba`` as uint32.

    Raises
    ------
    InputError
        Inconsistent layout.
    """
    view = _View(msg)
    height, width, point_step = int(msg.height), int(msg.width), int(msg.point_step)
    n_points = height * width
    data = msg.data
    if (
        msg.is_bigendian
        or (height > 1 and int(msg.row_step) != width * point_step)
        or not isinstance(data, bytes | bytearray | memoryview)
        or len(data) < n_points * point_step
        or n_points == 0
    ):
        return decode_pointcloud2(view, drop_invalid)
    dtype = pointcloud2_dtype(msg.fields, point_step, False)
    fields: dict[str, Any] = dict(dtype.fields or {})
    if any(axis not in fields or fields[axis][0].shape != () for axis in _XYZ):
        return decode_pointcloud2(view, drop_invalid)  # raises the one-line reason
    records = np.frombuffer(data, dtype=dtype, count=n_points)
    points = np.empty((n_points, 3), dtype=np.float64)
    for index, axis in enumerate(_XYZ):
        points[:, index] = records[axis]
    keep: npt.NDArray[np.bool_] | None = None
    if drop_invalid:
        valid = np.isfinite(points).all(axis=1) & (points != 0.0).any(axis=1)
        if not valid.all():
            keep = valid
            points = points[valid]
    extras: dict[str, npt.NDArray[np.generic]] = {}
    for name in dtype.names or ():
        if name in _XYZ:
            continue
        column = records[name] if keep is None else records[name][keep]
        values = np.ascontiguousarray(column)
        if name in ("rgb", "rgba") and values.dtype == np.float32:
            values = values.view(np.uint32)
        extras[name] = values
    stamp = view.header.stamp
    return PointCloud(points, extras, stamp.sec * _NS_PER_S + stamp.nanosec, view.header.frame_id)


def _convert(value: Any, slot_type: str, default: Any, lookup: MessageClassLookup) -> Any:
    if slot_type in ("time", "duration"):
        cls = type(default)
        return cls(int(value.sec), int(value.nanosec))
    if slot_type in ("uint8[]", "char[]") or (slot_type.startswith(("uint8[", "char[")) and "]" in slot_type):
        return np.asarray(value, dtype=np.uint8).tobytes()
    if slot_type.endswith("]"):
        base = slot_type[: slot_type.index("[")]
        if "/" in base or base == "Header":
            element = lookup("std_msgs/Header" if base == "Header" else base)
            return [to_genpy(item, element, lookup) for item in value]
        return list(np.asarray(value).tolist())
    if hasattr(default, "__slots__") and hasattr(default, "_slot_types"):
        return to_genpy(value, type(default), lookup)
    if isinstance(default, bool):
        return bool(value)
    if isinstance(default, int):
        return int(value)
    if isinstance(default, float):
        return float(value)
    if isinstance(default, str):
        return str(value)
    return value


def to_genpy(value: Any, cls: Any, lookup: MessageClassLookup) -> Any:
    """Copy a ``rosbags`` message (or any object with the same field names) into genpy class ``cls``.

    Parameters
    ----------
    value
        Source message; ``time``/``duration`` fields carry ``sec``/``nanosec``.
    cls
        A genpy message class (with ``__slots__`` and ``_slot_types``).
    lookup
        Resolves the element type of message arrays, e.g. ``"sensor_msgs/PointField"``.

    Returns
    -------
    Any
        A new ``cls`` instance.
    """
    msg = cls()
    for slot, slot_type in zip(cls.__slots__, cls._slot_types, strict=True):
        setattr(msg, slot, _convert(getattr(value, slot), slot_type, getattr(msg, slot), lookup))
    return msg


_STORE = typestore_for(1)


def image_to_genpy(frame: ThermalFrame, cls: Any, lookup: MessageClassLookup) -> Any:
    """Encode a frame as genpy ``sensor_msgs/Image`` (little-endian, unpadded rows).

    Pixels already of the encoding's type are written once, into the ``bytearray`` that becomes
    ``data``; others are validated and converted by :func:`thermomap.io.ros_messages.encode_image`.

    Raises
    ------
    ValueError
        Encoding not one of mono8, mono16, 32FC1, bgr8, rgb8, or image shape/dtype not matching it.
    """
    image = np.asarray(frame.image)
    pixel = _PIXEL_DTYPES.get(frame.encoding)
    if pixel is None or image.ndim != 2 or image.dtype != pixel.newbyteorder("="):
        return to_genpy(encode_image(frame, _STORE), cls, lookup)
    header = ThermalFrame(image[:1, :1], frame.encoding, frame.stamp_ns, frame.frame_id)
    msg = to_genpy(encode_image(header, _STORE), cls, lookup)  # header, encoding, step of one pixel
    height, width = image.shape
    buffer = bytearray(image.nbytes)
    np.frombuffer(buffer, dtype=pixel).reshape(height, width)[...] = image
    msg.height, msg.width, msg.step, msg.data = height, width, width * pixel.itemsize, buffer
    return msg


def cloud_to_genpy(cloud: PointCloud, cls: Any, lookup: MessageClassLookup) -> Any:
    """Encode a cloud as genpy ``sensor_msgs/PointCloud2`` (float32 ``x y z``, extra fields, packed ``rgb``).

    The layout is :func:`thermomap.io.ros_messages.encode_pointcloud2`'s; points and fields are
    written once, into the ``bytearray`` that becomes ``data``. Fields of 64-bit integers (whose
    narrowing depends on their values) take the library's path.

    Raises
    ------
    ValueError
        A field PointCloud2 cannot hold (see ``encode_pointcloud2``).
    """
    fields = {name: np.asarray(values) for name, values in cloud.fields.items()}
    if any(v.dtype.kind in "iu" and v.dtype.itemsize > 4 for v in fields.values()):
        return to_genpy(encode_pointcloud2(cloud, _STORE), cls, lookup)
    empty = PointCloud(
        np.zeros((0, 3)), {k: v[:0] for k, v in fields.items()}, cloud.stamp_ns, cloud.frame_id
    )
    template = encode_pointcloud2(empty, _STORE)  # validates names and dtypes, gives the layout
    msg = to_genpy(template, cls, lookup)
    point_step, n_points = int(template.point_step), len(cloud)
    layout = pointcloud2_dtype(template.fields, point_step, False)
    buffer = bytearray(point_step * n_points)
    records = np.frombuffer(buffer, dtype=layout, count=n_points)
    for index, axis in enumerate(_XYZ):
        records[axis] = cloud.points[:, index]
    for name, values in fields.items():
        column = records[name]
        if name in ("rgb", "rgba") and values.dtype.kind in "iu":
            column = column.view(np.uint32)  # packed colour bits in a FLOAT32 field
        column[...] = values
    msg.width, msg.row_step, msg.data = n_points, point_step * n_points, buffer
    msg.is_dense = bool(np.isfinite(cloud.points).all())
    return msg
