<?xml version="1.0"?>
<!-- Plays a bag written by dairv2x_to_bag on simulated time and shows it in rviz (fixed frame
     world): both LiDAR clouds aligned through tf2, the HD map (latched /map/markers),
     ground-truth boxes, the ego's future path and the tf tree; with perception:=true also both
     sides' perception and the fused queries (launch/perception.launch), shown as boxes.
     roslaunch dh_vlm play_dairv2x.launch bag:=out/demo/example.bag [rate:=1.0] [loop:=false]
       [start:=0] [rviz:=true] [rviz_config:=...] [perception:=false] -->
<launch>
  <arg name="bag" doc="bag written by dairv2x_to_bag (absolute path, or relative to the working directory)"/>
  <arg name="rate" default="1.0" doc="playback rate factor"/>
  <arg name="loop" default="false" doc="restart the bag at its end"/>
  <arg name="start" default="0" doc="seconds into the bag to start at"/>
  <arg name="rviz" default="true" doc="start rviz"/>
  <arg name="rviz_config" default="$(find dh_vlm)/rviz/dh_vlm.rviz"/>
  <arg name="perception" default="false"
       doc="also run perception.launch (both sides' Perception and QueryFusion nodelets)"/>

  <arg name="loop_flag" value="--loop" if="$(arg loop)"/>
  <arg name="loop_flag" value="" unless="$(arg loop)"/>

  <param name="/use_sim_time" value="true"/>

  <node pkg="rosbag" type="play" name="player" output="screen"
        args="--clock --quiet --rate=$(arg rate) --start=$(arg start) $(arg loop_flag) $(arg bag)"/>

  <include if="$(arg perception)" file="$(find dh_vlm)/launch/perception.launch"/>

  <!-- Closing rviz ends the launch (the player keeps the last frame otherwise). -->
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz" required="true" args="-d $(arg rviz_config)"/>
</launch>
