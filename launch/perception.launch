<?xml version="1.0"?>
<!-- Perception of both sides and the V2X query fusion, in two nodelet managers as on two
     machines: infrastructure_manager runs the roadside Perception and QueryFusion (zero-copy
     between them), vehicle_manager the vehicle's Perception. Parameters: config/perception.yaml.
     Needs a clock and tf (play_dairv2x.launch perception:=true, or a live system).
     Every nodelet is lazy: nothing runs until someone subscribes an output (rviz, the VLMs).
     With v2x:=true (default) the vehicle's queries reach QueryFusion over the simulated V2X
     link (launch/v2x_channel.launch: /vehicle/perception/queries -> /infrastructure/vehicle_queries,
     its latency and loss); v2x:=false feeds them directly.
     roslaunch dh_vlm perception.launch [config:=FILE] [map_source:=topic|file|none] [map_file:=FILE]
                                        [v2x:=true|false] [v2x_config:=FILE] -->
<launch>
  <arg name="config" default="$(find dh_vlm)/config/perception.yaml" doc="nodelet parameters"/>
  <arg name="map_source" default="topic" doc="topic (latched /map from the bag), file (map_file) or none"/>
  <arg name="map_file" default="" doc="maps/{location}.json with map_source:=file"/>
  <arg name="manager_output" default="screen"/>
  <arg name="v2x" default="true" doc="carry the vehicle queries over the V2X channel"/>
  <arg name="infrastructure_required" default="true"
       doc="false: the launch goes on when the roadside manager dies (the vehicle plans ego-only)"/>
  <arg name="v2x_config" default="$(find dh_vlm)/config/v2x_channel.yaml" doc="V2X channel parameters"/>

  <rosparam command="load" file="$(arg config)"/>
  <param name="perception_vehicle/map_source" value="$(arg map_source)"/>
  <param name="perception_vehicle/map_file" value="$(arg map_file)"/>
  <param name="perception_infrastructure/map_source" value="$(arg map_source)"/>
  <param name="perception_infrastructure/map_file" value="$(arg map_file)"/>

  <!-- Roadside unit. -->
  <node pkg="nodelet" type="nodelet" name="infrastructure_manager" args="manager" output="$(arg manager_output)"
        required="$(arg infrastructure_required)"/>
  <node pkg="nodelet" type="nodelet" name="perception_infrastructure" required="$(arg infrastructure_required)"
        args="load dh_vlm/Perception infrastructure_manager" output="screen">
    <remap from="~queries" to="/infrastructure/perception/queries"/>
    <remap from="~markers" to="/infrastructure/perception/markers"/>
  </node>
  <node pkg="nodelet" type="nodelet" name="query_fusion" required="$(arg infrastructure_required)"
        args="load dh_vlm/QueryFusion infrastructure_manager" output="screen">
    <remap from="~infrastructure_queries" to="/infrastructure/perception/queries"/>
    <!-- Over the V2X link (v2x:=true), else the vehicle's topic directly. -->
    <remap from="~vehicle_queries"
           to="$(eval '/infrastructure/vehicle_queries' if arg('v2x') else '/vehicle/perception/queries')"/>
    <remap from="~fused_queries" to="/infrastructure/fused_queries"/>
    <remap from="~markers" to="/infrastructure/fused_queries/markers"/>
  </node>

  <!-- Vehicle. -->
  <node pkg="nodelet" type="nodelet" name="vehicle_manager" args="manager" output="$(arg manager_output)"
        required="true"/>
  <node pkg="nodelet" type="nodelet" name="perception_vehicle" required="true"
        args="load dh_vlm/Perception vehicle_manager" output="screen">
    <remap from="~queries" to="/vehicle/perception/queries"/>
    <remap from="~markers" to="/vehicle/perception/markers"/>
  </node>

  <!-- The air between them. -->
  <include if="$(arg v2x)" file="$(find dh_vlm)/launch/v2x_channel.launch">
    <arg name="config" value="$(arg v2x_config)"/>
    <arg name="manager_output" value="$(arg manager_output)"/>
  </include>
</launch>
