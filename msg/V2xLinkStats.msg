# Counters and rates of one direction of the V2X channel (dh_vlm/V2xChannel), since start-up.

# Input and output topics (resolved names).
string input_topic
string output_topic
# Messages received on the input, delivered on the output, lost on the air, dropped because
# the transmit queue was full, and waiting for delivery now (count).
uint64 messages_in
uint64 messages_out
uint64 messages_lost
uint64 messages_queue_dropped
uint32 messages_pending
# Serialized bytes (ros::serialization length of each message) received and delivered (bytes).
uint64 bytes_in
uint64 bytes_out
# Bits per second received on the input over the last window_s, and since the first
# message (bit/s); the same for the delivered side.
float64 bits_per_second_in
float64 bits_per_second_in_overall
float64 bits_per_second_out
float64 bits_per_second_out_overall
# Measured delay input -> output of the messages delivered in the last window (s; 0 without any):
# mean and maximum.
float64 latency_mean
float64 latency_max
