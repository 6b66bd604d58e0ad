# One perceived agent (a 3D box with a learned feature), as produced by perception
# and fused across vehicle and infrastructure. Pose fields are in the frame named
# by the enclosing PerceptionQueries header.frame_id.

# Track id, stable across frames of one source (-1 when the source does not track).
int32 track_id
# Source of the query after fusion.
uint8 SOURCE_VEHICLE=0
uint8 SOURCE_INFRASTRUCTURE=1
uint8 SOURCE_FUSED=2
uint8 source
# Object class, DAIR-V2X spelling (Car, Truck, Van, Bus, Pedestrian, Cyclist, ...).
string category
# Detection confidence in [0, 1] (unitless).
float32 score
# Box centre (m, header frame).
geometry_msgs/Point center
# Box length along the heading, width, height (m).
float32 length
float32 width
float32 height
# Heading about +z, 0 along +x of the header frame (rad).
float32 yaw
# Velocity of the box centre (m/s, header frame axes): relative to the producing sensor on one
# side's queries (over ground = velocity + PerceptionQueries.sensor_velocity), over ground on
# fused ones.
geometry_msgs/Vector3 velocity
# Query feature (unitless; layout of agent_query.h on a side's queries, of query_fusion.h on
# fused ones; length = PerceptionQueries.agent_feature_dim).
float32[] feature
