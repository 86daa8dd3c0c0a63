"""Shared pieces of the rospy nodes: parameters, message classes, the synchronised subscriptions."""

from __future__ import annotations

import logging
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Generic, Protocol, TypeVar

from thermomap.errors import InputError, ThermomapError
from thermomap.ros._rospy import import_ros
from thermomap.ros.convert import stamp_ns_of
from thermomap.ros.sync import ApproximatePairer, Pair
from thermomap.topics import DEFAULT_CLOUD_TOPIC, DEFAULT_IMAGE_TOPIC

__all__ = ["Ros", "SyncedInputs", "Worker", "param", "require_master", "spin_node", "start_node"]

logger = logging.getLogger(__name__)

T = TypeVar("T")
N = TypeVar("N")

# Bigger than one VLP-16 cloud (~30k points x 22 bytes): rospy's default buffer adds latency.
_BUFF_SIZE = 1 << 24


class Ros:
    """The ROS modules the nodes use, imported once through :func:`import_ros` (typed ``Any``)."""

    def __init__(self) -> None:
        self.rospy: Any = import_ros("rospy")
        self.sensor_msgs: Any = import_ros("sensor_msgs.msg")
        self.get_message_class: Callable[[str], Any] = import_ros("genpy.message").get_message_class


def require_master(timeout_s: float = 3.0) -> str:
    """The ROS master's URI, after checking that it answers within ``timeout_s`` seconds.

    ``rospy.init_node`` waits for a master forever; a command the user runs by hand (``thermomap play``)
    checks first and stops with one line instead.

    Raises
    ------
    InputError
        No master answers at ``ROS_MASTER_URI`` (or the ``__master:=`` argument), or that is no URI.
    RosUnavailableError
        ROS 1's ``rosgraph`` cannot be imported.
    """
    rosgraph = import_ros("rosgraph")
    try:
        uri = str(rosgraph.get_master_uri())
        master = rosgraph.Master("/thermomap", master_uri=uri)
    except ValueError as err:
        raise InputError(f"ROS_MASTER_URI is not usable: {err}") from err
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(timeout_s)  # xmlrpc's connection takes the default; no other thread runs yet
    try:
        online = bool(master.is_online())
    finally:
        socket.setdefaulttimeout(previous)
    if not online:
        raise InputError(f"no ROS master at {uri}; start roscore first")
    return uri


def start_node(name: str, make: Callable[[Ros], N], argv: Sequence[str] | None) -> tuple[Ros, N] | None:
    """``rospy.init_node(name)`` and the node built by ``make``; ``None`` after one line on stderr when ROS,
    a file or a setting is unusable (the node's ``main`` then exits 2)."""
    try:
        ros = Ros()
        ros.rospy.init_node(name, argv=list(sys.argv if argv is None else argv))
        return ros, make(ros)
    except (ThermomapError, ValueError) as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return None


class _Summarised(Protocol):
    def summary(self) -> str: ...


def spin_node(name: str, make: Callable[[Ros], _Summarised], argv: Sequence[str] | None) -> int:
    """Start the node (:func:`start_node`), spin until shutdown and log its ``summary()`` then.

    Returns 0, or 2 when the node could not start.
    """
    started = start_node(name, make, argv)
    if started is None:
        return 2
    ros, node = started
    ros.rospy.on_shutdown(lambda: ros.rospy.loginfo(node.summary()))
    ros.rospy.spin()
    return 0


def param(ros: Ros, name: str, default: Any) -> Any:
    """A private parameter ``~name`` of the node, ``default`` when unset."""
    return ros.rospy.get_param(f"~{name}", default)


class Worker(Generic[T]):
    """One worker thread that runs ``handle`` on the items offered to it, never in the caller's thread.

    ``offer`` only stores the item and returns (microseconds), so a subscriber callback is never
    blocked by the processing. ``newest_only``: one slot; an item offered while another waits
    replaces it (the mapping node: always the newest cloud, stale ones dropped). Otherwise a FIFO of
    ``capacity`` items whose oldest is dropped when full (the reflection node: frames in order).
    Dropped items are counted in :attr:`dropped` and logged (at most every ``log_every_s`` seconds).
    No ROS import: :meth:`stop` (or ``should_stop``) ends the thread.

    Parameters
    ----------
    handle
        Called with each item in the worker thread; exceptions are logged and the worker goes on.
    name
        Thread name (and the prefix of log lines).
    newest_only
        Keep only the newest waiting item.
    capacity
        Items that may wait (``newest_only``: 1).
    should_stop
        Polled every 0.2 s, e.g. ``rospy.is_shutdown``.
    """

    def __init__(
        self,
        handle: Callable[[T], None],
        name: str,
        *,
        newest_only: bool = True,
        capacity: int = 1,
        should_stop: Callable[[], bool] | None = None,
        log_every_s: float = 10.0,
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity!r}")
        self.handle, self.name = handle, name
        self.dropped = 0
        self.handled = 0
        self._queue: deque[T] = deque()
        self._capacity = 1 if newest_only else int(capacity)
        self._should_stop = should_stop
        self._stopped = False
        self._busy = False
        self._log_every_s, self._logged_at, self._logged_dropped = float(log_every_s), -1e9, 0
        self._wake = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: T, superseded: int = 0) -> None:
        """Queue ``item`` (dropping the oldest waiting one when full) and return at once.

        ``superseded``: items the caller dropped itself in favour of this one (counted as dropped).
        """
        with self._wake:
            self.dropped += int(superseded)
            if len(self._queue) >= self._capacity:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(item)
            self._wake.notify()

    def idle(self) -> bool:
        """True when nothing waits and nothing is being handled."""
        with self._wake:
            return not self._queue and not self._busy

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread after the item in hand (waiting items are discarded)."""
        with self._wake:
            self._stopped = True
            self._wake.notify()
        self._thread.join(timeout_s)

    def _stopping(self) -> bool:
        return self._stopped or (self._should_stop is not None and self._should_stop())

    def _run(self) -> None:
        while not self._stopping():
            with self._wake:
                if not self._queue:
                    self._wake.wait(timeout=0.2)
                if not self._queue or self._stopped:
                    continue
                item = self._queue.popleft()
                self._busy = True
            try:
                self.handle(item)
            except Exception:  # keep the node alive; the error is logged once per item
                logger.exception("%s: handling an item failed", self.name)
            finally:
                with self._wake:
                    self._busy = False
                    self.handled += 1
            self._log_drops()

    def _log_drops(self) -> None:
        now = time.monotonic()
        if self.dropped > self._logged_dropped and now - self._logged_at >= self._log_every_s:
            logger.warning(
                "%s: %d items dropped so far (%d since the last report): processing is slower than the input",
                self.name,
                self.dropped,
                self.dropped - self._logged_dropped,
            )
            self._logged_at, self._logged_dropped = now, self.dropped


class SyncedInputs:
    """Subscribe image and cloud topics and call ``on_pair`` with approximately synchronised raw messages.

    ``on_pair`` runs in one :class:`Worker` thread, one pair at a time, always on the newest pair:
    when processing is slower than the clouds arrive, older waiting pairs are skipped (counted in
    :attr:`skipped`) instead of piling up latency. The subscriber callbacks only store the message.
    """

    def __init__(
        self,
        ros: Ros,
        image_topic: str,
        cloud_topic: str,
        slop_s: float,
        queue_size: int,
        on_pair: Callable[[Pair[Any, Any]], None],
    ) -> None:
        self.pairer: ApproximatePairer[Any, Any] = ApproximatePairer(round(slop_s * 1e9), int(queue_size))
        self.worker: Worker[Pair[Any, Any]] = Worker(
            on_pair, "thermomap-pairs", newest_only=True, should_stop=ros.rospy.is_shutdown
        )
        self.receive_s: dict[int, float] = {}
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.subscribers: Sequence[Any] = (
            rospy.Subscriber(
                image_topic, msgs.Image, self._image, queue_size=queue_size, buff_size=_BUFF_SIZE
            ),
            rospy.Subscriber(cloud_topic, msgs.PointCloud2, self._cloud, queue_size=2, buff_size=_BUFF_SIZE),
        )

    @classmethod
    def from_params(cls, ros: Ros, on_pair: Callable[[Pair[Any, Any]], None]) -> SyncedInputs:
        """The subscriptions the node's parameters ask for: ``~image_topic``, ``~cloud_topic``,
        ``~sync_slop_s`` (0.05 s) and ``~queue_size`` (10)."""
        return cls(
            ros,
            str(param(ros, "image_topic", DEFAULT_IMAGE_TOPIC)),
            str(param(ros, "cloud_topic", DEFAULT_CLOUD_TOPIC)),
            float(param(ros, "sync_slop_s", 0.05)),
            int(param(ros, "queue_size", 10)),
            on_pair,
        )

    @property
    def skipped(self) -> int:
        """Pairs dropped because a newer one arrived while the worker was busy."""
        return self.worker.dropped

    def _image(self, msg: Any) -> None:
        self._offer(self.pairer.add_image(msg, stamp_ns_of(msg)))

    def _cloud(self, msg: Any) -> None:
        stamp_ns = stamp_ns_of(msg)
        self.receive_s[stamp_ns] = time.perf_counter()
        while len(self.receive_s) > 64:  # clouds never paired leave their entry behind
            self.receive_s.pop(next(iter(self.receive_s)))
        self._offer(self.pairer.add_cloud(msg, stamp_ns))

    def _offer(self, pairs: list[Pair[Any, Any]]) -> None:
        if pairs:  # several may become final at once: only the newest is worth mapping
            self.worker.offer(pairs[-1], superseded=len(pairs) - 1)
