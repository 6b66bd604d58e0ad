// Writer of V2X-Seq-SPD, the inverse of SpdDataset: a generator adds sequences frame by frame
// (vehicle frames, infrastructure frames, cooperative pairs, optional cameras), maps and the
// split, then calls finish() to write the three data_info.json files. Point clouds are written
// as binary_compressed PCD in the real files' layouts.
#pragma once

#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// Camera of one frame: JPEG image, intrinsics, lidar->camera extrinsics, camera labels.
struct SpdCameraData
{
  cv::Mat image;  // 8-bit BGR or grey
  std::int64_t image_timestamp_us = 0;
  CameraIntrinsic intrinsic;
  Eigen::Isometry3d lidar_to_camera = Eigen::Isometry3d::Identity();
  std::vector<Label> labels;
};

struct SpdVehicleFrameData
{
  std::string frame_id;  // empty: next free 6-digit id of the vehicle side
  std::int64_t pointcloud_timestamp_us = 0;
  // Written in the vehicle layout (x y z intensity timestamp; F F F U F). When
  // cloud.timestamp is empty every point gets pointcloud_timestamp_us * 1e-6 s.
  PointCloud cloud;
  std::vector<Label> lidar_labels;
  Eigen::Isometry3d lidar_to_novatel = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d novatel_to_world = Eigen::Isometry3d::Identity();
  std::optional<SpdCameraData> camera;
};

struct SpdInfraFrameData
{
  std::string frame_id;  // empty: next free 6-digit id of the infrastructure side
  std::int64_t pointcloud_timestamp_us = 0;
  PointCloud cloud;  // written as x y z intensity, all float32
  std::vector<Label> lidar_labels;
  Eigen::Isometry3d virtuallidar_to_world = Eigen::Isometry3d::Identity();
  std::optional<SpdCameraData> camera;  // lidar_to_camera is virtuallidar_to_camera here
  std::string camera_ip;
  std::string camera_id;
  std::string lidar_id;
};

struct SpdCooperativePairData
{
  std::string vehicle_frame;
  std::string infrastructure_frame;
  SystemErrorOffset system_error_offset;
  // cooperative/label/{vehicle_frame}.json, vehicle LiDAR frame.
  std::vector<Label> labels;
};

class SpdWriter
{
public:
  // Creates root and the side folders.
  explicit SpdWriter(const std::string& root);

  // Starts a sequence; the infrastructure side of it uses the same sequence id.
  void beginSequence(const std::string& sequence_id, const std::string& intersection_loc);
  // Each returns the frame id used. Throws dh_vlm::Error outside a sequence or on a duplicate id.
  std::string addVehicleFrame(const SpdVehicleFrameData& frame);
  std::string addInfrastructureFrame(const SpdInfraFrameData& frame);
  // Both frames must belong to the current sequence.
  void addCooperativePair(const SpdCooperativePairData& pair);
  // Fills start/end_frame_id, num_frames and valid_frames_splits of the sequence's records.
  void endSequence();

  // maps/{map.location}.json.
  void writeMap(const HdMap& map);
  // Written to {root}/cooperative-split-data-spd.json by finish().
  void setSplit(const SpdSplit& split);
  // Writes the three data_info.json files (and the split); ends an open sequence.
  void finish();

  const std::string& root() const
  {
    return root_;
  }

private:
  std::string root_;
  std::string sequence_id_;
  std::string intersection_loc_;
  bool in_sequence_ = false;
  int next_vehicle_ = 0;
  int next_infra_ = 0;
  std::vector<SpdVehicleFrame> vehicle_records_;
  std::vector<SpdInfraFrame> infra_records_;
  std::vector<SpdCooperativePair> pair_records_;
  std::size_t sequence_vehicle_begin_ = 0;
  std::size_t sequence_infra_begin_ = 0;
  std::optional<SpdSplit> split_;
  bool finished_ = false;
};

}  // namespace data
}  // namespace dh_vlm
