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
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from thermomap.errors import ThermomapError
from thermomap.io.calibration_file import read_calibration
from thermomap.ros._node import Ros, SyncedInputs, param
from thermomap.ros.convert import cloud_from_genpy, cloud_to_genpy, image_from_genpy
from thermomap.ros.pipeline import MappingParams, MappingPipeline
from thermomap.ros.sync import Pair

__all__ = ["ThermalMappingNode", "main"]

logger = logging.getLogger(__name__)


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
        self.pipeline = MappingPipeline.from_calibration(read_calibration(calibration_path), params)
        self.kelvin_per_count = float(param(ros, "kelvin_per_count", 0.01))
        ros.rospy.loginfo("thermal_mapping: warmed up in %.1f s", self.pipeline.warm_up())
        rospy, msgs = ros.rospy, ros.sensor_msgs
        self.pub_rgb = rospy.Publisher(
            str(param(ros, "rgb_topic", "/pointcloud_rgb")), msgs.PointCloud2, queue_size=2
        )
        self.pub_intensity = rospy.Publisher(
            str(param(ros, "intensity_topic", "/pointcloud_intensity")), msgs.PointCloud2, queue_size=2
        )
        self.latency_s: list[float] = []
        self.inputs = SyncedInputs(
            ros,
            str(param(ros, "image_topic", "/camnode/image_raw")),
            str(param(ros, "cloud_topic", "/velodyne_points")),
            float(param(ros, "sync_slop_s", 0.05)),
            int(param(ros, "queue_size", 10)),
            self.on_pair,
        )
        rospy.loginfo(
            "thermal_mapping: calibration %s, publishing %s and %s",
            calibration_path,
            self.pub_rgb.name,
            self.pub_intensity.name,
        )

    def on_pair(self, pair: Pair[Any, Any]) -> None:
        """Decode, map, encode and publish one pair."""
        start = time.perf_counter()
        try:
            frame = image_from_genpy(pair.image, self.kelvin_per_count)
            cloud = cloud_from_genpy(pair.cloud)
            mapped = self.pipeline.process(frame, cloud)
        except (ThermomapError, ValueError) as err:
            self.ros.rospy.logwarn_throttle(5.0, f"thermal_mapping: pair skipped: {err}")
            return
        cls, lookup = self.ros.sensor_msgs.PointCloud2, self.ros.get_message_class
        self.pub_rgb.publish(cloud_to_genpy(mapped.rgb, cls, lookup))
        self.pub_intensity.publish(cloud_to_genpy(mapped.intensity, cls, lookup))
        self.latency_s.append(time.perf_counter() - start)
        self.ros.rospy.logdebug(
            "thermal_mapping: cloud %d: %d points mapped in %.1f ms",
            pair.cloud_stamp_ns,
            len(mapped.intensity),
            1e3 * self.latency_s[-1],
        )

    def summary(self) -> str:
        """One line: pairs published, unpaired clouds, skipped pairs, latency median and max (ms)."""
        lat = np.array(self.latency_s) * 1e3
        if lat.size == 0:
            return f"thermal_mapping: no pair published, {self.inputs.pairer.dropped} clouds unpaired"
        return (
            f"thermal_mapping: {lat.size} pairs published, {self.inputs.pairer.dropped} clouds unpaired, "
            f"{self.inputs.skipped} pairs skipped while busy, "
            f"latency median {np.median(lat):.1f} ms, max {lat.max():.1f} ms"
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Start the node and spin until shutdown; 2 when ROS or the calibration is unusable."""
    try:
        ros = Ros()
        ros.rospy.init_node("thermal_mapping", argv=list(sys.argv if argv is None else argv))
        node = ThermalMappingNode(ros)
    except (ThermomapError, ValueError) as err:
        print(f"thermal_mapping: error: {err}", file=sys.stderr)
        return 2
    ros.rospy.on_shutdown(lambda: ros.rospy.loginfo(node.summary()))
    ros.rospy.spin()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
