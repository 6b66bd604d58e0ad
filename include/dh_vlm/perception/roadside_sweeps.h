// Every roadside sweep of a DAIR-V2X-C or V2X-Seq-SPD root, in time order, with what the
// background model needs of it (background_model.h): the intersection, the LiDAR id, the
// cloud, the virtuallidar_to_world calibration and the roadside LiDAR labels. DAIR-V2X-C's own
// reader (dair_v2x_c.h) lists the cooperative pairs only; the background is learned over every
// sweep of infrastructure-side/data_info.json.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
struct RoadsideSweep
{
  // Stem of the point-cloud file ("000009").
  std::string frame_id;
  // SPD sequence id; "" for DAIR-V2X-C.
  std::string sequence_id;
  std::string intersection;
  std::string lidar_id;
  std::int64_t timestamp_us = 0;
  // Absolute paths; label_path "" when the record has none.
  std::string cloud_path;
  std::string pose_path;
  std::string label_path;
};

// format "dair-v2x-c" or "spd". Sorted by (intersection, timestamp). Throws dh_vlm::Error
// naming the file and field on a missing or malformed data_info.json, a record without
// pointcloud_path / pointcloud_timestamp / calib_virtuallidar_to_world_path, or a referenced
// cloud or calibration file that does not exist.
std::vector<RoadsideSweep> readRoadsideSweeps(const std::string& root, const std::string& format);

// The sweep's cloud (sensor frame), its virtuallidar_to_world (orthonormalised, without
// DAIR-V2X-C's cooperative relative_error) and its labels (empty without a label file).
data::PointCloud loadRoadsideCloud(const RoadsideSweep& sweep);
Eigen::Isometry3d loadRoadsidePose(const RoadsideSweep& sweep);
std::vector<data::Label> loadRoadsideLabels(const RoadsideSweep& sweep);

}  // namespace perception
}  // namespace dh_vlm
