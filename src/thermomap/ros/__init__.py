"""ROS 1 nodes (rospy) on the seed's topics: ``thermal_mapping`` and ``data_acquisition``.

Importing this package does not import rospy: the library-side pieces (synchronisation, the
mapping pipeline, the pair recorder, message conversions) work without ROS; the nodes import
rospy through :func:`import_ros` when they start. See ``docs/ros.md``.
"""

from __future__ import annotations

from thermomap.ros._rospy import RosUnavailableError, import_ros, ros_available
from thermomap.ros.pipeline import MappedClouds, MappingParams, MappingPipeline
from thermomap.ros.record import PairRecorder
from thermomap.ros.sync import ApproximatePairer, Pair

__all__ = [
    "ApproximatePairer",
    "MappedClouds",
    "MappingParams",
    "MappingPipeline",
    "Pair",
    "PairRecorder",
    "RosUnavailableError",
    "import_ros",
    "ros_available",
]
