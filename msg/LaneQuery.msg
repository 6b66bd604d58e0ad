# One lane from the HD map near the agent, as a polyline query (perception/lane_query.h).
# Points are in the frame named by the enclosing PerceptionQueries header.frame_id.

# Lane id as in the HD map (maps/{location}.json LANE key); fusion de-duplicates by it.
string lane_id
# Lane type from the map (e.g. CITY_DRIVING, BIKING, LEFT_TURN_WAITING_ZONE; empty when absent).
string lane_type
# Turn direction from the map (NO_TURN, LEFT, RIGHT, U_TURN; empty when absent).
string turn_direction
# The lane lies in a junction (map is_intersection).
bool is_intersection
# The lane has traffic control (map has_traffic_control).
bool has_traffic_control
# Centreline points at equal arc-length spacing, ordered along the driving direction
# (m, header frame; on the map plane below the sensor).
geometry_msgs/Point[] centerline
# Arc length of the map centreline (m; frame-independent).
float32 length
# BEV distance from the producing sensor to the nearest centreline point at selection (m).
float32 distance
# Lane query feature (unitless; layout of lane_query.h; length = PerceptionQueries.lane_feature_dim).
float32[] feature
