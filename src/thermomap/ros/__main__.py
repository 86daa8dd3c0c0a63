"""``python -m thermomap.ros``: print the folder to put on ``ROS_PACKAGE_PATH`` (the ``thermomap`` ROS package)."""

from __future__ import annotations

from thermomap.ros._rospy import ros_package_path

print(ros_package_path())
