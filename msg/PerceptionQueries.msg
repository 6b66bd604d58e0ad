# Perception output of one agent (vehicle or infrastructure) for one LiDAR sweep:
# agent queries Q_A and lane queries Q_L. Sent over V2X by the vehicle.

# stamp: sensor time of the sweep (s); frame_id: frame of every pose below
# (vehicle_lidar, infrastructure_lidar, or world after fusion).
std_msgs/Header header
# Who produced the queries.
uint8 SOURCE_VEHICLE=0
uint8 SOURCE_INFRASTRUCTURE=1
uint8 SOURCE_FUSED=2
uint8 source
# Length of every feature vector below (unitless count).
uint32 feature_dim
# Agent queries (boxes + features), header frame.
AgentQuery[] agents
# Lane queries (map polylines + features), header frame.
LaneQuery[] lanes
