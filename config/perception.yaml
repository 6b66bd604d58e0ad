# Parameters of the perception and fusion nodelets (launch/perception.launch loads this file at
# the root namespace, so each top-level key is one nodelet's private namespace). Every key
# listed here is required: a nodelet started without it refuses to start, naming it. Units: m,
# s, deg as the names say; frames as in docs/architecture.md.
#
# Core tuning (optional, per Perception nodelet; without a key the core default of
# perception::SidePerceptionConfig holds, so that detector tuning has one home, the core):
#   detector/roi/{x,y,z}_{min,max}, detector/roi/exclude_{x,y}_{min,max}, detector/voxel_size,
#   detector/cluster_tolerance, detector/min_cluster_points, detector/max_cluster_points,
#   detector/ground/{cell_size,global_slope_deg,local_slope_deg,non_ground_height},
#   tracker/{vehicle,large_vehicle,pedestrian,rider,static}_gate, tracker/min_hits,
#   tracker/max_unseen_s, include_coasting, track_in_map_frame (default true: tracks kept in
#   map_frame so that the ego's motion stays out of them). The background keys below are
#   optional as well.

perception_vehicle:
  side: vehicle                      # vehicle | infrastructure
  input_topic: /vehicle/lidar/points # sensor_msgs/PointCloud2
  target_frame: ""                   # frame of the queries; "" = the cloud's own (vehicle_lidar)
  map_frame: world                   # frame of the HD map; the tracks are kept in it too
  map_source: topic                  # topic (latched dh_vlm/HdMap) | file (maps/{location}.json) | none
  map_topic: /map
  map_file: ""                       # with map_source file
  queue_size: 2                      # cloud and output queues (messages)
  tf_timeout: 0.1                    # wait for the sweep's pose in map_frame (s)
  lanes:
    radius: 60.0                     # lanes whose nearest point is within this of the sensor (m)
    sensor_height: 1.95              # the road lies this far below the roof LiDAR (m)
    max_elements: 0                  # at most this many lanes, nearest first; 0: all

perception_infrastructure:
  side: infrastructure
  input_topic: /infrastructure/lidar/points
  target_frame: ""                   # infrastructure_lidar
  map_frame: world
  map_source: topic
  map_topic: /map
  map_file: ""
  queue_size: 2
  tf_timeout: 0.1
  lanes:
    radius: 60.0
    sensor_height: 1.7               # the level virtual-LiDAR frame is ~1.7 m above the road (m)
    max_elements: 0
  # Static background of the fixed roadside LiDAR (perception::BackgroundModel), removed before
  # clustering (optional keys; these are the defaults). A file from build_background is used
  # once its sensor pose matches tf (world <- infrastructure_lidar) at the first sweep; a file
  # that fails to load or whose pose differs is dropped with an error log naming the file and
  # field, and the background is learned online instead.
  # Off by default: learned online from the start it takes road users that stand still through
  # a short replay (the 3 s generated SPD sequences) for background; turn on for real roadside
  # data (DAIR-V2X-C: 141 -> 61 roadside detections per sweep online, 29 from a file).
  background: false                  # true: remove the learned background
  background_file: ""                # "" = learn online from the first sweep
  background_update: true            # keep learning while running (false: use the file as is)
  background_learning_rate: 0.000333 # floor of the per-sweep rate: ~1/3000 sweeps = 300 s memory at 10 Hz
  background_intersection: ""        # refuse a file built for another intersection ("" = any)
  background_pose_tolerance: 1.0     # largest sensor-pose difference from the file's (m) ...
  background_pose_tolerance_deg: 1.0 # ... and (deg)

query_fusion:
  fixed_frame: world                 # frame through which vehicle_lidar <- infrastructure_lidar is looked up
  vehicle_frame: vehicle_lidar       # output frame, at the vehicle stamp (ego-centric)
  queue_size: 10                     # infrastructure messages waiting for tf (messages)
  max_vehicle_age_s: 0.5             # older vehicle queries are not fused (infrastructure-only output)
  fusion_time: vehicle               # boxes at the vehicle stamp | infrastructure stamp
  # Core fusion tuning (fusion::FusionConfig; these are its defaults).
  fusion:
    vehicle_gate: 1.0
    large_vehicle_gate: 1.0
    pedestrian_gate: 1.5
    rider_gate: 1.0
    static_gate: 1.0
    min_gate: 0.5
    require_same_group: true
    max_transform_age_s: 0.1
    max_compensation_s: 1.0
    ego_length: 4.084
    ego_width: 1.85
    ego_center_x: 0.0
    ego_margin: 0.5
    infrastructure_id_offset: 1000000
