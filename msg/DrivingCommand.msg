# High-level route command for the ego vehicle, derived from the route (or, in the
# data sets, from the ego's future trajectory).

# stamp: time the command applies from (s); frame_id: vehicle_lidar.
std_msgs/Header header
uint8 LEFT=0
uint8 STRAIGHT=1
uint8 RIGHT=2
# One of LEFT, STRAIGHT, RIGHT.
uint8 command
# Ego speed along its heading (m/s).
float32 ego_speed
