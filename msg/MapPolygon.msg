# A junction or crosswalk polygon, or a stop line, of an HD map. Points are in the frame named
# by the enclosing HdMap header.frame_id (world); the map is 2-D, z = 0.

# Element id, the map's JUNCTION / CROSSWALK / STOPLINE key.
string id
# Polygon vertices in order, not closed (junction, crosswalk), or the polyline of a stop line
# (m, header frame; z = 0).
geometry_msgs/Point[] points
