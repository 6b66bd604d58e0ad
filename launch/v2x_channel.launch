<?xml version="1.0"?>
<!-- The simulated V2X link between the vehicle and the roadside unit: dh_vlm/V2xChannel in its
     own nodelet manager (the air between the two machines), carrying
       /vehicle/perception/queries -> /infrastructure/vehicle_queries   (uplink)
       /v2x/guidance               -> /vehicle/v2x/guidance             (downlink)
     with the latency, jitter, loss and bandwidth of config/v2x_channel.yaml; statistics on
     /v2x_channel/stats and /diagnostics; loss and latency adjustable at run time with
     rqt_reconfigure (/v2x_channel). Empty overrides keep the config's values.
     roslaunch dh_vlm v2x_channel.launch [loss:=P] [latency:=S] [jitter:=S] [bandwidth:=BPS] -->
<launch>
  <arg name="config" default="$(find dh_vlm)/config/v2x_channel.yaml" doc="channel parameters"/>
  <arg name="loss" default="" doc="override: drop probability 0..1"/>
  <arg name="latency" default="" doc="override: one-way latency (s)"/>
  <arg name="jitter" default="" doc="override: jitter (s)"/>
  <arg name="bandwidth" default="" doc="override: bit/s per direction, 0 unlimited"/>
  <arg name="manager" default="v2x_manager" doc="nodelet manager (started here when start_manager)"/>
  <arg name="start_manager" default="true"/>
  <arg name="manager_output" default="screen"/>

  <rosparam command="load" file="$(arg config)"/>
  <param if="$(eval arg('loss') != '')" name="v2x_channel/loss" type="double" value="$(arg loss)"/>
  <param if="$(eval arg('latency') != '')" name="v2x_channel/latency" type="double" value="$(arg latency)"/>
  <param if="$(eval arg('jitter') != '')" name="v2x_channel/jitter" type="double" value="$(arg jitter)"/>
  <param if="$(eval arg('bandwidth') != '')" name="v2x_channel/bandwidth_bps" type="double" value="$(arg bandwidth)"/>

  <node if="$(arg start_manager)" pkg="nodelet" type="nodelet" name="$(arg manager)" args="manager"
        output="$(arg manager_output)" required="true"/>
  <node pkg="nodelet" type="nodelet" name="v2x_channel" required="true"
        args="load dh_vlm/V2xChannel $(arg manager)" output="screen">
    <remap from="~uplink_in" to="/vehicle/perception/queries"/>
    <remap from="~uplink_out" to="/infrastructure/vehicle_queries"/>
    <remap from="~downlink_in" to="/v2x/guidance"/>
    <remap from="~downlink_out" to="/vehicle/v2x/guidance"/>
  </node>
</launch>
