# Perception output of one agent (vehicle or infrastructure) for one LiDAR sweep: agent
# queries Q_A and lane queries Q_L; or the fused set of both sides (QueryFusion). Sent over
# V2X by the vehicle.

# stamp: sensor time of the sweep (s; on fused queries the vehicle sweep time, or the
# infrastructure sweep time when no vehicle queries were recent enough); frame_id: frame
# of every pose below (vehicle_lidar or infrastructure_lidar for one side; vehicle_lidar at
# the vehicle stamp after fusion: ego-centric).
std_msgs/Header header
# Time the agent boxes hold for (s): header.stamp for one side; the fusion time after fusion
# (the boxes of both sides moved there with their velocities).
time boxes_stamp
# Sensor time of the infrastructure sweep in these queries (s): header.stamp on infrastructure
# queries, the fused infrastructure sweep's on fused ones (the stamp the infrastructure model's
# guidance names as its source_stamp), zero on vehicle queries.
time infrastructure_stamp
# Who produced the queries.
uint8 SOURCE_VEHICLE=0
uint8 SOURCE_INFRASTRUCTURE=1
uint8 SOURCE_FUSED=2
uint8 source
# Over-ground velocity of the producing sensor at header.stamp (m/s, header frame axes): the
# ego's on vehicle and fused queries, zero for the roadside LiDAR. A side's agent velocities
# are relative to it; fused agent velocities are over ground.
geometry_msgs/Vector3 sensor_velocity
# Whether sensor_velocity was measured (true) or is unknown (false): the first sweep of a
# vehicle stream has no earlier pose to difference, so its velocity is unknown and reads zero.
# Always true for the roadside LiDAR (fixed, zero by definition) and for fused queries whose
# vehicle queries had it.
bool sensor_velocity_known
# Length of every agent feature (unitless count): 32 (agent_query.h kAgentFeatureDim) for one
# side, 68 (query_fusion.h kFusedFeatureDim) after fusion.
uint32 agent_feature_dim
# Length of every lane feature (unitless count): 32 (lane_query.h kLaneFeatureDim).
uint32 lane_feature_dim
# Agent queries (boxes + features), header frame.
AgentQuery[] agents
# Lane queries (map polylines + features), header frame.
LaneQuery[] lanes
