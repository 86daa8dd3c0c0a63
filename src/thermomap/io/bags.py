"""Reading and writing ROS bags: ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3, mcap).

:class:`BagReader` wraps ``rosbags``' ``AnyReader`` and yields thermomap's data types;
:class:`BagWriter` wraps the ``rosbags`` writers and writes atomically. Every problem with
the file becomes an :class:`~thermomap.errors.InputError` naming the bag (and, for a message
that fails to decode, its topic and index within the topic).

Two times exist per message: the header stamp (acquisition time, ``stamp_ns`` everywhere in
thermomap) and the bag's receive (log) time. :meth:`BagReader.messages` yields both and
orders messages by receive time, which is how bags store them; the header stamps of
different topics need not be in order, so a synchroniser must buffer.

Example
-------
>>> with BagReader("calib.bag") as bag:  # doctest: +SKIP
...     frames = list(bag.images(DEFAULT_IMAGE_TOPIC))
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import shutil
import struct
import tempfile
import zlib
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, NamedTuple

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import ReaderError as Rosbag1ReaderError
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import ReaderError as Rosbag2ReaderError
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from thermomap.errors import InputError
from thermomap.io.atomic import remove_stale_temporaries, temporary_prefix
from thermomap.io.ros_messages import (
    TF_MESSAGE,
    TransformRecord,
    decode_image,
    decode_pointcloud2,
    decode_tf_message,
    encode_image,
    encode_pointcloud2,
    encode_tf_message,
    stamp_to_ns,
    typestore_for,
)
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC
from thermomap.types import DEFAULT_KELVIN_PER_COUNT, PointCloud, ThermalFrame

__all__ = ["BagMessage", "BagReader", "BagWriter", "Storage", "TransformRecord", "is_bag"]

logger = logging.getLogger(__name__)

IMAGE_MSGTYPE = "sensor_msgs/msg/Image"
CLOUD_MSGTYPE = "sensor_msgs/msg/PointCloud2"
TF_MSGTYPES = frozenset({TF_MESSAGE, "tf/msg/tfMessage"})
ROS1_MAGIC = b"#ROSBAG V2.0\n"

Storage = Literal["ros1", "sqlite3", "mcap"]
_STORAGES: tuple[Storage, ...] = ("ros1", "sqlite3", "mcap")

# What rosbags and the libraries below it raise on a file that is not a bag, truncated or corrupt.
_CORRUPT_ERRORS: tuple[type[Exception], ...] = (
    AnyReaderError,
    Rosbag1ReaderError,
    Rosbag2ReaderError,
    SerdeError,
    TypesysError,
    OSError,
    EOFError,
    struct.error,
    zlib.error,
    UnicodeDecodeError,
    KeyError,
    IndexError,
    ValueError,
    AssertionError,
)

_LATCHED_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    avoid_ros_namespace_conventions=False,
)


def _one_line(err: BaseException) -> str:
    text = err.reason if isinstance(err, InputError) else (str(err) or type(err).__name__)
    return " ".join(text.split())


class BagMessage(NamedTuple):
    """One message of :meth:`BagReader.messages`.

    Attributes
    ----------
    topic
        The topic it was recorded on.
    stamp_ns
        Header stamp (acquisition time) in integer nanoseconds; for a TF message the stamp of
        its first transform; the receive time for messages without a header.
    message
        :class:`ThermalFrame` (Image), :class:`PointCloud` (PointCloud2),
        ``list[TransformRecord]`` (TFMessage), or the deserialised ``rosbags`` message.
    receive_ns
        Time the recorder logged it, integer nanoseconds.
    """

    topic: str
    stamp_ns: int
    message: object
    receive_ns: int


def is_bag(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` names a bag: a ``.bag`` file (ROS 1) or a folder with a ``metadata.yaml`` (ROS 2)."""
    p = Path(path)
    return p.suffix == ".bag" or (p.is_dir() and (p / "metadata.yaml").is_file())


def _resolve_bag_path(path: Path) -> Path:
    """Return what ``AnyReader`` opens: a ``.bag`` file or a ROS 2 bag folder."""
    if not path.exists():
        raise InputError("no such file or folder", path)
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise InputError("folder is not a ROS 2 bag (no metadata.yaml)", path)
        return path
    if path.suffix == ".bag":
        return path
    if path.suffix in (".mcap", ".db3", ".yaml"):
        if (path.parent / "metadata.yaml").is_file():
            return path.parent
        raise InputError(
            f"{path.suffix} file has no metadata.yaml beside it; give its ROS 2 bag folder", path
        )
    with path.open("rb") as stream:
        head = stream.read(len(ROS1_MAGIC))
    if head == ROS1_MAGIC:
        raise InputError("ROS 1 bag without the .bag extension; rename it to *.bag", path)
    raise InputError("not a bag: expected a .bag file or a ROS 2 bag folder", path)


class BagReader:
    """Read images, clouds and transforms from a ROS 1 or ROS 2 bag.

    Parameters
    ----------
    path
        A ``.bag`` file, a ROS 2 bag folder, or a ``.mcap``/``.db3`` file inside one (its
        folder is opened).

    Raises
    ------
    InputError
        The path does not exist or is not a bag (raised here); the bag is truncated or corrupt
        (raised on opening or while reading).

    Notes
    -----
    A context manager: open it with ``with BagReader(path) as bag:``.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = _resolve_bag_path(Path(path))
        self._reader: AnyReader | None = None

    # ------------------------------------------------------------------ lifetime
    def open(self) -> None:
        """Open the bag (read its index and message definitions)."""
        if self._reader is not None:
            raise RuntimeError(f"{self.path} is already open")
        try:
            reader = AnyReader([self.path], default_typestore=typestore_for(2))
            reader.open()
        except _CORRUPT_ERRORS as err:
            reason = f"not a readable bag (truncated or corrupt?): {_one_line(err)}"
            if self.path.suffix == ".bag" and "index" in reason.lower():
                reason += "; a ROS 1 bag cut short while recording needs 'rosbag reindex'"
            raise InputError(reason, self.path) from err
        self._reader = reader

    def close(self) -> None:
        """Close the bag; closing twice is harmless."""
        reader, self._reader = self._reader, None
        if reader is not None:
            with contextlib.suppress(*_CORRUPT_ERRORS):
                reader.close()

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _open_reader(self) -> AnyReader:
        if self._reader is None:
            raise RuntimeError(f"{self.path} is not open; use 'with BagReader(path) as bag:'")
        return self._reader

    # ------------------------------------------------------------------ catalogue
    def topics(self) -> dict[str, str]:
        """Return ``{topic: msgtype}`` (e.g. ``sensor_msgs/msg/Image``), sorted by topic."""
        infos = self._open_reader().topics
        return {
            name: info.msgtype or "|".join(sorted({c.msgtype for c in info.connections}))
            for name, info in sorted(infos.items())
        }

    def message_count(self, topic: str) -> int:
        """Return the number of messages recorded on ``topic``."""
        self._check_topic(topic)
        return int(self._open_reader().topics[topic].msgcount)

    @property
    def start_ns(self) -> int:
        """Receive time of the first message, integer nanoseconds."""
        return int(self._open_reader().start_time)

    @property
    def end_ns(self) -> int:
        """Receive time just after the last message, integer nanoseconds."""
        return int(self._open_reader().end_time)

    def _check_topic(self, topic: str, msgtypes: frozenset[str] | None = None) -> str:
        topics = self.topics()
        if topic not in topics:
            listing = ", ".join(f"{name} ({msgtype})" for name, msgtype in topics.items()) or "none"
            raise InputError(f"topic {topic} is not in the bag; topics: {listing}", self.path)
        if msgtypes is not None and topics[topic] not in msgtypes:
            wanted = " or ".join(sorted(msgtypes))
            raise InputError(f"topic {topic} has type {topics[topic]}, expected {wanted}", self.path)
        return topics[topic]

    # ------------------------------------------------------------------ streams
    def _raw(self, topics: Iterable[str]) -> Iterator[tuple[str, str, int, int, object]]:
        """Yield (topic, msgtype, index within topic, receive_ns, deserialised msg) in receive order."""
        reader = self._open_reader()
        wanted = set(topics)
        connections = [c for c in reader.connections if c.topic in wanted]
        if not connections:  # AnyReader reads everything when given no connection
            return
        counters = dict.fromkeys(wanted, 0)
        stream = reader.messages(connections=connections)
        while True:
            try:
                item = next(stream, None)
            except _CORRUPT_ERRORS as err:
                done = sum(counters.values())
                raise InputError(
                    f"bag is truncated or corrupt after {done} messages: {_one_line(err)}", self.path
                ) from err
            if item is None:
                return
            connection, receive_ns, rawdata = item
            index = counters[connection.topic]
            counters[connection.topic] = index + 1
            try:
                msg = reader.deserialize(rawdata, connection.msgtype)
            except _CORRUPT_ERRORS as err:
                raise self._decode_error(connection.topic, connection.msgtype, index, err) from err
            yield connection.topic, connection.msgtype, index, int(receive_ns), msg

    def _decode_error(self, topic: str, msgtype: str, index: int, err: BaseException) -> InputError:
        reason = f"topic {topic} message {index} ({msgtype}) does not decode: {_one_line(err)}"
        return InputError(reason, self.path)

    def _decode(
        self, topic: str, msgtype: str, index: int, msg: Any, kelvin_per_count: float, drop_invalid: bool
    ) -> tuple[object, int | None]:
        """Return (decoded message, header stamp or None)."""
        try:
            if msgtype == IMAGE_MSGTYPE:
                frame = decode_image(msg, kelvin_per_count)
                return frame, frame.stamp_ns
            if msgtype == CLOUD_MSGTYPE:
                cloud = decode_pointcloud2(msg, drop_invalid)
                return cloud, cloud.stamp_ns
            if msgtype in TF_MSGTYPES:
                records = decode_tf_message(msg, static=topic.endswith("tf_static"))
                return records, records[0].stamp_ns if records else None
            header = getattr(msg, "header", None)
            stamp = getattr(header, "stamp", None)
            return msg, None if stamp is None else stamp_to_ns(stamp)
        except (InputError, AttributeError, TypeError) as err:
            raise self._decode_error(topic, msgtype, index, err) from err

    def images(
        self, topic: str = DEFAULT_IMAGE_TOPIC, kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT
    ) -> Iterator[ThermalFrame]:
        """Yield the ``sensor_msgs/Image`` messages of ``topic`` as frames, in receive order.

        Raises
        ------
        InputError
            Topic absent (the message lists the topics present), not an Image topic, or a
            message that does not decode.
        """
        self._check_topic(topic, frozenset({IMAGE_MSGTYPE}))
        if not (math.isfinite(kelvin_per_count) and kelvin_per_count > 0):
            raise ValueError(f"kelvin_per_count must be positive and finite, got {kelvin_per_count!r}")
        return (
            item.message
            for item in self._decoded([topic], kelvin_per_count, True)
            if isinstance(item.message, ThermalFrame)
        )

    def clouds(self, topic: str = DEFAULT_CLOUD_TOPIC, drop_invalid: bool = True) -> Iterator[PointCloud]:
        """Yield the ``sensor_msgs/PointCloud2`` messages of ``topic`` as clouds, in receive order.

        ``drop_invalid`` drops NaN/inf and zero-range points. Errors as for :meth:`images`.
        """
        self._check_topic(topic, frozenset({CLOUD_MSGTYPE}))
        return (
            item.message
            for item in self._decoded([topic], DEFAULT_KELVIN_PER_COUNT, drop_invalid)
            if isinstance(item.message, PointCloud)
        )

    def transforms(self, topics: Sequence[str] = ("/tf", "/tf_static")) -> Iterator[TransformRecord]:
        """Yield every transform on the TF ``topics`` present, in receive order.

        Topics of ``topics`` that the bag lacks are skipped (a bag often has no
        ``/tf_static``); ``static`` is true for topics ending in ``tf_static``.

        Raises
        ------
        InputError
            None of ``topics`` is in the bag, one is not a TF topic, or a message does not decode.
        """
        present = [topic for topic in topics if topic in self.topics()]
        if not present:
            listing = ", ".join(self.topics()) or "none"
            raise InputError(f"no TF topic ({', '.join(topics)}) in the bag; topics: {listing}", self.path)
        for topic in present:
            self._check_topic(topic, TF_MSGTYPES)
        return (
            record
            for item in self._decoded(present, DEFAULT_KELVIN_PER_COUNT, True)
            if isinstance(item.message, list)
            for record in item.message
        )

    def messages(
        self,
        topics: Sequence[str] | None = None,
        kelvin_per_count: float = DEFAULT_KELVIN_PER_COUNT,
        drop_invalid: bool = True,
    ) -> Iterator[BagMessage]:
        """Yield the messages of several topics (all when ``None``) merged in receive order.

        Images, clouds and TF messages are decoded (see :class:`BagMessage`); other types are
        yielded as ``rosbags`` deserialised them.
        """
        names = list(self.topics()) if topics is None else list(topics)
        for topic in names:
            self._check_topic(topic)
        return self._decoded(names, kelvin_per_count, drop_invalid)

    def _decoded(
        self, topics: Sequence[str], kelvin_per_count: float, drop_invalid: bool
    ) -> Iterator[BagMessage]:
        for name, msgtype, index, receive_ns, msg in self._raw(topics):
            decoded, stamp_ns = self._decode(name, msgtype, index, msg, kelvin_per_count, drop_invalid)
            yield BagMessage(name, receive_ns if stamp_ns is None else stamp_ns, decoded, receive_ns)


class BagWriter:
    """Write images, clouds and transforms to a new bag, atomically.

    Parameters
    ----------
    path
        Target: a ``.bag`` file (ROS 1) or a ROS 2 bag folder.
    storage
        ``ros1``, ``sqlite3`` or ``mcap``; ``None`` picks ``ros1`` for a ``.bag`` path and
        ``mcap`` otherwise.
    overwrite
        Replace an existing target on success; otherwise an existing target raises
        :class:`FileExistsError`.
    ros2_version
        rosbag2 metadata version (8 or 9) for ROS 2 storages.

    Notes
    -----
    The bag is written inside a temporary folder beside the target and renamed onto it when
    the writer closes without error; on an exception nothing is left at the target (and an
    overwritten target is untouched). Messages are serialised with the typestore of
    :func:`~thermomap.io.ros_messages.typestore_for` (Noetic for ROS 1, Humble for ROS 2).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        storage: Storage | None = None,
        *,
        overwrite: bool = False,
        ros2_version: Literal[8, 9] = 9,
    ) -> None:
        self.path = Path(path)
        is_bag_file = self.path.suffix == ".bag"
        chosen: Storage = storage if storage is not None else ("ros1" if is_bag_file else "mcap")
        if chosen not in _STORAGES:
            raise ValueError(f"storage must be one of {', '.join(_STORAGES)}, got {chosen!r}")
        if (chosen == "ros1") != is_bag_file:
            raise ValueError(
                f"a ROS 1 bag path must end in .bag and a ROS 2 bag folder must not; got {self.path.name!r} "
                f"for storage {chosen!r}"
            )
        if ros2_version not in (8, 9):
            raise ValueError(f"ros2_version must be 8 or 9, got {ros2_version!r}")
        if not overwrite and (self.path.exists() or self.path.is_symlink()):
            raise FileExistsError(f"{self.path} exists already (pass overwrite=True to replace it)")
        self.storage: Storage = chosen
        self.overwrite = overwrite
        self.ros2_version: Literal[8, 9] = ros2_version
        self.typestore = typestore_for(1 if chosen == "ros1" else 2)
        self._writer: Rosbag1Writer | Rosbag2Writer | None = None
        self._tmpdir: Path | None = None
        self._connections: dict[str, Connection] = {}

    # ------------------------------------------------------------------ lifetime
    def open(self) -> None:
        """Start writing into a temporary folder beside the target."""
        if self._writer is not None:
            raise RuntimeError(f"writer for {self.path} is already open")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.path)
        tmpdir = Path(
            tempfile.mkdtemp(prefix=temporary_prefix(self.path.name), suffix=".tmp", dir=self.path.parent)
        )
        inner = tmpdir / self.path.name  # keeps the inner .db3/.mcap named after the target
        writer: Rosbag1Writer | Rosbag2Writer
        if self.storage == "ros1":
            writer = Rosbag1Writer(inner)
        else:
            plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
            writer = Rosbag2Writer(inner, version=self.ros2_version, storage_plugin=plugin)
        try:
            writer.open()
        except BaseException:
            shutil.rmtree(tmpdir, ignore_errors=True)
            raise
        self._writer, self._tmpdir = writer, tmpdir

    def close(self) -> None:
        """Finish the bag and rename it onto the target."""
        writer, tmpdir = self._writer, self._tmpdir
        if writer is None or tmpdir is None:
            raise RuntimeError(f"writer for {self.path} is not open")
        self._writer, self._tmpdir = None, None
        try:
            writer.close()
            self._move_into_place(tmpdir / self.path.name, tmpdir)
        except BaseException:
            with contextlib.suppress(Exception):
                writer.abort()
            raise
        finally:
            shutil.rmtree(tmpdir, ignore_errors=True)
        logger.debug("wrote %s", self.path)

    def _move_into_place(self, finished: Path, tmpdir: Path) -> None:
        previous = tmpdir / ".previous"
        if self.path.exists() or self.path.is_symlink():
            if not self.overwrite:
                raise FileExistsError(f"{self.path} appeared while writing; not overwriting it")
            self.path.replace(previous)
        try:
            finished.replace(self.path)
        except BaseException:
            if previous.exists() or previous.is_symlink():
                previous.replace(self.path)
            raise

    def abort(self) -> None:
        """Discard everything written; the target is left as it was."""
        writer, tmpdir = self._writer, self._tmpdir
        self._writer, self._tmpdir = None, None
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.abort()
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # ------------------------------------------------------------------ writing
    def _connection(self, topic: str, msgtype: str, latched: bool) -> Connection:
        connection = self._connections.get(topic)
        if connection is not None:
            if connection.msgtype != msgtype:
                raise ValueError(f"topic {topic} already carries {connection.msgtype}, not {msgtype}")
            return connection
        if msgtype not in self.typestore.types:
            raise ValueError(f"message type {msgtype!r} is unknown to the {self.storage} typestore")
        writer = self._open_writer()
        if isinstance(writer, Rosbag1Writer):
            connection = writer.add_connection(
                topic, msgtype, typestore=self.typestore, latching=1 if latched else None
            )
        else:
            connection = writer.add_connection(
                topic,
                msgtype,
                typestore=self.typestore,
                offered_qos_profiles=[_LATCHED_QOS] if latched else (),
            )
        self._connections[topic] = connection
        return connection

    def _open_writer(self) -> Rosbag1Writer | Rosbag2Writer:
        if self._writer is None:
            raise RuntimeError(f"writer for {self.path} is not open; use 'with BagWriter(path) as bag:'")
        return self._writer

    def write(self, topic: str, msgtype: str, stamp_ns: int, msg: object, *, latched: bool = False) -> None:
        """Write one message of the writer's typestore (``self.typestore``).

        Parameters
        ----------
        topic, msgtype
            E.g. ``/camnode/image_raw``, ``sensor_msgs/msg/Image``; a topic keeps one type.
        stamp_ns
            The bag's receive (log) time, integer nanoseconds >= 0.
        msg
            A message object built from ``self.typestore.types[msgtype]``.
        latched
            Record the topic as latched (ROS 1) / transient-local (ROS 2), as for ``/tf_static``.
        """
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
        writer = self._open_writer()
        connection = self._connection(topic, msgtype, latched)
        try:
            if self.storage == "ros1":
                rawdata = self.typestore.serialize_ros1(msg, msgtype)
            else:
                rawdata = self.typestore.serialize_cdr(msg, msgtype)
        except (SerdeError, AttributeError, TypeError, ValueError, struct.error) as err:
            raise ValueError(f"cannot serialise a {msgtype} for {topic}: {_one_line(err)}") from err
        writer.write(connection, stamp_ns, rawdata)

    def write_image(self, topic: str, frame: ThermalFrame, *, receive_ns: int | None = None) -> None:
        """Write a frame as ``sensor_msgs/Image``; ``receive_ns`` defaults to ``frame.stamp_ns``."""
        msg = encode_image(frame, self.typestore)
        self.write(topic, IMAGE_MSGTYPE, frame.stamp_ns if receive_ns is None else receive_ns, msg)

    def write_cloud(
        self,
        topic: str,
        cloud: PointCloud,
        *,
        receive_ns: int | None = None,
        xyz_dtype: Literal["float32", "float64"] = "float32",
    ) -> None:
        """Write a cloud as ``sensor_msgs/PointCloud2``; ``receive_ns`` defaults to ``cloud.stamp_ns``."""
        msg = encode_pointcloud2(cloud, self.typestore, xyz_dtype)
        self.write(topic, CLOUD_MSGTYPE, cloud.stamp_ns if receive_ns is None else receive_ns, msg)

    def write_transforms(
        self, stamp_ns: int, records: Iterable[TransformRecord], static: bool = False
    ) -> None:
        """Write one ``tf2_msgs/TFMessage`` to ``/tf`` (or latched ``/tf_static``) at receive ``stamp_ns``.

        Each transform keeps its own header stamp ``record.stamp_ns``.
        """
        msg = encode_tf_message(records, self.typestore)
        self.write("/tf_static" if static else "/tf", TF_MESSAGE, stamp_ns, msg, latched=static)
