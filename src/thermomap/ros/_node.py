"""Shared pieces of the rospy nodes: parameters, message classes, the synchronised subscriptions."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

from thermomap.ros._rospy import import_ros
from thermomap.ros.convert import stamp_ns_of
from thermomap.ros.sync import ApproximatePairer, Pair

__all__ = ["Ros", "SyncedInputs", "param"]

logger = logging.getLogger(__name__)

# Bigger than one VLP-16 cloud (~30k points x 22 bytes): rospy's default buffer adds latency.
_BUFF_SIZE = 1 << 24


class Ros:
    """The ROS modules the nodes use, imported once through :func:`import_ros` (typed ``Any``)."""

    def __init__(self) -> None:
        self.rospy: Any = import_ros("rospy")
        self.sensor_msgs: Any = import_ros("sensor_msgs.msg")
        self.get_message_class: Callable[[str], Any] = import_ros("genpy.message").get_message_class


def param(ros: Ros, name: str, default: Any) -> Any:
    """A private parameter ``~name`` of the node, ``default`` when unset."""
    return ros.rospy.get_param(f"~{name}", default)


class SyncedInputs:
    """Subscribe image and cloud topics and call ``on_pair`` with approximately synchronised raw messages.

    ``on_pair`` runs in one worker thread, one pair at a time, always on the newest pair: when
    processing is slower than the clouds arrive, older waiting pairs are skipped (counted in
    :attr:`skipped`) instead of piling up latency.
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
        self.skipped = 0
        self._on_pair = on_pair
        self._rospy = ros.rospy
        self._pending: Pair[Any, Any] | None = None
        self._wake = threading.Condition()
        self._worker = threading.Thread(target=self._work, name="thermomap-pairs", daemon=True)
        self._worker.start()
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.subscribers: Sequence[Any] = (
            rospy.Subscriber(
                image_topic, msgs.Image, self._image, queue_size=queue_size, buff_size=_BUFF_SIZE
            ),
            rospy.Subscriber(cloud_topic, msgs.PointCloud2, self._cloud, queue_size=2, buff_size=_BUFF_SIZE),
        )

    def _image(self, msg: Any) -> None:
        self._offer(self.pairer.add_image(msg, stamp_ns_of(msg)))

    def _cloud(self, msg: Any) -> None:
        self._offer(self.pairer.add_cloud(msg, stamp_ns_of(msg)))

    def _offer(self, pairs: list[Pair[Any, Any]]) -> None:
        if not pairs:
            return
        with self._wake:
            self.skipped += len(pairs) - 1 + (self._pending is not None)
            self._pending = pairs[-1]
            self._wake.notify()

    def _work(self) -> None:
        while not self._rospy.is_shutdown():
            with self._wake:
                if self._pending is None:
                    self._wake.wait(timeout=0.2)
                pair, self._pending = self._pending, None
            if pair is not None:
                try:
                    self._on_pair(pair)
                except Exception:  # keep the node alive; the error is logged once per pair
                    logger.exception("processing the pair of cloud %d failed", pair.cloud_stamp_ns)
