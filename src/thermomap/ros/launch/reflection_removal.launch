<!-- reflection_removal: /camnode/image_raw -> /camnode/image_corrected (same encoding) [+ mask].
     export ROS_PACKAGE_PATH=$(python -m thermomap.ros):$ROS_PACKAGE_PATH
     roslaunch thermomap reflection_removal.launch target:=$PWD/target.yml python:=$(which python)
     target: a marked_plate target.yml (frames registered by its markers); empty: static camera. -->
<launch>
  <arg name="python" default="python3"/>
  <arg name="target" default=""/>
  <arg name="calibration" default=""/>
  <arg name="image_topic" default="/camnode/image_raw"/>
  <arg name="corrected_topic" default="/camnode/image_corrected"/>
  <arg name="publish_mask" default="false"/>
  <arg name="mask_topic" default="/camnode/reflection_mask"/>
  <arg name="method" default="envelope"/>
  <!-- empty: the library's defaults (paper: w_fast 0.3, w_slow 0.1, threshold 0.15 K; envelope: window 24) -->
  <arg name="w_fast" default=""/>
  <arg name="w_slow" default=""/>
  <arg name="threshold_k" default=""/>
  <arg name="window" default=""/>
  <arg name="kelvin_per_count" default="0.01"/>
  <node name="reflection_removal" pkg="thermomap" type="reflection_removal" output="screen"
        launch-prefix="$(arg python)" required="true">
    <env name="OPENBLAS_NUM_THREADS" value="1"/>  <!-- small matrices: BLAS threads only spin -->
    <param name="target" value="$(arg target)"/>
    <param name="calibration" value="$(arg calibration)"/>
    <param name="image_topic" value="$(arg image_topic)"/>
    <param name="corrected_topic" value="$(arg corrected_topic)"/>
    <param name="publish_mask" value="$(arg publish_mask)"/>
    <param name="mask_topic" value="$(arg mask_topic)"/>
    <param name="method" value="$(arg method)"/>
    <param name="w_fast" value="$(arg w_fast)"/>
    <param name="w_slow" value="$(arg w_slow)"/>
    <param name="threshold_k" value="$(arg threshold_k)"/>
    <param name="window" value="$(arg window)"/>
    <param name="netd_k" value="0.03"/>
    <param name="kelvin_per_count" value="$(arg kelvin_per_count)"/>
    <param name="queue_size" value="25"/>
  </node>
</launch>
