"""The ``reflection_removal`` node: thermal image → reflection-free image (and mask), frame by frame.

Run it with ``python -m thermomap.ros.reflection_removal [_target:=target.yml]`` or the launch file
``reflection_removal.launch``. Each image goes through :class:`thermomap.ros.removal.ReflectionStream`
(the library's streaming remover) in one worker thread, in arrival order; the subscriber callback
only queues the message. Parameters (private, ``~name``) and their defaults:

=====================  ==============================  ===========================================
``image_topic``        ``/camnode/image_raw``          sensor_msgs/Image, mono16 counts or 32FC1 K
``corrected_topic``    ``/camnode/image_corrected``    same encoding, stamp and frame as the input
``publish_mask``       ``false``                       also publish the reflection mask
``mask_topic``         ``/camnode/reflection_mask``    mono8, 255 where a pixel was replaced
``target``             ``""``                          ``target.yml`` of a ``marked_plate``: register
                                                       each frame by its markers; empty: static camera
``calibration``        ``""``                          intrinsics or calibration .yml (lens distortion
                                                       in the registration); empty: distortion-free
``method``             ``envelope``                    or ``paper`` (the seed's two moving averages)
``w_fast``/``w_slow``  unset (0.3 / 0.1)               ``paper`` weights
``threshold_k``        unset (paper 0.15, env. 0.15)   mask threshold, kelvin
``window``             unset (24)                      ``envelope`` frames
``netd_k``             ``0.03``                        ``envelope`` noise of one frame, kelvin
``kelvin_per_count``   ``0.01``                        mono16 scale
``queue_size``         ``25``                          frames that may wait (1 s at 25 Hz); when
                                                       full the oldest is dropped (counted, logged)
=====================  ==============================  ===========================================

Before subscribing, the node runs :meth:`ReflectionStream.warm_up` (throwaway remover and marker
pipeline on synthetic frames: the numba kernels compile then, not on the first image; the time is
logged). Frames whose markers are not all found are not published (counted in the shutdown summary), as
``thermomap reflections`` skips them.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from thermomap.camera import camera_from_intrinsics
from thermomap.errors import InputError, ThermomapError
from thermomap.io.calibration_file import read_calibration
from thermomap.ros._node import Ros, Worker, param, spin_node
from thermomap.ros.convert import image_from_genpy, image_to_genpy
from thermomap.ros.removal import ReflectionStream, RemovalParams
from thermomap.targets import MarkedPlateTarget, load_target
from thermomap.topics import CORRECTED_IMAGE_TOPIC, DEFAULT_IMAGE_TOPIC, REFLECTION_MASK_TOPIC

__all__ = ["ReflectionRemovalNode", "main"]


def _optional(ros: Ros, name: str, kind: type[float] | type[int]) -> Any:
    value = param(ros, name, None)
    return None if value is None or value == "" else kind(value)


def stream_from_params(ros: Ros) -> ReflectionStream:
    """Build the stream from the node's parameters.

    Raises
    ------
    InputError
        A target file that is not a ``marked_plate`` (or unreadable files).
    ValueError
        Remover settings out of range.
    """
    params = RemovalParams(
        method=str(param(ros, "method", "envelope")),  # type: ignore[arg-type]  # checked by make_remover
        w_fast=_optional(ros, "w_fast", float),
        w_slow=_optional(ros, "w_slow", float),
        threshold_k=_optional(ros, "threshold_k", float),
        window=_optional(ros, "window", int),
        netd_k=float(param(ros, "netd_k", 0.03)),
    )
    target_path = str(param(ros, "target", "") or "")
    target = None
    if target_path:
        loaded = load_target(target_path)
        if not isinstance(loaded, MarkedPlateTarget):
            raise InputError(f"expected a marked_plate target, got {type(loaded).__name__}", target_path)
        target = loaded
    calibration_path = str(param(ros, "calibration", "") or "")
    camera = None
    if calibration_path:
        camera = camera_from_intrinsics(read_calibration(calibration_path).intrinsics)
    return ReflectionStream(target, params, camera)


class ReflectionRemovalNode:
    """Subscription, worker and publishers of the reflection node (after ``rospy.init_node``)."""

    def __init__(self, ros: Ros) -> None:
        self.ros = ros
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.stream = stream_from_params(ros)
        # Compile the kernels now, not on the first image (seconds on a cold numba cache).
        rospy.loginfo("reflection_removal: warmed up in %.1f s", self.stream.warm_up())
        self.kelvin_per_count = float(param(ros, "kelvin_per_count", 0.01))
        self.pub_corrected = rospy.Publisher(
            str(param(ros, "corrected_topic", CORRECTED_IMAGE_TOPIC)), msgs.Image, queue_size=5
        )
        self.pub_mask = None
        if bool(param(ros, "publish_mask", False)):
            self.pub_mask = rospy.Publisher(
                str(param(ros, "mask_topic", REFLECTION_MASK_TOPIC)), msgs.Image, queue_size=5
            )
        self.latency_s: deque[float] = deque(maxlen=10_000)
        self.worker: Worker[tuple[Any, float]] = Worker(
            self.on_image,
            "thermomap-reflections",
            newest_only=False,
            capacity=int(param(ros, "queue_size", 25)),
            should_stop=rospy.is_shutdown,
        )
        self.subscriber = rospy.Subscriber(
            str(param(ros, "image_topic", DEFAULT_IMAGE_TOPIC)),
            msgs.Image,
            lambda msg: self.worker.offer((msg, time.perf_counter())),
            queue_size=int(param(ros, "queue_size", 25)),
            buff_size=1 << 22,
        )
        mode = "static camera" if self.stream.target is None else "marked plate"
        rospy.loginfo(
            "reflection_removal: %s, method %s, %s -> %s",
            mode,
            self.stream.params.method,
            self.subscriber.name,
            self.pub_corrected.name,
        )

    def on_image(self, item: tuple[Any, float]) -> None:
        """Correct and publish one image (in the worker thread)."""
        msg, received_s = item
        try:
            result = self.stream.process(image_from_genpy(msg, self.kelvin_per_count))
        except (ThermomapError, ValueError) as err:
            self.ros.rospy.logwarn_throttle(5.0, f"reflection_removal: image skipped: {err}")
            return
        if result is None:
            self.ros.rospy.loginfo_throttle(5.0, "reflection_removal: markers not found, frame not published")
            return
        cls, lookup = self.ros.sensor_msgs.Image, self.ros.get_message_class
        self.pub_corrected.publish(image_to_genpy(result.corrected, cls, lookup))
        if self.pub_mask is not None:
            self.pub_mask.publish(image_to_genpy(result.mask, cls, lookup))
        self.latency_s.append(time.perf_counter() - received_s)

    def summary(self) -> str:
        """One line: frames published, rejected, dropped; latency median and max (ms)."""
        lat = np.array(self.latency_s) * 1e3
        timing = f", latency median {np.median(lat):.1f} ms, max {lat.max():.1f} ms" if lat.size else ""
        return (
            f"reflection_removal: {self.stream.frames} frames published, {self.stream.rejected} rejected "
            f"(markers), {self.worker.dropped} dropped (queue full){timing}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Start the node and spin until shutdown; 2 when ROS, the target or the settings are unusable."""
    return spin_node("reflection_removal", ReflectionRemovalNode, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
