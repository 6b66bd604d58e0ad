# Text-level reasoning and advice T_inf from the infrastructure model, with the
# waypoints it suggests for the ego vehicle.

# stamp: sensor time of the infrastructure frame it describes (s); frame_id: frame of
# suggested_waypoints (world).
std_msgs/Header header
# Sequence number shared with the LatentGuidance of the same frame (count).
uint32 sequence
# Natural-language advice (UTF-8).
string text
# Suggested ego waypoints at suggested_dt steps (m, header frame).
geometry_msgs/Point[] suggested_waypoints
# Time between suggested waypoints (s).
float32 suggested_dt
