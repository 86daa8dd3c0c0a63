<!-- data_acquisition: record synchronised raw pairs; rosservice call /data_acquisition/take, then .../save
     (or press 1 / 2 + Enter in the node's terminal when run with rosrun-like stdin). -->
<launch>
  <arg name="out_dir" default="."/>
  <arg name="python" default="python3"/>
  <arg name="min_pairs" default="1"/>
  <node name="data_acquisition" pkg="rosbash" type="rosrun" output="screen"
        launch-prefix="$(arg python) -m thermomap.ros.data_acquisition">
    <param name="out_dir" value="$(arg out_dir)"/>
    <param name="min_pairs" value="$(arg min_pairs)"/>
    <param name="image_topic" value="/camnode/image_raw"/>
    <param name="cloud_topic" value="/velodyne_points"/>
    <param name="sync_slop_s" value="0.05"/>
    <param name="keyboard" value="false"/>
  </node>
</launch>
