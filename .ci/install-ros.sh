#!/usr/bin/env bash
# Install ROS 1 (Noetic-era) from Debian's packages for the live ROS tests (tests/ros).
# Idempotent; needs root and Debian's package mirrors. Skips quietly where apt-get is absent
# (the ROS tests then skip with a reason). The project's interpreter finds rospy through
# thermomap.ros.import_ros, which appends /usr/lib/python3/dist-packages when the Python
# versions match; no change to the venv is needed.
set -euo pipefail
PACKAGES=(ros-core python3-rospy python3-rosbag python3-sensor-msgs python3-std-srvs python3-geometry-msgs)
if [ -x /usr/bin/roscore ] && /usr/bin/python3 -c "import rospy, sensor_msgs.msg, std_srvs.srv" 2>/dev/null; then
    echo "install-ros: ROS 1 already installed"
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1 || [ "$(id -u)" != 0 ]; then
    echo "install-ros: no apt-get or not root; the ROS tests will skip"
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
if apt-get update -qq && apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >/dev/null; then
    echo "install-ros: installed ${PACKAGES[*]}"
else
    echo "install-ros: WARNING: apt-get failed; the ROS tests will skip with a reason"
fi
