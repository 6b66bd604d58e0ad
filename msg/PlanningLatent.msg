# The ego model's planning latent handed from the ego VLM to the planner: the state the planner
# head reads (the pass-1 state of the last prompt token when ego-only; cooperative, that plus
# the projected pass-2 state of the planning query; model/ego_model.h), num_tokens = 1.

# stamp: sensor time of the vehicle sweep it was computed from (s); frame_id: vehicle_lidar.
std_msgs/Header header
# Number of latent tokens (count; 1: the planning state).
uint32 num_tokens
# Width of each token (count; the ego LLM width).
uint32 dim
# Row-major [num_tokens, dim] values (unitless).
float32[] data
# Planning mode.
uint8 MODE_EGO_ONLY=0
uint8 MODE_COOPERATIVE=1
uint8 mode
# Why the frame is ego-only: no_guidance, stale, only_newer (guidance_gate.h); empty when cooperative.
string fallback_reason
# Age of the guidance used: this stamp minus its source_stamp (s); negative when none was used.
float32 guidance_age
# Sequence number of the guidance used (LatentGuidance.sequence); 0 when none.
uint32 guidance_sequence
# Ego speed over ground at header.stamp the plan starts from (m/s; the planner's safety check).
float32 ego_speed
