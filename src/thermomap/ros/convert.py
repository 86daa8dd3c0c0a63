"""Conversions between rospy (genpy) messages and thermomap's types, without importing rospy.

rospy hands the nodes *genpy* messages, whose ``time`` fields are ``genpy.Time`` with ``secs`` and
``nsecs`` and whose ``uint8[]`` fields are ``bytes``. The decoders of
:mod:`thermomap.io.ros_messages` read any object with the ROS field names and ``sec``/``nanosec``
stamps, so decoding here only puts a view with those stamp names in front of the message
(no pixel or point is copied before numpy views the bytes). Encoding builds the ``rosbags`` message
with :mod:`thermomap.io.ros_messages` and copies it field by field into the genpy class
(:func:`to_genpy`): the payload is one ``bytes`` copy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from thermomap.io.ros_messages import (
    decode_image,
    decode_pointcloud2,
    encode_image,
    encode_pointcloud2,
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


def image_from_genpy(msg: Any, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT) -> ThermalFrame:
    """Decode a rospy ``sensor_msgs/Image`` (see :func:`thermomap.io.ros_messages.decode_image`).

    Raises
    ------
    InputError
        Unknown encoding or inconsistent layout.
    """
    return decode_image(_View(msg), kelvin_per_count)


def cloud_from_genpy(msg: Any, drop_invalid: bool = True) -> PointCloud:
    """Decode a rospy ``sensor_msgs/PointCloud2`` (see :func:`thermomap.io.ros_messages.decode_pointcloud2`).

    Raises
    ------
    InputError
        Inconsistent layout.
    """
    return decode_pointcloud2(_View(msg), drop_invalid)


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
    """Encode a frame as genpy ``sensor_msgs/Image`` (little-endian, unpadded rows)."""
    return to_genpy(encode_image(frame, _STORE), cls, lookup)


def cloud_to_genpy(cloud: PointCloud, cls: Any, lookup: MessageClassLookup) -> Any:
    """Encode a cloud as genpy ``sensor_msgs/PointCloud2`` (float32 ``x y z``, extra fields, packed ``rgb``)."""
    return to_genpy(encode_pointcloud2(cloud, _STORE), cls, lookup)
