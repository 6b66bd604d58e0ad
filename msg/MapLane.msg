# One lane of an HD map (V2X-Seq-SPD maps/{location}.json LANE element). Points are in the
# frame named by the enclosing HdMap header.frame_id (world); the map is 2-D, z = 0.

# Lane id, the map's LANE key (unique within the map).
string id
# Lane type as in the map (CITY_DRIVING, BIKING, LEFT_TURN_WAITING_ZONE, ...; empty when absent).
string lane_type
# Turn direction as in the map (NO_TURN, LEFT, RIGHT, U_TURN; empty when absent).
string turn_direction
# The lane lies in a junction (map is_intersection).
bool is_intersection
# The lane is controlled by a signal or sign (map has_traffic_control).
bool has_traffic_control
# Centre line, ordered along the driving direction (m, header frame; z = 0).
geometry_msgs/Point[] centerline
# Left and right boundaries, ordered along the driving direction (m, header frame; z = 0).
geometry_msgs/Point[] left_boundary
geometry_msgs/Point[] right_boundary
# Ids of the lanes this one continues from / into (map LANE keys).
string[] predecessors
string[] successors
# Ids of the left and right neighbour lanes (map LANE keys; empty when absent).
string l_neighbor_id
string r_neighbor_id
