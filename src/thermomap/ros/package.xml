<?xml version="1.0"?>
<!-- Makes thermomap/ros a ROS 1 package named "thermomap" for roslaunch/rosrun: put this folder
     (python -m thermomap.ros prints it) on ROS_PACKAGE_PATH. The nodes are plain Python scripts
     in nodes/ that import the installed thermomap; nothing is built. -->
<package format="2">
  <name>thermomap</name>
  <version>0.1.0</version>
  <description>Thermal camera + LiDAR calibration and 3D temperature mapping: thermal_mapping, reflection_removal and data_acquisition nodes.</description>
  <maintainer email="thermomap@example.org">thermomap</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rospy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
</package>
