"""ROS 1 nodes (rospy) on the seed's topics: ``thermal_mapping``, ``reflection_removal``, ``data_acquisition``.

Importing this package does not import rospy: the library-side pieces (synchronisation, the
mapping pipeline, the reflection stream, the pair recorder, message conversions) work without ROS;
the nodes import rospy through :func:`import_ros` when they start. This folder is also the ROS
package ``thermomap`` (``package.xml``, ``launch/``, ``nodes/``; :func:`ros_package_path`). See ``docs/ros.md``.
"""

from __future__ import annotations

from thermomap.ros._rospy import RosUnavailableError, import_ros, ros_available, ros_package_path
from thermomap.ros.pipeline import MappedClouds, MappingParams, MappingPipeline
from thermomap.ros.record import PairRecorder
from thermomap.ros.removal import ReflectionStream, RemovalParams, RemovedFrame
from thermomap.ros.sync import ApproximatePairer, Pair

__all__ = [
    "ApproximatePairer",
    "MappedClouds",
    "MappingParams",
    "MappingPipeline",
    "Pair",
    "PairRecorder",
    "ReflectionStream",
    "RemovalParams",
    "RemovedFrame",
    "RosUnavailableError",
    "import_ros",
    "ros_available",
    "ros_package_path",
]
