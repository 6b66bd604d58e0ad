# The ego model's planning latent (pass-2 states, or pass-1 when no fresh guidance)
# handed from the ego VLM to the planner.

# stamp: sensor time of the vehicle sweep it was computed from (s); frame_id: vehicle_lidar.
std_msgs/Header header
# Number of latent tokens (count).
uint32 num_tokens
# Width of each token (count).
uint32 dim
# Row-major [num_tokens, dim] values (unitless).
float32[] data
# Whether infrastructure guidance was fused (true: cooperative pass 2; false: ego-only pass 1).
bool cooperative
# Age of the guidance used at the time of fusion (s); negative when none was used.
float32 guidance_age
# Sequence number of the guidance used (LatentGuidance.sequence); 0 when none.
uint32 guidance_sequence
