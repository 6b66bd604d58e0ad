# Parameters of the perception and fusion nodelets (launch/perception.launch loads this file at
# the root namespace, so each top-level key is one nodelet's private namespace). The keys
# listed here are required, except the `lanes:` and `fusion:` blocks (optional core tuning,
# below): a nodelet started without a required key, or with a value of the wrong type or out
# of range, refuses to start, naming it. map_topic is required only with map_source topic,
# map_file only with map_source file (perception.launch always sets map_source and map_file
# from its arguments). Units: m, s, deg as the names say; frames as in docs/architecture.md;
# the nodelets: docs/perception.md.
#
# Core tuning (optional; without a key the core default holds, so that tuning has one home,
# the core). Per Perception nodelet (perception::SidePerceptionConfig::defaults(side)):
#   lanes/{radius (60 m), sensor_height (unset: the map plane at world z 0), max_elements (0: all)},
#   detector/roi/{x,y,z}_{min,max}, detector/roi/exclude_{x,y}_{min,max}, detector/voxel_size,
#   detector/cluster_tolerance, detector/min_cluster_points, detector/max_cluster_points,
#   detector/ground/{cell_size,global_slope_deg,local_slope_deg,non_ground_height},
#   detector/classifier_file ("" = models/perception/cluster_classifier.json),
#   detector/duplicate_margin (vehicle fragments; the roadside default -1 keeps all),
#   tracker/{vehicle,large_vehicle,pedestrian,rider,static}_gate, tracker/min_hits,
#   tracker/max_unseen_s, tracker/instant_confirm_score, include_coasting, track_in_map_frame
#   (default true: tracks kept in map_frame so that the ego's motion stays out of them).
# The cluster classifier and the score thresholds are listed below with their core defaults
# (SidePerceptionConfig::defaults): detector/classifier model | size_rules (the size rule
# before the learned model), detector/min_detection_score (clusters the model scores below are
# no detection), tracker/confirm_score (tracks below it are never confirmed nor output).
# The background keys of perception_infrastructure below are optional as well.
# Per QueryFusion: fusion/* (fusion::FusionConfig; the values below are its defaults).

perception_vehicle:
  side: vehicle                      # vehicle | infrastructure
  input_topic: /vehicle/lidar/points # sensor_msgs/PointCloud2
  target_frame: ""                   # frame of the queries (the cloud is moved there by tf); "" = the cloud's own (vehicle_lidar)
  map_frame: world                   # frame of the HD map; the tracks are kept in it too
  map_source: topic                  # topic (latched dh_vlm/HdMap) | file (maps/{location}.json) | none
  map_topic: /map                    # with map_source topic (subscribed at start-up)
  map_file: ""                       # with map_source file (read at start-up; unreadable: refused)
  queue_size: 2                      # >= 1: cloud and output queues (messages)
  tf_timeout: 0.1                    # >= 0: wait for the sweep's pose in map_frame (and in target_frame) (s)
  lanes:                             # optional (core defaults: radius 60, sensor_height unset, max_elements 0)
    radius: 60.0                     # lanes whose nearest point is within this of the sensor (m)
    sensor_height: 1.95              # the road lies this far below the roof LiDAR (m)
    max_elements: 0                  # at most this many lanes, nearest first; 0: all
  detector:
    classifier: model                # learned cluster classifier | size_rules
    min_detection_score: 0.3         # 1 - P(clutter) below this: no detection
  tracker:
    confirm_score: 0.7               # agents are confirmed tracks at or above this score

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
  detector:
    classifier: model
    min_detection_score: 0.3
  tracker:
    confirm_score: 0.7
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
  queue_size: 10                     # >= 1: subscriber and output queues; infrastructure messages waiting for tf (messages)
  max_vehicle_age_s: 0.5             # >= 0: older vehicle queries are not fused (infrastructure-only output)
  fusion_time: vehicle               # boxes at the vehicle stamp | infrastructure stamp
  # Core fusion tuning, optional (fusion::FusionConfig; these are its defaults).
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
