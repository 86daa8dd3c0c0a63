<!-- data_acquisition: record synchronised raw pairs; rosservice call /data_acquisition/take, then .../save.
     export ROS_PACKAGE_PATH=$(python -m thermomap.ros):$ROS_PACKAGE_PATH
     roslaunch thermomap data_acquisition.launch out_dir:=$PWD/data python:=$(which python) -->
<launch>
  <arg name="out_dir" default="."/>
  <arg name="python" default="python3"/>
  <arg name="min_pairs" default="1"/>
  <arg name="image_topic" default="/camnode/image_raw"/>
  <arg name="cloud_topic" default="/velodyne_points"/>
  <arg name="sync_slop_s" default="0.05"/>
  <node name="data_acquisition" pkg="thermomap" type="data_acquisition" output="screen"
        launch-prefix="$(arg python)" required="true">
    <env name="OPENBLAS_NUM_THREADS" value="1"/>  <!-- small matrices: BLAS threads only spin -->
    <param name="out_dir" value="$(arg out_dir)"/>
    <param name="min_pairs" value="$(arg min_pairs)"/>
    <param name="image_topic" value="$(arg image_topic)"/>
    <param name="cloud_topic" value="$(arg cloud_topic)"/>
    <param name="sync_slop_s" value="$(arg sync_slop_s)"/>
    <param name="keyboard" value="false"/>
  </node>
</launch>
