<class_libraries>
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
<!-- The cooperative nodelets link the model (libtorch): a library of their own, so that loading
     Perception or QueryFusion does not load libtorch. -->
<library path="lib/libdh_vlm_cooperative_nodelets">
  <class name="dh_vlm/InfraVlm" type="dh_vlm::InfraVlmNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Infrastructure model: fused queries (~fused_queries) + command + ego grounding from tf2 ->
      InfraModel (HLA, temporal window) on 1 in `ratio` infrastructure sweeps, on a worker thread
      (stale inputs dropped) -> ~guidance (dh_vlm/LatentGuidance) and ~advice (dh_vlm/InfraAdvice).
    </description>
  </class>
  <class name="dh_vlm/EgoVlm" type="dh_vlm::EgoVlmNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Ego model: vehicle queries (~queries) + command -> pass 1 -> IDLE with the freshest accepted
      guidance (~guidance; fingerprint, tag and age checked) -> pass 2, or ego-only without it ->
      ~planning_latent (dh_vlm/PlanningLatent) and ~activation_map (nav_msgs/OccupancyGrid).
    </description>
  </class>
  <class name="dh_vlm/Planner" type="dh_vlm::PlannerNodelet" base_class_type="nodelet::Nodelet">
    <description>
      Planner: PlanningLatent + the sweep's vehicle queries -> the ego model's planner head ->
      safety check (kinematic limits, footprint against the perceived boxes at constant velocity;
      braking fallback) -> ~trajectory (dh_vlm/Trajectory), ~path (nav_msgs/Path), ~markers.
    </description>
  </class>
</library>

</class_libraries>
