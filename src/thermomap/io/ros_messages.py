"""Conversions between ROS messages and thermomap's data types; no file access.

Decoders accept any object with the ROS field names (the message classes ``rosbags``
deserialises, or hand-built ones): ``sensor_msgs/Image`` becomes a
:class:`~thermomap.types.ThermalFrame`, ``sensor_msgs/PointCloud2`` a
:class:`~thermomap.types.PointCloud`, ``geometry_msgs/TransformStamped`` a
:class:`TransformRecord`. Encoders build the message classes of a ``rosbags`` typestore;
:func:`typestore_for` returns one for ROS 1 (Noetic) or ROS 2 (Humble) that also knows
``tf2_msgs/msg/TFMessage``.

Decoding is vectorised: the message bytes are viewed through a numpy dtype built from the
message's own layout description (``step``, ``point_step``, ``row_step``, ``fields``,
``is_bigendian``), so row padding, point padding and big-endian data need no Python loop.
Inconsistent messages raise :class:`~thermomap.errors.InputError` with a one-line reason;
the caller adds the file.

Conventions chosen for encoding (and read back exactly by the decoders):

- images are written little-endian with ``step = width * bytes_per_pixel``;
- clouds are written with ``height = 1``, fields ``x y z`` then the extra fields in the
  cloud's order, laid out with C alignment (``numpy`` ``align=True``); each extra field keeps
  its dtype (``int64``/``uint64`` narrowed to 32 bits when the values fit, ``bool`` as
  ``uint8``);
- ``rgb``/``rgba`` (uint32 ``0x00RRGGBB``) is written as a ``FLOAT32`` field carrying the
  packed bits, the PCL/RViz/Foxglove convention; decoding reinterprets it as ``uint32``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from scipy.spatial.transform import Rotation

from thermomap.errors import InputError
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, PointCloud, ThermalFrame, physical_points

__all__ = [
    "IMAGE_ENCODINGS",
    "GridMsg",
    "ImageMsg",
    "PointCloud2Msg",
    "TransformRecord",
    "check_transform",
    "decode_image",
    "decode_pointcloud2",
    "decode_tf_message",
    "decode_transform",
    "encode_image",
    "encode_pointcloud2",
    "encode_tf_message",
    "encode_transform",
    "pointcloud2_dtype",
    "stamp_to_ns",
    "typestore_for",
]

logger = logging.getLogger(__name__)

_NS_PER_S = 1_000_000_000
_MAX_STAMP_NS = (2**31) * _NS_PER_S  # ROS 2 builtin_interfaces/Time.sec is int32
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


# --------------------------------------------------------------------------- message shapes


class TimeMsg(Protocol):
    @property
    def sec(self) -> int: ...
    @property
    def nanosec(self) -> int: ...


class HeaderMsg(Protocol):
    @property
    def stamp(self) -> TimeMsg: ...
    @property
    def frame_id(self) -> str: ...


class GridMsg(Protocol):
    """What ``sensor_msgs/Image`` and ``sensor_msgs/PointCloud2`` share: a header, a grid of rows, bytes."""

    @property
    def header(self) -> HeaderMsg: ...
    @property
    def height(self) -> int: ...
    @property
    def width(self) -> int: ...
    @property
    def is_bigendian(self) -> int | bool: ...
    @property
    def data(self) -> npt.NDArray[np.uint8] | bytes | bytearray | memoryview: ...


class ImageMsg(GridMsg, Protocol):
    """The fields of ``sensor_msgs/Image`` that decoding reads."""

    @property
    def encoding(self) -> str: ...
    @property
    def step(self) -> int: ...


class PointFieldMsg(Protocol):
    @property
    def name(self) -> str: ...
    @property
    def offset(self) -> int: ...
    @property
    def datatype(self) -> int: ...
    @property
    def count(self) -> int: ...


class PointCloud2Msg(GridMsg, Protocol):
    """The fields of ``sensor_msgs/PointCloud2`` that decoding reads."""

    @property
    def fields(self) -> Sequence[PointFieldMsg]: ...
    @property
    def point_step(self) -> int: ...
    @property
    def row_step(self) -> int: ...


def stamp_to_ns(stamp: TimeMsg) -> int:
    """Return a ``builtin_interfaces/Time`` (ROS 1 ``time`` too) as integer nanoseconds."""
    return int(stamp.sec) * _NS_PER_S + int(stamp.nanosec)


def _byte_view(data: npt.NDArray[np.uint8] | bytes | bytearray | memoryview) -> npt.NDArray[np.uint8]:
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
    return np.frombuffer(data, dtype=np.uint8)


def typestore_for(ros_version: Literal[1, 2]) -> Typestore:
    """Return a fresh typestore for writing: ROS 1 Noetic or ROS 2 Humble.

    The Noetic store of ``rosbags`` lacks ``tf2_msgs/msg/TFMessage``; it is registered here
    (its ROS 1 md5sum is the standard ``94810edda583a504dfda3829e70d7eec``).
    """
    if ros_version == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
        return store
    if ros_version == 2:
        return get_typestore(Stores.ROS2_HUMBLE)
    raise ValueError(f"ros_version must be 1 or 2, got {ros_version!r}")


def _new(typestore: Typestore, msgtype: str, **values: Any) -> Any:
    if msgtype not in typestore.types:
        raise ValueError(
            f"typestore has no message type {msgtype!r}; use typestore_for(1) or typestore_for(2)"
        )
    cls: Any = typestore.types[msgtype]
    return cls(**values)


def _header(typestore: Typestore, stamp_ns: int, frame_id: str) -> Any:
    stamp_ns = int(stamp_ns)
    if not 0 <= stamp_ns < _MAX_STAMP_NS:
        raise ValueError(f"stamp_ns must be in [0, 2**31 s) as integer nanoseconds, got {stamp_ns}")
    sec, nanosec = divmod(stamp_ns, _NS_PER_S)
    stamp = _new(typestore, "builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    header_fields = {name for name, _ in typestore.fielddefs["std_msgs/msg/Header"][1]}
    if "seq" in header_fields:  # ROS 1
        return _new(typestore, "std_msgs/msg/Header", seq=0, stamp=stamp, frame_id=frame_id)
    return _new(typestore, "std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


# --------------------------------------------------------------------------- images


class _ImageLayout(NamedTuple):
    encoding: str  # the ThermalFrame encoding
    dtype: str  # numpy code of one channel, without byte order
    channels: int  # channels kept
    stored_channels: int  # channels in the message (alpha is dropped)


_IMAGE_LAYOUTS: dict[str, _ImageLayout] = {
    "mono8": _ImageLayout("mono8", "u1", 1, 1),
    "8UC1": _ImageLayout("mono8", "u1", 1, 1),
    "mono16": _ImageLayout("mono16", "u2", 1, 1),
    "16UC1": _ImageLayout("mono16", "u2", 1, 1),
    "32FC1": _ImageLayout("32FC1", "f4", 1, 1),
    "bgr8": _ImageLayout("bgr8", "u1", 3, 3),
    "rgb8": _ImageLayout("rgb8", "u1", 3, 3),
    "bgra8": _ImageLayout("bgr8", "u1", 3, 4),
    "rgba8": _ImageLayout("rgb8", "u1", 3, 4),
}
IMAGE_ENCODINGS: frozenset[str] = frozenset(_IMAGE_LAYOUTS)
"""ROS image encodings :func:`decode_image` reads (16UC1 as mono16, 8UC1 as mono8, alpha dropped)."""


def decode_image(msg: ImageMsg, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT) -> ThermalFrame:
    """Decode a ``sensor_msgs/Image`` into a :class:`ThermalFrame`.

    Parameters
    ----------
    msg
        The message; ``data`` is ``step * height`` bytes, each row holding ``width`` pixels
        followed by padding.
    kelvin_per_count
        Scale of ``mono16`` counts in kelvin per count (stored on the frame).

    Returns
    -------
    ThermalFrame
        ``image`` is (H, W) ``uint8``/``uint16``/``float32`` for mono encodings and
        (H, W, 3) ``uint8`` for colour, native byte order, C-contiguous, owning its data.
        ``encoding`` is one of mono8, mono16, 32FC1, bgr8, rgb8; ``stamp_ns`` the header stamp.

    Raises
    ------
    InputError
        An empty image, unknown encoding, ``step`` shorter than a row of pixels, or too little data.
    ValueError
        ``kelvin_per_count`` not a positive finite number.
    """
    if not (np.isfinite(kelvin_per_count) and kelvin_per_count > 0):
        raise ValueError(f"kelvin_per_count must be positive and finite, got {kelvin_per_count!r}")
    encoding = str(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise InputError(f"image is {width}x{height} pixels (an empty image)")
    layout = _IMAGE_LAYOUTS.get(encoding)
    if layout is None:
        raise InputError(
            f"image encoding {encoding!r} is not supported (supported: {', '.join(sorted(IMAGE_ENCODINGS))})"
        )
    channel = np.dtype(layout.dtype)
    row_bytes = width * channel.itemsize * layout.stored_channels
    what = f"image {width}x{height} {encoding}"
    if step < row_bytes:
        raise InputError(f"{what} needs step >= {row_bytes}, got {step}")
    raw = _byte_view(msg.data)
    if raw.size < step * height:
        raise InputError(f"{what} with step {step} needs {step * height} bytes of data, got {raw.size}")
    rows = raw[: step * height].reshape(height, step)[:, :row_bytes]
    order: Literal["<", ">"] = ">" if msg.is_bigendian and channel.itemsize > 1 else "<"
    pixels = np.ascontiguousarray(rows).view(channel.newbyteorder(order))
    pixels = pixels.reshape(height, width, layout.stored_channels)[:, :, : layout.channels]
    if layout.channels == 1:
        pixels = pixels[:, :, 0]
    image = np.array(pixels, dtype=channel, order="C")  # native order, owned, writable
    return ThermalFrame(
        image,
        layout.encoding,
        stamp_ns=stamp_to_ns(msg.header.stamp),
        frame_id=str(msg.header.frame_id),
        kelvin_per_count=float(kelvin_per_count),
    )


def _check_frame_image(frame: ThermalFrame) -> tuple[npt.NDArray[np.generic], _ImageLayout]:
    layout = _IMAGE_LAYOUTS.get(frame.encoding)
    if layout is None or layout.encoding != frame.encoding:
        raise ValueError(
            f"frame encoding must be one of mono8, mono16, 32FC1, bgr8, rgb8, got {frame.encoding!r}"
        )
    image = np.asarray(frame.image)
    expected_ndim = 2 if layout.channels == 1 else 3
    if image.ndim != expected_ndim or (expected_ndim == 3 and image.shape[2] != 3):
        want = "(H, W)" if expected_ndim == 2 else "(H, W, 3)"
        raise ValueError(f"{frame.encoding} image must have shape {want}, got {image.shape}")
    channel = np.dtype(layout.dtype)
    if channel.kind == "f":
        if image.dtype.kind not in "fiu":
            raise ValueError(f"{frame.encoding} image must be float, got dtype {image.dtype}")
    elif image.dtype != channel:
        info = np.iinfo(channel)
        if image.dtype.kind not in "iu" or (
            image.size and (image.min() < info.min or image.max() > info.max)
        ):
            raise ValueError(
                f"{frame.encoding} image must be {channel} or integers within its range, got {image.dtype}"
            )
    return image, layout


def encode_image(frame: ThermalFrame, typestore: Typestore) -> Any:
    """Build a ``sensor_msgs/msg/Image`` of ``typestore`` from a frame.

    The data are little-endian, unpadded (``step = width * bytes_per_pixel``); the header
    carries ``frame.stamp_ns`` and ``frame.frame_id``.

    Raises
    ------
    ValueError
        Encoding not one of mono8, mono16, 32FC1, bgr8, rgb8, or image shape/dtype not matching it.
    """
    image, layout = _check_frame_image(frame)
    channel = np.dtype(layout.dtype).newbyteorder("<")
    pixels = np.ascontiguousarray(image, dtype=channel)
    height, width = int(pixels.shape[0]), int(pixels.shape[1])
    return _new(
        typestore,
        "sensor_msgs/msg/Image",
        header=_header(typestore, frame.stamp_ns, frame.frame_id),
        height=height,
        width=width,
        encoding=frame.encoding,
        is_bigendian=0,
        step=width * channel.itemsize * layout.channels,
        data=np.frombuffer(pixels.tobytes(), dtype=np.uint8),
    )


# --------------------------------------------------------------------------- point clouds

_POINTFIELD_CODES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_POINTFIELD_DATATYPES: dict[str, int] = {code: datatype for datatype, code in _POINTFIELD_CODES.items()}
_XYZ = ("x", "y", "z")
_PACKED_COLOUR = frozenset({"rgb", "rgba"})
_PADDING_NAMES = frozenset({"", "_"})


def pointcloud2_dtype(
    fields: Iterable[PointFieldMsg], point_step: int, is_bigendian: bool
) -> np.dtype[np.void]:
    """Return the structured dtype of one point of a ``PointCloud2``.

    Parameters
    ----------
    fields
        ``sensor_msgs/PointField`` entries (name, offset in bytes, datatype 1..8 =
        INT8..FLOAT64, count); a count of 0 is read as 1, fields named ``""`` or ``"_"``
        (padding) are skipped.
    point_step
        Bytes per point (``itemsize`` of the result, padding included).
    is_bigendian
        Byte order of multi-byte fields.

    Raises
    ------
    InputError
        Unknown datatype, duplicate name, or a field extending beyond ``point_step``.
    """
    order = ">" if is_bigendian else "<"
    names: list[str] = []
    formats: list[np.dtype[Any]] = []
    offsets: list[int] = []
    for field in fields:
        name, offset, datatype = str(field.name), int(field.offset), int(field.datatype)
        if name in _PADDING_NAMES:
            continue
        code = _POINTFIELD_CODES.get(datatype)
        if code is None:
            raise InputError(f"cloud field {name!r} has unknown datatype {datatype} (expected 1..8)")
        if name in names:
            raise InputError(f"cloud field {name!r} appears twice")
        count = max(int(field.count), 1)
        base = np.dtype(order + code)
        size = base.itemsize * count
        if offset < 0 or offset + size > point_step:
            raise InputError(
                f"cloud field {name!r} (offset {offset}, {size} bytes) extends beyond point_step {point_step}"
            )
        names.append(name)
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": max(point_step, 0)})


def decode_pointcloud2(msg: PointCloud2Msg, drop_invalid: bool = True) -> PointCloud:
    """Decode a ``sensor_msgs/PointCloud2`` into a :class:`PointCloud`.

    Parameters
    ----------
    msg
        The message. Organised clouds (``height > 1``) are flattened row-major; rows are
        ``row_step`` bytes apart, points ``point_step`` bytes apart.
    drop_invalid
        Drop points whose coordinates are not all finite or are exactly (0, 0, 0)
        (zero range: no return).

    Returns
    -------
    PointCloud
        ``points`` (N, 3) float64 metres from ``x y z``; every other field in ``fields``
        with its own dtype in native byte order ((N,) or (N, count)); float-packed ``rgb``
        and ``rgba`` reinterpreted as ``uint32``. ``stamp_ns`` and ``frame_id`` from the header.

    Raises
    ------
    InputError
        No ``x``/``y``/``z`` field, malformed fields, ``row_step`` shorter than a row, or too
        little data.
    """
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    dtype = pointcloud2_dtype(msg.fields, point_step, bool(msg.is_bigendian))
    names = tuple(dtype.names or ())
    missing = [axis for axis in _XYZ if axis not in names]
    if missing:
        raise InputError(f"cloud has no {'/'.join(missing)} field (fields: {', '.join(names) or 'none'})")
    if any(dtype.fields is not None and dtype.fields[axis][0].shape != () for axis in _XYZ):
        raise InputError("cloud fields x, y, z must have count 1")
    what = f"cloud {width}x{height} with point_step {point_step}"
    if height > 1 and row_step < width * point_step:
        raise InputError(f"{what} needs row_step >= {width * point_step}, got {row_step}")
    row_stride = row_step if height > 1 else width * point_step
    n_points = height * width
    needed = 0 if n_points == 0 else (height - 1) * row_stride + width * point_step
    raw = _byte_view(msg.data)
    if raw.size < needed:
        raise InputError(f"{what} and row_step {row_step} needs {needed} bytes of data, got {raw.size}")
    if n_points == 0:
        records = np.zeros(0, dtype=dtype)
    else:
        records = np.ndarray(
            (height, width), dtype=dtype, buffer=raw, offset=0, strides=(row_stride, point_step)
        ).reshape(n_points)
    with np.errstate(invalid="ignore", over="ignore"):  # corrupt numbers become NaN/inf: dropped or refused
        points = physical_points(np.stack([records[axis].astype(np.float64) for axis in _XYZ], axis=1))
    extras: dict[str, npt.NDArray[np.generic]] = {}
    for name in names:
        if name in _XYZ:
            continue
        column = records[name]
        values = column.astype(column.dtype.newbyteorder("="))
        if name in _PACKED_COLOUR and values.dtype == np.float32:
            values = values.view(np.uint32)
        extras[name] = values
    cloud = PointCloud(points, extras, stamp_to_ns(msg.header.stamp), str(msg.header.frame_id))
    if not drop_invalid:
        return cloud
    valid = np.isfinite(points).all(axis=1) & (points != 0.0).any(axis=1)
    if valid.all():
        return cloud
    logger.debug("dropped %d of %d invalid points (NaN/inf or zero range)", n_points - valid.sum(), n_points)
    return cloud.select(valid)


def _storage_dtype(name: str, values: npt.NDArray[Any]) -> np.dtype[Any]:
    """Little-endian dtype a field is written with (narrowing 64-bit integers when they fit)."""
    kind, size = values.dtype.kind, values.dtype.itemsize
    if name in _PACKED_COLOUR:
        if kind == "f" and size == 4:
            return np.dtype("<f4")  # already packed as float bits
        if kind in "iu" and (values.size == 0 or (values.min() >= 0 and values.max() <= 0xFFFFFFFF)):
            return np.dtype("<u4")
        raise ValueError(f"field {name!r} must hold packed uint32 colours, got dtype {values.dtype}")
    if kind == "b":
        return np.dtype("<u1")
    if kind == "f":
        return np.dtype("<f8" if size == 8 else "<f4")
    if kind in "iu":
        if size <= 4:
            return np.dtype(f"<{kind}{size}")
        narrow = np.dtype(f"<{kind}4")
        info = np.iinfo(narrow)
        if values.size == 0 or (values.min() >= info.min and values.max() <= info.max):
            return narrow
        raise ValueError(f"field {name!r} values do not fit the 32-bit integers PointCloud2 can hold")
    raise ValueError(f"field {name!r} has dtype {values.dtype}, which PointCloud2 cannot hold")


def encode_pointcloud2(
    cloud: PointCloud,
    typestore: Typestore,
    xyz_dtype: Literal["float32", "float64"] = "float32",
) -> Any:
    """Build a ``sensor_msgs/msg/PointCloud2`` of ``typestore`` from a cloud.

    Parameters
    ----------
    cloud
        The points (N, 3) metres and extra (N,) or (N, count) fields.
    typestore
        A typestore (see :func:`typestore_for`).
    xyz_dtype
        Type of ``x y z``: ``float32`` (the velodyne_pointcloud layout) or ``float64``
        (for coordinates far from the origin, e.g. a map frame).

    Returns
    -------
    Any
        An unorganised (``height = 1``) little-endian cloud; ``is_dense`` true when every
        coordinate is finite. See the module docstring for the field layout.

    Raises
    ------
    ValueError
        A field named x/y/z, a field of more than two dimensions, or a dtype PointCloud2
        cannot hold.
    """
    if xyz_dtype not in ("float32", "float64"):
        raise ValueError(f"xyz_dtype must be 'float32' or 'float64', got {xyz_dtype!r}")
    points = cloud.points
    n_points = len(cloud)
    columns: list[tuple[str, npt.NDArray[Any], np.dtype[Any]]] = []
    for name, raw_values in cloud.fields.items():
        values = np.asarray(raw_values)
        if name in _XYZ or name in _PADDING_NAMES:
            raise ValueError(f"extra field name {name!r} is reserved")
        if values.ndim not in (1, 2):
            raise ValueError(f"field {name!r} must have shape (N,) or (N, count), got {values.shape}")
        columns.append((name, values, _storage_dtype(name, values)))
    coordinate = np.dtype(xyz_dtype).newbyteorder("<")
    layout = np.dtype(
        [(axis, coordinate) for axis in _XYZ]
        + [
            (name, (dt, values.shape[1:])) if values.ndim == 2 else (name, dt) for name, values, dt in columns
        ],
        align=True,
    )
    records = np.zeros(n_points, dtype=layout)
    for index, axis in enumerate(_XYZ):
        records[axis] = points[:, index]
    for name, values, dt in columns:
        if name in _PACKED_COLOUR and dt == np.dtype("<u4"):
            records[name] = values.astype("<u4")
        else:
            records[name] = values
    assert layout.fields is not None
    point_fields = []
    for name in layout.names or ():
        field_dtype, offset = layout.fields[name][:2]
        base = field_dtype.base
        code = f"{base.kind}{base.itemsize}"
        datatype = 7 if name in _PACKED_COLOUR else _POINTFIELD_DATATYPES[code]
        count = int(np.prod(field_dtype.shape)) if field_dtype.shape else 1
        point_fields.append(
            _new(
                typestore,
                "sensor_msgs/msg/PointField",
                name=name,
                offset=int(offset),
                datatype=datatype,
                count=count,
            )
        )
    return _new(
        typestore,
        "sensor_msgs/msg/PointCloud2",
        header=_header(typestore, cloud.stamp_ns, cloud.frame_id),
        height=1,
        width=n_points,
        fields=point_fields,
        is_bigendian=False,
        point_step=layout.itemsize,
        row_step=layout.itemsize * n_points,
        data=np.frombuffer(records.tobytes(), dtype=np.uint8),
        is_dense=bool(np.isfinite(points).all()),
    )


# --------------------------------------------------------------------------- transforms


def check_transform(T: npt.ArrayLike, atol: float = 1e-6) -> npt.NDArray[np.float64]:
    """Validate a rigid transform and return it as a (4, 4) float64 array.

    Raises
    ------
    ValueError
        Shape not (4, 4), non-finite entries, bottom row not (0, 0, 0, 1), or rotation block
        not orthonormal with determinant +1 (within ``atol``).
    """
    matrix = np.array(T, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise ValueError(f"transform must have shape (4, 4), got {matrix.shape}")
    if not np.isfinite(matrix).all():
        raise ValueError("transform has non-finite entries")
    if not np.allclose(matrix[3], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=atol):
        raise ValueError(f"transform bottom row must be (0, 0, 0, 1), got {matrix[3].tolist()}")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), rtol=0.0, atol=atol) or np.linalg.det(rotation) < 0:
        raise ValueError("transform rotation block is not a proper rotation (orthonormal, det +1)")
    return matrix


@dataclass(frozen=True)
class TransformRecord:
    """One ``geometry_msgs/TransformStamped``.

    Attributes
    ----------
    stamp_ns
        Header stamp in integer nanoseconds.
    parent
        ``header.frame_id``.
    child
        ``child_frame_id``.
    T
        (4, 4) float64 ``T_parent_child``: maps points in the child frame into the parent
        frame, ``p_parent = R @ p_child + t`` (the pose of the child in the parent, as in tf2).
    static
        True when it came from (or goes to) ``/tf_static``.
    """

    stamp_ns: int
    parent: str
    child: str
    T: npt.NDArray[np.float64]
    static: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "T", check_transform(self.T))


def encode_transform(stamp_ns: int, parent: str, child: str, T: npt.ArrayLike, typestore: Typestore) -> Any:
    """Build a ``geometry_msgs/msg/TransformStamped`` carrying ``T_parent_child`` (4, 4).

    The rotation is written as a unit quaternion (x, y, z, w) via
    :class:`scipy.spatial.transform.Rotation`.
    """
    matrix = check_transform(T)
    quat_xyzw = Rotation.from_matrix(matrix[:3, :3]).as_quat()
    x, y, z = (float(v) for v in matrix[:3, 3])
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return _new(
        typestore,
        "geometry_msgs/msg/TransformStamped",
        header=_header(typestore, stamp_ns, parent),
        child_frame_id=child,
        transform=_new(
            typestore,
            "geometry_msgs/msg/Transform",
            translation=_new(typestore, "geometry_msgs/msg/Vector3", x=x, y=y, z=z),
            rotation=_new(typestore, "geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
        ),
    )


def decode_transform(msg: Any, static: bool = False) -> TransformRecord:
    """Decode a ``geometry_msgs/TransformStamped`` into a :class:`TransformRecord`.

    The quaternion is normalised; a zero or non-finite quaternion or translation raises
    :class:`InputError`.
    """
    translation, rotation = msg.transform.translation, msg.transform.rotation
    quat_xyzw = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    t = np.array([translation.x, translation.y, translation.z], dtype=np.float64)
    norm = float(np.linalg.norm(quat_xyzw))
    if not (np.isfinite(norm) and norm > 0.0 and np.isfinite(t).all()):
        frames = f"{msg.header.frame_id!r} -> {msg.child_frame_id!r}"
        raise InputError(f"transform {frames} has an invalid rotation or translation")
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat(quat_xyzw / norm).as_matrix()
    matrix[:3, 3] = t
    return TransformRecord(
        stamp_to_ns(msg.header.stamp), str(msg.header.frame_id), str(msg.child_frame_id), matrix, static
    )


def encode_tf_message(records: Iterable[TransformRecord], typestore: Typestore) -> Any:
    """Build a ``tf2_msgs/msg/TFMessage`` holding several transforms, each with its own stamp."""
    transforms = [encode_transform(r.stamp_ns, r.parent, r.child, r.T, typestore) for r in records]
    return _new(typestore, TF_MESSAGE, transforms=transforms)


def decode_tf_message(msg: Any, static: bool = False) -> list[TransformRecord]:
    """Decode a ``tf2_msgs/TFMessage`` (or ROS 1 ``tf/tfMessage``) into its transforms."""
    return [decode_transform(transform, static) for transform in msg.transforms]
