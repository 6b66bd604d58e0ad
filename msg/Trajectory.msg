# Planned ego trajectory: waypoints at fixed time steps, starting dt after header.stamp.

# stamp: sensor time the plan starts from (s); frame_id: frame of the waypoints (vehicle_lidar).
std_msgs/Header header
# Time between consecutive waypoints (s); 0.5 s in the paper's protocol.
float32 dt
# Waypoint positions, waypoint i at header.stamp + (i+1)*dt (m, header frame).
geometry_msgs/Point[] waypoints
# Heading at each waypoint about +z (rad, header frame); same length as waypoints.
float32[] yaw
# Planning mode.
uint8 MODE_EGO_ONLY=0
uint8 MODE_COOPERATIVE=1
uint8 mode
# Age of the guidance used when planning (s); negative in ego-only mode.
float32 guidance_age
# Sequence number of the guidance used (LatentGuidance.sequence); 0 in ego-only mode.
uint32 guidance_sequence
