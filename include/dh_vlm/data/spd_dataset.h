// Reader of V2X-Seq-SPD (sequential perception data set, 10 Hz): the three data_info.json
// files, sequences, cooperative vehicle/infrastructure pairs, the calibration chain, labels,
// point clouds, images, HD maps and the cooperative split file.
#pragma once

#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// vehicle-side/data_info.json record. Paths are as written in the file (relative to the side
// folder); an empty path means "not provided" (e.g. no camera).
struct SpdVehicleFrame
{
  std::string frame_id;
  std::string sequence_id;
  std::string intersection_loc;
  std::int64_t image_timestamp_us = 0;
  std::int64_t pointcloud_timestamp_us = 0;
  std::string image_path;
  std::string pointcloud_path;
  std::string calib_camera_intrinsic_path;
  std::string calib_lidar_to_camera_path;
  std::string calib_lidar_to_novatel_path;
  std::string calib_novatel_to_world_path;
  std::string label_camera_std_path;
  std::string label_lidar_std_path;
  std::string start_frame_id;
  std::string end_frame_id;
  int num_frames = 0;
};

struct SpdFrameRange
{
  std::string start_frame_id;
  std::string end_frame_id;
};

// infrastructure-side/data_info.json record.
struct SpdInfraFrame
{
  std::string frame_id;
  std::string sequence_id;
  std::string intersection_loc;
  std::int64_t image_timestamp_us = 0;
  std::int64_t pointcloud_timestamp_us = 0;
  std::string image_path;
  std::string pointcloud_path;
  std::string calib_camera_intrinsic_path;
  std::string calib_virtuallidar_to_camera_path;
  std::string calib_virtuallidar_to_world_path;
  std::string label_camera_std_path;
  std::string label_lidar_std_path;
  std::string camera_ip;
  std::string camera_id;
  std::string lidar_id;
  std::vector<SpdFrameRange> valid_frames_splits;
  int num_frames = 0;
};

// cooperative/data_info.json record.
struct SpdCooperativePair
{
  std::string vehicle_frame;
  std::string infrastructure_frame;
  std::string vehicle_sequence;
  std::string infrastructure_sequence;
  SystemErrorOffset system_error_offset;
};

// Devkit-style split (cooperative-split-data-spd.json): sequence ids per part.
struct SpdSplitPart
{
  std::vector<std::string> train;
  std::vector<std::string> val;
  std::vector<std::string> test;
};
struct SpdSplit
{
  SpdSplitPart batch_split;
  SpdSplitPart vehicle_split;
  SpdSplitPart infrastructure_split;
  SpdSplitPart cooperative_split;
};
SpdSplit readSpdSplit(const std::string& path);
void writeSpdSplit(const std::string& path, const SpdSplit& split);
// File name the writer uses at the data set root.
constexpr const char* kSpdSplitFileName = "cooperative-split-data-spd.json";

struct VehicleCalib
{
  Eigen::Isometry3d lidar_to_novatel = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d novatel_to_world = Eigen::Isometry3d::Identity();
  std::optional<Eigen::Isometry3d> lidar_to_camera;
  std::optional<CameraIntrinsic> camera_intrinsic;
  Eigen::Isometry3d lidarToWorld() const;
};

struct InfraCalib
{
  Eigen::Isometry3d virtuallidar_to_world = Eigen::Isometry3d::Identity();
  std::optional<Eigen::Isometry3d> virtuallidar_to_camera;
  std::optional<CameraIntrinsic> camera_intrinsic;
};

// Frames of one sequence, sorted by point-cloud time (indices into the dataset's lists).
struct SpdSequence
{
  std::string sequence_id;
  std::string intersection_loc;
  std::vector<std::size_t> vehicle_frames;
  std::vector<std::size_t> infrastructure_frames;
  std::vector<std::size_t> cooperative_pairs;  // ordered like vehicle_frames
};

// Frames dropped by skip_missing, each with the reason (file and field).
struct SkipReport
{
  std::size_t count() const
  {
    return reasons.size();
  }
  std::vector<std::string> reasons;
};

struct DatasetOptions
{
  // When true, a frame whose referenced file is missing is dropped and recorded in skipped();
  // otherwise the constructor throws dh_vlm::Error naming the file and field.
  bool skip_missing = false;
};

class SpdDataset
{
public:
  // root holds vehicle-side/, infrastructure-side/, cooperative/ and maps/. Reads the three
  // data_info.json files and checks that every referenced file exists except the images: the
  // release ships those as a separate download, so a root without them is still complete for
  // clouds, labels and calibration (loadVehicleImage / loadInfrastructureImage throw instead).
  explicit SpdDataset(const std::string& root, const DatasetOptions& options = DatasetOptions());

  const std::string& root() const
  {
    return root_;
  }
  const std::vector<SpdVehicleFrame>& vehicleFrames() const
  {
    return vehicle_frames_;
  }
  const std::vector<SpdInfraFrame>& infrastructureFrames() const
  {
    return infra_frames_;
  }
  const std::vector<SpdCooperativePair>& cooperativePairs() const
  {
    return pairs_;
  }
  // Sequence ids (of the vehicle side) in ascending order.
  std::vector<std::string> sequenceIds() const;
  // Throws dh_vlm::Error for an unknown id.
  const SpdSequence& sequence(const std::string& sequence_id) const;
  const SpdVehicleFrame& vehicleFrame(const std::string& frame_id) const;
  const SpdInfraFrame& infrastructureFrame(const std::string& frame_id) const;
  // The cooperative pair of a vehicle frame, or nullptr.
  const SpdCooperativePair* pairOfVehicleFrame(const std::string& vehicle_frame_id) const;

  const SkipReport& skipped() const
  {
    return skipped_;
  }

  // Absolute path of a path from a side's data_info ("vehicle-side", "infrastructure-side",
  // "cooperative"); absolute paths are returned unchanged, and a path that already starts with
  // the side folder is resolved against the root.
  std::string resolve(const std::string& side, const std::string& path) const;

  PointCloud loadVehicleCloud(const SpdVehicleFrame& frame) const;
  PointCloud loadInfrastructureCloud(const SpdInfraFrame& frame) const;
  std::vector<Label> loadVehicleLidarLabels(const SpdVehicleFrame& frame) const;
  std::vector<Label> loadVehicleCameraLabels(const SpdVehicleFrame& frame) const;
  std::vector<Label> loadInfrastructureLidarLabels(const SpdInfraFrame& frame) const;
  std::vector<Label> loadInfrastructureCameraLabels(const SpdInfraFrame& frame) const;
  // cooperative/label/{vehicle_frame}.json (vehicle LiDAR frame).
  std::vector<Label> loadCooperativeLabels(const SpdCooperativePair& pair) const;
  VehicleCalib loadVehicleCalib(const SpdVehicleFrame& frame) const;
  InfraCalib loadInfrastructureCalib(const SpdInfraFrame& frame) const;
  // Empty cv::Mat when the frame has no image path; Error naming the file when the path is set
  // but the file is missing or unreadable.
  cv::Mat loadVehicleImage(const SpdVehicleFrame& frame) const;
  cv::Mat loadInfrastructureImage(const SpdInfraFrame& frame) const;
  // maps/{location}.json.
  HdMap loadMap(const std::string& location) const;
  bool hasMap(const std::string& location) const;
  // The split file at the root, when present.
  std::optional<SpdSplit> loadSplit() const;

  // infrastructure lidar -> vehicle lidar of a pair (SPD offset convention).
  Eigen::Isometry3d infraToVehicleLidar(const SpdCooperativePair& pair) const;
  // Vehicle LiDAR poses of one sequence in frame order (reads the calibration files).
  std::vector<TimedPose> vehiclePoses(const std::string& sequence_id) const;
  // Ego planning labels of every vehicle frame of a sequence, ordered like
  // sequence(sequence_id).vehicle_frames (computeEgoFuture on vehiclePoses).
  std::vector<EgoFuture> egoFutures(const std::string& sequence_id,
                                    const EgoFutureOptions& options = EgoFutureOptions()) const;

private:
  void readVehicleInfo();
  void readInfraInfo();
  void readCooperativeInfo();
  void buildSequences();
  // false (and a recorded reason) when skip_missing drops the frame; throws otherwise.
  bool checkFile(const std::string& side, const std::string& path, const std::string& info_file,
                 const std::string& field, const std::string& frame_id);

  std::string root_;
  DatasetOptions options_;
  std::vector<SpdVehicleFrame> vehicle_frames_;
  std::vector<SpdInfraFrame> infra_frames_;
  std::vector<SpdCooperativePair> pairs_;
  std::map<std::string, std::size_t> vehicle_index_;
  std::map<std::string, std::size_t> infra_index_;
  std::map<std::string, std::size_t> pair_index_;  // by vehicle frame
  std::map<std::string, SpdSequence> sequences_;
  SkipReport skipped_;
};

}  // namespace data
}  // namespace dh_vlm
