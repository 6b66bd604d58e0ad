<?xml version="1.0"?>
<!-- The cooperative pipeline over a converted DAIR-V2X / V2X-Seq-SPD (or generated) bag, in two
     nodelet managers (two processes, as on two machines):
       infrastructure_manager: Perception (infrastructure), QueryFusion, InfraVlm
       vehicle_manager:        Perception (vehicle), EgoVlm, Planner
     perception.launch supplies both managers and the perception / fusion nodelets; this file
     adds the models and the planner to them, plays the bag on simulated time and starts rviz.
     Parameters: config/perception.yaml and config/cooperative.yaml. The Planner and EgoVlm are
     lazy: they run while something subscribes the planner's outputs (rviz, the recorder, a
     controller); InfraVlm runs from start-up (include/dh_vlm/ros/infra_vlm_ros.h says why). The
     first model nodelet loaded into each manager sets that process's compute threads.
     roslaunch dh_vlm cooperative_pipeline.launch bag:=FILE [rviz:=true] [rate:=1] [ratio:=5]
       [loss:=0] [latency:=0.05] [models:=DIR (holding infra-tiny/ and ego-tiny/)]
       [infra_model:=DIR] [ego_model:=DIR] [record:=FILE] [start_delay:=3] -->
<launch>
  <arg name="bag" doc="bag written by dairv2x_to_bag"/>
  <arg name="rviz" default="true"/>
  <arg name="rviz_config" default="$(find dh_vlm)/rviz/cooperative.rviz"/>
  <arg name="rate" default="1.0" doc="rosbag play rate"/>
  <arg name="ratio" default="5" doc="guidance on 1 in RATIO infrastructure sweeps"/>
  <arg name="loss" default="0.0" doc="V2X packet loss probability (0..1)"/>
  <arg name="latency" default="0.05" doc="V2X one-way latency (s)"/>
  <arg name="max_guidance_age" default="0.5" doc="older guidance is not fused (s)"/>
  <arg name="models" default="" doc="folder with infra-tiny/ and ego-tiny/; empty: the shipped models"/>
  <arg name="infra_model" default="$(eval '' if arg('models') == '' else arg('models') + '/infra-tiny')"/>
  <arg name="ego_model" default="$(eval '' if arg('models') == '' else arg('models') + '/ego-tiny')"/>
  <arg name="record" default="" doc="also record the pipeline's outputs into this bag"/>
  <arg name="start_delay" default="3" doc="seconds rosbag play waits after advertising (the models load)"/>
  <arg name="loop" default="false"/>
  <arg name="config" default="$(find dh_vlm)/config/cooperative.yaml"/>
  <arg name="manager_output" default="screen"/>

  <arg name="loop_flag" value="--loop" if="$(arg loop)"/>
  <arg name="loop_flag" value="" unless="$(arg loop)"/>

  <param name="/use_sim_time" value="true"/>
  <!-- The engine's kernels run on OpenMP threads; OpenBLAS's own pool would take the same cores
       (dh_vlm/nn/runtime.h). -->
  <env name="OPENBLAS_NUM_THREADS" value="1"/>

  <!-- Both managers, perception, fusion and the V2X channel (v2x_channel.launch: vehicle queries
       up to QueryFusion, /v2x/guidance down to /vehicle/v2x/guidance). -->
  <include file="$(find dh_vlm)/launch/perception.launch">
    <arg name="manager_output" value="$(arg manager_output)"/>
    <arg name="v2x" value="true"/>
    <!-- The vehicle outlives the roadside unit: it then plans ego-only. -->
    <arg name="infrastructure_required" value="false"/>
  </include>
  <param name="v2x_channel/loss" type="double" value="$(arg loss)"/>
  <param name="v2x_channel/latency" type="double" value="$(arg latency)"/>

  <rosparam command="load" file="$(arg config)"/>
  <param name="infra_vlm/model" value="$(arg infra_model)"/>
  <param name="infra_vlm/ratio" value="$(arg ratio)"/>
  <param name="ego_vlm/model" value="$(arg ego_model)"/>
  <param name="ego_vlm/max_guidance_age" value="$(arg max_guidance_age)"/>
  <param name="planner/model" value="$(arg ego_model)"/>

  <!-- Roadside unit. -->
  <node pkg="nodelet" type="nodelet" name="infra_vlm" required="false"
        args="load dh_vlm/InfraVlm infrastructure_manager" output="screen">
    <remap from="~fused_queries" to="/infrastructure/fused_queries"/>
    <remap from="~infrastructure_queries" to="/infrastructure/perception/queries"/>
    <remap from="~command" to="/vehicle/command"/>
    <remap from="~guidance" to="/v2x/guidance"/>
    <remap from="~advice" to="/infrastructure/advice"/>
    <remap from="~advice_markers" to="/infrastructure/advice/markers"/>
  </node>

  <!-- Vehicle. -->
  <node pkg="nodelet" type="nodelet" name="ego_vlm" required="true"
        args="load dh_vlm/EgoVlm vehicle_manager" output="screen">
    <remap from="~queries" to="/vehicle/perception/queries"/>
    <remap from="~command" to="/vehicle/command"/>
    <remap from="~guidance" to="/vehicle/v2x/guidance"/>
    <remap from="~planning_latent" to="/vehicle/planning_latent"/>
    <remap from="~activation_map" to="/vehicle/activation_map"/>
  </node>
  <node pkg="nodelet" type="nodelet" name="planner" required="true"
        args="load dh_vlm/Planner vehicle_manager" output="screen">
    <remap from="~planning_latent" to="/vehicle/planning_latent"/>
    <remap from="~queries" to="/vehicle/perception/queries"/>
    <remap from="~trajectory" to="/vehicle/trajectory"/>
    <remap from="~path" to="/vehicle/planned_path"/>
    <remap from="~markers" to="/vehicle/planning/markers"/>
  </node>


  <node pkg="rosbag" type="play" name="player" output="screen"
        args="--clock --quiet --rate=$(arg rate) --delay=$(arg start_delay) $(arg loop_flag) $(arg bag)"/>

  <node if="$(eval arg('record') != '')" pkg="rosbag" type="record" name="recorder"
        args="-O $(arg record) /vehicle/trajectory /vehicle/planning_latent /vehicle/perception/queries /v2x/guidance /vehicle/v2x/guidance /infrastructure/advice /diagnostics"/>

  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz" required="true" args="-d $(arg rviz_config)"/>
</launch>
