# Periodic statistics of the V2X channel (dh_vlm/V2xChannel on ~stats).

# stamp: time of the report (s); frame_id: empty (not spatial).
std_msgs/Header header
# Window of the bits-per-second and latency figures (s).
float64 window_s
# The settings in force (both directions): loss probability (0..1), latency and jitter (s),
# bandwidth (bit/s, 0: unlimited).
float64 loss
float64 latency
float64 jitter
float64 bandwidth_bps
# vehicle -> infrastructure (perception queries) and infrastructure -> vehicle (guidance).
V2xLinkStats uplink
V2xLinkStats downlink
