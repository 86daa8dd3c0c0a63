"""The ``thermal_mapping`` node: thermal image + LiDAR cloud → ``/pointcloud_rgb`` and ``/pointcloud_intensity``.

Run it with ``python -m thermomap.ros.thermal_mapping`` (ROS remapping arguments work:
``image:=...`` is not needed, the topics are parameters) or the launch file
``thermal_mapping.launch``. Parameters (private, ``~name``) and their defaults:

=====================  ============================  =============================================
``calibration``        ``calibration_file.yml``      the seed's file, in the working directory
``image_topic``        ``/camnode/image_raw``        sensor_msgs/Image, mono16 counts or 32FC1 K
``cloud_topic``        ``/velodyne_points``          sensor_msgs/PointCloud2
``rgb_topic``          ``/pointcloud_rgb``           x y z rgb
``intensity_topic``    ``/pointcloud_intensity``     x y z intensity (kelvin)
``sync_slop_s``        ``0.05``                      largest image/cloud stamp difference, s
``queue_size``         ``10``                        images and clouds kept for pairing
``kelvin_per_count``   ``0.01``                      mono16 scale
``colour_min_k``       unset                         colour range; unset: 1st-99th percentile
``colour_max_k``       unset
``colormap``           ``inferno``                   matplotlib colour map
``occlusion``          ``true``                      hide points the camera cannot see
``keep_unmapped``      ``false``                     also publish points without a temperature
=====================  ============================  =============================================

A calibration with per-laser range offsets (``lidarRingRangeOffsets``) has them applied to every cloud
before mapping (the published clouds hold the corrected points); the node logs that once at start.
"""

from __future__ import annotations

import logging
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from thermomap.errors import ThermomapError
from thermomap.pipeline.calibration import Calibration
from thermomap.ros._node import Ros, SyncedInputs, param, spin_node
from thermomap.ros.convert import cloud_from_genpy, cloud_to_genpy, image_from_genpy
from thermomap.ros.pipeline import MappingParams, MappingPipeline
from thermomap.ros.sync import Pair
from thermomap.topics import INTENSITY_CLOUD_TOPIC, RGB_CLOUD_TOPIC

__all__ = ["PairHandler", "PairTiming", "ThermalMappingNode", "main", "summarise"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PairTiming:
    """Where one pair's time went, seconds (``time.perf_counter``; CPU seconds of the worker thread in ``cpu_s``).

    Attributes
    ----------
    cloud_stamp_ns
        Header stamp of the input (and output) cloud.
    decode_s, map_s, encode_s, publish_s
        Messages → frame and cloud; mapping and colouring (library); clouds → messages; both publishes.
    latency_s
        Cloud received (subscriber callback) → both clouds published; ``nan`` when the receive time is unknown.
    cpu_s
        Thread CPU time of the four stages.
    points
        Points published per cloud.
    """

    cloud_stamp_ns: int
    decode_s: float
    map_s: float
    encode_s: float
    publish_s: float
    latency_s: float
    cpu_s: float
    points: int


class PairHandler:
    """What the node does with one synchronised pair, with no ROS import: decode, map, encode, publish.

    Parameters
    ----------
    pipeline
        The library side (:class:`MappingPipeline`).
    cloud_cls, lookup
        The genpy ``sensor_msgs/PointCloud2`` class and ``genpy.message.get_message_class``.
    publish_rgb, publish_intensity
        Called with each output message (``rospy.Publisher.publish``).
    kelvin_per_count
        mono16 scale.
    received_s
        ``cloud_stamp_ns`` → ``time.perf_counter()`` when the cloud arrived (or ``None``).
    """

    def __init__(
        self,
        pipeline: MappingPipeline,
        cloud_cls: Any,
        lookup: Callable[[str], Any],
        publish_rgb: Callable[[Any], object],
        publish_intensity: Callable[[Any], object],
        kelvin_per_count: float = 0.01,
        received_s: Callable[[int], float | None] | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.cloud_cls, self.lookup = cloud_cls, lookup
        self.publish_rgb, self.publish_intensity = publish_rgb, publish_intensity
        self.kelvin_per_count = float(kelvin_per_count)
        self.received_s = received_s
        self.timings: deque[PairTiming] = deque(maxlen=10_000)

    def __call__(self, pair: Pair[Any, Any]) -> PairTiming:
        """Handle one pair; return (and keep in :attr:`timings`) where the time went.

        Raises
        ------
        InputError
            A message that cannot be decoded.
        ValueError
            A frame that does not fit the camera model.
        """
        t0, c0 = time.perf_counter(), time.thread_time()
        frame = image_from_genpy(pair.image, self.kelvin_per_count)
        cloud = cloud_from_genpy(pair.cloud)
        t1 = time.perf_counter()
        mapped = self.pipeline.process(frame, cloud)
        t2 = time.perf_counter()
        rgb = cloud_to_genpy(mapped.rgb, self.cloud_cls, self.lookup)
        intensity = cloud_to_genpy(mapped.intensity, self.cloud_cls, self.lookup)
        t3 = time.perf_counter()
        self.publish_rgb(rgb)
        self.publish_intensity(intensity)
        t4 = time.perf_counter()
        received = self.received_s(pair.cloud_stamp_ns) if self.received_s is not None else None
        timing = PairTiming(
            pair.cloud_stamp_ns,
            t1 - t0,
            t2 - t1,
            t3 - t2,
            t4 - t3,
            float("nan") if received is None else t4 - received,
            time.thread_time() - c0,
            len(mapped.intensity),
        )
        self.timings.append(timing)
        return timing


def summarise(timings: Sequence[PairTiming]) -> str:
    """One line: medians of each stage and of the latency, ms."""
    if not timings:
        return "no pair published"

    def med(values: Sequence[float]) -> float:
        finite = [v for v in values if np.isfinite(v)]
        return 1e3 * float(np.median(finite)) if finite else float("nan")

    return (
        f"median ms: decode {med([t.decode_s for t in timings]):.1f}, map {med([t.map_s for t in timings]):.1f}, "
        f"encode {med([t.encode_s for t in timings]):.1f}, publish {med([t.publish_s for t in timings]):.1f}; "
        f"latency receive->publish {med([t.latency_s for t in timings]):.1f} "
        f"(max {1e3 * max((t.latency_s for t in timings), default=float('nan')):.1f})"
    )


class ThermalMappingNode:
    """Subscriptions, pipeline and publishers of the mapping node (after ``rospy.init_node``)."""

    def __init__(self, ros: Ros) -> None:
        self.ros = ros
        lo, hi = param(ros, "colour_min_k", None), param(ros, "colour_max_k", None)
        range_k = None if lo is None or hi is None else (float(lo), float(hi))
        params = MappingParams(
            range_k=range_k,
            cmap=str(param(ros, "colormap", "inferno")),
            occlusion=bool(param(ros, "occlusion", True)),
            keep_unmapped=bool(param(ros, "keep_unmapped", False)),
        )
        calibration_path = str(param(ros, "calibration", "calibration_file.yml"))
        pipeline = MappingPipeline(Calibration.load(calibration_path), params)
        ros.rospy.loginfo("thermal_mapping: warmed up in %.1f s", pipeline.warm_up())
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.pub_rgb = rospy.Publisher(
            str(param(ros, "rgb_topic", RGB_CLOUD_TOPIC)), msgs.PointCloud2, queue_size=2
        )
        self.pub_intensity = rospy.Publisher(
            str(param(ros, "intensity_topic", INTENSITY_CLOUD_TOPIC)), msgs.PointCloud2, queue_size=2
        )
        self.handler = PairHandler(
            pipeline,
            msgs.PointCloud2,
            ros.get_message_class,
            self.pub_rgb.publish,
            self.pub_intensity.publish,
            float(param(ros, "kelvin_per_count", 0.01)),
            lambda stamp_ns: self.inputs.receive_s.get(stamp_ns),
        )
        self._reported_skips = 0
        self.inputs = SyncedInputs.from_params(ros, self.on_pair)
        calibration = pipeline.calibration
        rospy.loginfo(
            "thermal_mapping: calibration %s%s, publishing %s and %s",
            calibration_path,
            f" (per-laser range offsets applied: {calibration.ring_offsets_applied} rings)"
            if calibration.ring_offsets is not None
            else "",
            self.pub_rgb.name,
            self.pub_intensity.name,
        )

    @property
    def pipeline(self) -> MappingPipeline:
        return self.handler.pipeline

    def on_pair(self, pair: Pair[Any, Any]) -> None:
        """Decode, map, encode and publish one pair (in the worker thread)."""
        rospy = self.ros.rospy
        try:
            timing = self.handler(pair)
        except (ThermomapError, ValueError) as err:
            rospy.logwarn_throttle(5.0, f"thermal_mapping: pair skipped: {err}")
            return
        rospy.logdebug(
            "thermal_mapping: cloud %d: %d points, %.1f ms (map %.1f ms)",
            pair.cloud_stamp_ns,
            timing.points,
            1e3 * timing.latency_s,
            1e3 * timing.map_s,
        )
        skipped = self.inputs.skipped
        if skipped > self._reported_skips:
            rospy.logwarn_throttle(
                10.0,
                f"thermal_mapping: {skipped} stale pairs dropped so far (a newer cloud arrived while mapping; "
                f"last latency {1e3 * timing.latency_s:.0f} ms)",
            )
            self._reported_skips = skipped

    def summary(self) -> str:
        """One line: pairs published, unpaired clouds, skipped pairs, stage and latency medians (ms)."""
        timings = list(self.handler.timings)
        return (
            f"thermal_mapping: {len(timings)} pairs published, {self.inputs.pairer.dropped} clouds unpaired, "
            f"{self.inputs.skipped} stale pairs dropped; {summarise(timings)}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Start the node and spin until shutdown; 2 when ROS or the calibration is unusable."""
    return spin_node("thermal_mapping", ThermalMappingNode, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
