<!-- thermal_mapping: thermal image + VLP-16 cloud -> /pointcloud_rgb, /pointcloud_intensity.
     Start with: roslaunch thermal_mapping.launch calibration:=$PWD/calibration_file.yml
     (python must be the interpreter thermomap is installed in; see docs/ros.md) -->
<launch>
  <arg name="calibration" default="calibration_file.yml"/>
  <arg name="python" default="python3"/>
  <arg name="image_topic" default="/camnode/image_raw"/>
  <arg name="cloud_topic" default="/velodyne_points"/>
  <arg name="sync_slop_s" default="0.05"/>
  <arg name="occlusion" default="true"/>
  <node name="thermal_mapping" pkg="rosbash" type="rosrun" output="screen"
        launch-prefix="$(arg python) -m thermomap.ros.thermal_mapping">
    <param name="calibration" value="$(arg calibration)"/>
    <param name="image_topic" value="$(arg image_topic)"/>
    <param name="cloud_topic" value="$(arg cloud_topic)"/>
    <param name="rgb_topic" value="/pointcloud_rgb"/>
    <param name="intensity_topic" value="/pointcloud_intensity"/>
    <param name="sync_slop_s" value="$(arg sync_slop_s)"/>
    <param name="queue_size" value="10"/>
    <param name="kelvin_per_count" value="0.01"/>
    <param name="colormap" value="inferno"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="keep_unmapped" value="false"/>
  </node>
</launch>
