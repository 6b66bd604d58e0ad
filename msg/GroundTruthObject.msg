# One labelled object of a data set frame: ground truth from the labels, never perception
# output. Pose in the parent GroundTruthObjects header frame.

# Class exactly as the label names it (Car, Truck, Van, Bus, Pedestrian, Cyclist, Tricyclist,
# Motorcyclist, Barrowlist, TrafficCone; the casing of the file is kept).
string class_name
# Track id of the label (the data set's string; empty when the label has none).
string track_id
# Box centre (m, header frame).
geometry_msgs/Point center
# Box length along its own x axis, width, height (m).
float64 length
float64 width
float64 height
# Heading of the box x axis about z (rad, header frame).
float64 yaw
# Who saw the object, from the cooperative labels' from_side ("veh", "inf", "coop"); a side's
# own labels are seen by that side.
uint8 SEEN_BY_UNKNOWN=0
uint8 SEEN_BY_VEHICLE=1
uint8 SEEN_BY_INFRASTRUCTURE=2
uint8 SEEN_BY_BOTH=3
uint8 seen_by
