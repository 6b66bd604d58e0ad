# Text-level reasoning and advice T_inf from the infrastructure model, with the
# waypoints it suggests for the ego vehicle.

# stamp: the vehicle sweep time the fused scene (and so the waypoints) is ego-centric at (s;
# the fused queries' header.stamp); frame_id: vehicle_lidar (at that stamp).
std_msgs/Header header
# Sensor time of the infrastructure sweep the advice describes (s; as LatentGuidance.source_stamp).
time source_stamp
# Sequence number shared with the LatentGuidance of the same frame (count).
uint32 sequence
# Natural-language advice (UTF-8); the raw generated text when it did not parse.
string text
# Whether the generated text parsed (model/infra_advice.h); when false suggested_waypoints is
# empty and parse_error says why.
bool parsed
string parse_error
# Suggested ego waypoints at suggested_dt steps, waypoint i at header.stamp + (i+1)*dt
# (m, header frame: vehicle_lidar at header.stamp).
geometry_msgs/Point[] suggested_waypoints
# Time between suggested waypoints (s).
float32 suggested_dt
