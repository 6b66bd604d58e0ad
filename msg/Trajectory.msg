# Planned ego trajectory: waypoints at fixed time steps, starting dt after header.stamp.

# stamp: sensor time the plan starts from (s); frame_id: frame of the waypoints (vehicle_lidar).
std_msgs/Header header
# Time between consecutive waypoints (s); 0.5 s in the paper's protocol.
float32 dt
# Waypoint positions to drive, waypoint i at header.stamp + (i+1)*dt (m, header frame): the
# model's, the speed-limited ones or the braking fallback's, as plan_kind says.
geometry_msgs/Point[] waypoints
# Heading at each waypoint about +z (rad, header frame); same length as waypoints.
float32[] yaw
# The planner head's own waypoints (m, header frame), whatever the safety check said (what the
# open-loop metrics score).
geometry_msgs/Point[] model_waypoints
# Planning mode.
uint8 MODE_EGO_ONLY=0
uint8 MODE_COOPERATIVE=1
uint8 mode
# Age of the guidance used when planning (s); negative in ego-only mode.
float32 guidance_age
# Sequence number of the guidance used (LatentGuidance.sequence); 0 in ego-only mode.
uint32 guidance_sequence
# Safety check of model_waypoints (cooperative/safety_check.h): the first failed check.
uint8 SAFETY_OK=0
uint8 SAFETY_NON_FINITE=1
uint8 SAFETY_SPEED=2
uint8 SAFETY_ACCELERATION=3
uint8 SAFETY_CURVATURE=4
uint8 SAFETY_COLLISION=5
uint8 safety
# Human-readable reason of the failure (empty when SAFETY_OK), followed by the speed-limited
# plan's when that was computed and failed too.
string safety_reason
# true: waypoints are the braking fallback (plan_kind == PLAN_BRAKING_FALLBACK).
bool fallback
# Whether the fallback itself passes the check (true when no fallback was needed).
bool fallback_safe
# Which trajectory waypoints holds (cooperative/speed_profile.h): the model's (it passed the
# safety check and no lead limited it), the model's path re-timed to keep the time gap to the
# lead object on it (speed-limited; it passed the safety check, whatever `safety` says of the
# model's own), or the braking fallback (neither passed).
uint8 PLAN_MODEL=0
uint8 PLAN_SPEED_LIMITED=1
uint8 PLAN_BRAKING_FALLBACK=2
uint8 plan_kind
# Track id of the lead object that first limited the speed (-1 when none did).
int32 lead_track_id
# Arc length along the path from the ego to that lead's footprint contact, at the step where it
# first limited the speed (m; -1 when none did).
float32 lead_distance
