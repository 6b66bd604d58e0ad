# The labelled objects of one data set frame, as the converter writes them beside the rviz
# markers of /ground_truth/objects: what evaluation reads.

# stamp: the labelled sweep's sensor time (s); frame_id: the frame of every box (vehicle_lidar
# for SPD cooperative and vehicle labels, world for DAIR-V2X-C label_world boxes,
# infrastructure_lidar for roadside labels).
std_msgs/Header header
# Which label set the boxes come from.
uint8 LABELS_COOPERATIVE=0
uint8 LABELS_VEHICLE=1
uint8 LABELS_INFRASTRUCTURE=2
uint8 labels
GroundTruthObject[] objects
