<!-- thermal_mapping: thermal image + VLP-16 cloud -> /pointcloud_rgb, /pointcloud_intensity.
     export ROS_PACKAGE_PATH=$(python -m thermomap.ros):$ROS_PACKAGE_PATH
     roslaunch thermomap thermal_mapping.launch calibration:=$PWD/calibration_file.yml python:=$(which python)
     (python: the interpreter thermomap is installed in; see docs/ros.md) -->
<launch>
  <arg name="calibration" default="calibration_file.yml"/>
  <arg name="python" default="python3"/>
  <arg name="image_topic" default="/camnode/image_raw"/>
  <arg name="cloud_topic" default="/velodyne_points"/>
  <arg name="rgb_topic" default="/pointcloud_rgb"/>
  <arg name="intensity_topic" default="/pointcloud_intensity"/>
  <arg name="sync_slop_s" default="0.05"/>
  <arg name="kelvin_per_count" default="0.01"/>
  <arg name="colormap" default="inferno"/>
  <arg name="occlusion" default="true"/>
  <node name="thermal_mapping" pkg="thermomap" type="thermal_mapping" output="screen"
        launch-prefix="$(arg python)" required="true">
    <env name="OPENBLAS_NUM_THREADS" value="1"/>  <!-- small matrices: BLAS threads only spin -->
    <param name="calibration" value="$(arg calibration)"/>
    <param name="image_topic" value="$(arg image_topic)"/>
    <param name="cloud_topic" value="$(arg cloud_topic)"/>
    <param name="rgb_topic" value="$(arg rgb_topic)"/>
    <param name="intensity_topic" value="$(arg intensity_topic)"/>
    <param name="sync_slop_s" value="$(arg sync_slop_s)"/>
    <param name="queue_size" value="10"/>
    <param name="kelvin_per_count" value="$(arg kelvin_per_count)"/>
    <param name="colormap" value="$(arg colormap)"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="keep_unmapped" value="false"/>
  </node>
</launch>
