<!-- Nodelets of dh_vlm (docs/architecture.md, "Nodelets"): thin shells over the ROS wrappers in
     src/ros, which are thin shells over the core classes. -->
<library path="lib/libdh_vlm_nodelets">
  <class name="dh_vlm/Perception" type="dh_vlm::PerceptionNodelet" base_class_type="nodelet::Nodelet">
    <description>
      One side's perception (private param side: vehicle or infrastructure): LiDAR sweep ->
      detector -> tracker -> agent queries, plus lane queries from the HD map (latched /map or
      a map file), published as dh_vlm/PerceptionQueries on ~queries and boxes with track ids
      on ~markers. Lazy: subscribes the cloud only while an output has a subscriber.
    </description>
  </class>
  <class name="dh_vlm/QueryFusion" type="dh_vlm::QueryFusionNodelet" base_class_type="nodelet::Nodelet">
    <description>
      V2X query fusion: infrastructure queries (~infrastructure_queries) with the latest vehicle
      queries (~vehicle_queries), aligned through tf2 (vehicle_lidar at the vehicle stamp from
      infrastructure_lidar at the infrastructure stamp), matched, fused and complemented;
      publishes ~fused_queries (frame vehicle_lidar at the vehicle stamp) and ~markers coloured
      by source. A missing transform is a throttled warning and a counter.
    </description>
  </class>
  <class name="dh_vlm/V2xChannel" type="dh_vlm::V2xChannelNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Simulated V2X link: relays any message type (topic_tools::ShapeShifter) from ~uplink_in to
      ~uplink_out (vehicle queries to the infrastructure) and ~downlink_in to ~downlink_out
      (guidance to the vehicle) with configurable loss (optionally bursty), latency, jitter,
      bandwidth and queue bound, adjustable at run time with dynamic_reconfigure; counts the
      serialised bytes into bits per second (~stats, /diagnostics).
    </description>
  </class>
</library>
