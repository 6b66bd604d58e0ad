# Compact latent guidance z_inf sent by the infrastructure over V2X (paper §3.2).
# Its serialized size is what the communication cost (bits per second) counts.

# stamp: time the guidance was published (s); frame_id: infrastructure_lidar
# (the latent is not spatial, the frame names the producer). Both are authenticated; seq is not.
std_msgs/Header header
# Monotonic sequence number of the guidance stream (count); receivers accept each once.
uint32 sequence
# Sensor stamp of the infrastructure frame the guidance describes (s).
time source_stamp
# Fingerprint of the producing model (architecture, weights, HLA config); the
# receiver rejects guidance whose fingerprint it was not trained with.
string model_fingerprint
# Indices of the transformer layers HLA aggregated (0-based layer index).
uint16[] layer_indices
# Number of latent values carried: M vectors of width H give M * H (count).
uint32 dim
# Payload encoding.
uint8 ENCODING_FLOAT32=0
uint8 ENCODING_FLOAT16=1
uint8 ENCODING_INT8=2
uint8 encoding
# Dequantisation scale for ENCODING_INT8 with M = 1: value = scale * int8 (unitless); for
# M > 1 the M per-vector scales lead the payload and this is 0; 1 for the float encodings.
float32 scale
# Little-endian latent values, dim elements in the given encoding, vector after vector; for
# ENCODING_INT8 with M > 1 preceded by M float32 scales (bytes). Layout: model/guidance_codec.h.
uint8[] payload
# Authentication tag: HMAC-SHA256 with the shared V2X key over header.stamp,
# header.frame_id and every field above, in this order (canonical bytes:
# model/guidance_codec.h); exactly 32 bytes (the receiver refuses another length). Receivers
# drop mismatches and replays (sequence window, source_stamp horizon).
uint8[] auth_tag
