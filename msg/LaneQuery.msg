# One lane from the HD map near the agent, as a polyline query.
# Points are in the frame named by the enclosing PerceptionQueries header.frame_id.

# Lane id as in the HD map (maps/{location}.json LANE key).
string lane_id
# Lane type from the map (e.g. CITY_DRIVING, BIKING, LEFT_TURN_WAITING_ZONE).
string lane_type
# Centreline points, ordered along the driving direction (m, header frame; z = 0 on the map plane).
geometry_msgs/Point[] centerline
# Learned query feature (unitless; length = PerceptionQueries.feature_dim).
float32[] feature
