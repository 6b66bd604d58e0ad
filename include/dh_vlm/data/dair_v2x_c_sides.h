// The per-side frame lists of a DAIR-V2X-C root (vehicle-side/data_info.json and
// infrastructure-side/data_info.json): every sweep of each side with its own labels
// (label/lidar in the vehicle LiDAR frame, label/virtuallidar in the roadside's) and
// calibration, in time order, so that a side can be run over consecutive sweeps as on a bag.
// The cooperative pairs are in dair_v2x_c.h.
#pragma once

#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
enum class DairSide
{
  kVehicle,
  kInfrastructure
};

// One record of a side's data_info.json; paths are absolute (root/side/path).
struct DairSideSweep
{
  DairSide side = DairSide::kVehicle;
  // The point cloud's file stem ("015344").
  std::string frame_id;
  std::int64_t pointcloud_timestamp_us = 0;
  std::string pointcloud_path;
  std::string label_path;
  // Vehicle: lidar_to_novatel + novatel_to_world; roadside: virtuallidar_to_world (in
  // to_world_path; lidar_to_novatel_path empty).
  std::string lidar_to_novatel_path;
  std::string to_world_path;
  // LiDAR -> camera and the camera intrinsics (empty when the record names none).
  std::string lidar_to_camera_path;
  std::string camera_intrinsic_path;
};

// The records of one side sorted by point-cloud time (ties by frame id). dh_vlm::Error naming
// the file and field when data_info.json is missing or malformed, or (unless skip_missing) a
// point cloud, label or pose file it names does not exist; skipped records are counted in
// *skipped.
std::vector<DairSideSweep> readDairV2xCSideFrames(const std::string& root, DairSide side, bool skip_missing = true,
                                                      int* skipped = nullptr);

// The side's LiDAR -> world pose (vehicle: the novatel chain; roadside: virtuallidar_to_world,
// orthonormalised, without the cooperative system_error_offset).
Eigen::Isometry3d dairSideLidarToWorld(const DairSideSweep& frame);

// The labelled camera view of a side: DAIR-V2X-C labels only objects in the camera's image,
// so a prediction outside it can be neither right nor wrong.
struct CameraView
{
  Eigen::Isometry3d lidar_to_camera = Eigen::Isometry3d::Identity();
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  int width = 1920;
  int height = 1080;

  // True when the point (LiDAR frame) projects in front of the camera into the image, grown
  // by margin_px on each side.
  bool sees(const Eigen::Vector3d& p_lidar, double margin_px = 0.0) const;
};

// The frame's camera view; nullopt when the record names no camera calibration.
std::optional<CameraView> dairSideCameraView(const DairSideSweep& frame);

}  // namespace data
}  // namespace dh_vlm
