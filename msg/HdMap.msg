# The HD map of one intersection (V2X-Seq-SPD maps/{location}.json), as dairv2x_to_bag writes
# it on the latched /map topic so that a replayed bag needs no data set folder. Perception
# builds lane queries from it (include/dh_vlm/perception/lane_query.h).

# stamp: time the map was published (s; the bag's first sensor time); frame_id: frame of every
# point below (world, the DAIR-V2X map / world frame: x east, y north, metres).
std_msgs/Header header
# Map name, the file stem of maps/{location}.json (e.g. yizhuang06).
string location
# Lanes ("LANE"), sorted by id.
MapLane[] lanes
# Stop lines ("STOPLINE", key centerline), sorted by id.
MapPolygon[] stop_lines
# Crosswalks ("CROSSWALK", key polygon), sorted by id.
MapPolygon[] crosswalks
# Junctions ("JUNCTION", key polygon), sorted by id.
MapPolygon[] junctions
