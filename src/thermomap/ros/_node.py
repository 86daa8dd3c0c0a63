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

    ``on_pair`` runs in the subscriber thread that completed the pair, one pair at a time.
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
        self._on_pair = on_pair
        self._busy = threading.Lock()
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.subscribers: Sequence[Any] = (
            rospy.Subscriber(
                image_topic, msgs.Image, self._image, queue_size=queue_size, buff_size=_BUFF_SIZE
            ),
            rospy.Subscriber(cloud_topic, msgs.PointCloud2, self._cloud, queue_size=2, buff_size=_BUFF_SIZE),
        )

    def _image(self, msg: Any) -> None:
        self._run(self.pairer.add_image(msg, stamp_ns_of(msg)))

    def _cloud(self, msg: Any) -> None:
        self._run(self.pairer.add_cloud(msg, stamp_ns_of(msg)))

    def _run(self, pairs: list[Pair[Any, Any]]) -> None:
        for pair in pairs:
            with self._busy:
                self._on_pair(pair)
