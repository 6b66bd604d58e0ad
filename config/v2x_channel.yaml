# Parameters of the dh_vlm/V2xChannel nodelet (launch/v2x_channel.launch loads this file at the
# root namespace: the key is the nodelet's private namespace). Every key is required except the
# burst_* ones (defaults: burst_enter 0, burst_exit 1, burst_loss 1: no bursts); a missing key,
# a wrong type or a value outside the ranges of cfg/V2xChannel.cfg refuses the load, naming it.
# loss, latency, jitter, bandwidth_bps, queue_limit_bytes, reorder and burst_* can change at
# run time (rqt_reconfigure, cfg/V2xChannel.cfg); the rest is read once. Times are wall-clock
# (steady) seconds. The nodelet: docs/pipeline.md.
v2x_channel:
  loss: 0.0                  # drop probability per message, 0..1
  latency: 0.05              # one-way delay after transmission (s)
  jitter: 0.0                # uniform delay jitter, +- this (s)
  bandwidth_bps: 0.0         # link rate per direction (bit/s); 0: unlimited
  queue_limit_bytes: 1000000 # transmit queue bound with a bandwidth limit (bytes); 0: unbounded
  reorder: false             # let jitter reorder messages (false: FIFO)
  burst_enter: 0.0           # Gilbert-Elliott p(good -> bad) per message; 0: independent losses
  burst_exit: 1.0            # p(bad -> good) per message
  burst_loss: 1.0            # drop probability in the bad state
  # Types of the two directions: a known one (dh_vlm/PerceptionQueries, dh_vlm/LatentGuidance,
  # std_msgs/String) makes the direction lazy (its input is subscribed only while its output
  # has a subscriber); "" carries any type, subscribed from the start (the output takes the
  # first message's type); another name refuses the load.
  uplink_type: dh_vlm/PerceptionQueries   # /vehicle/perception/queries -> /infrastructure/vehicle_queries
  downlink_type: dh_vlm/LatentGuidance    # /v2x/guidance -> /vehicle/v2x/guidance
  seed: 1                    # uplink seed; the downlink uses seed + 1
  queue_size: 10             # >= 1: subscriber and publisher queues (messages)
  stats_window: 1.0          # > 0: window of the bits-per-second and latency figures (s)
  stats_period: 1.0          # > 0: ~stats and /diagnostics period (s)
