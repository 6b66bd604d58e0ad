// Reader of DAIR-V2X-C (the older cooperative set): cooperative/data_info.json pairs,
// world-frame cooperative labels (label_world, with world_8_points), the optional
// cooperative/calib/lidar_i2v files, per-side calibration, point clouds and images; and, from
// vehicle-side/ and infrastructure-side/data_info.json, every frame of each side (not only the
// paired ones) grouped into records (the release's batches: one drive past one intersection).
#pragma once

#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/spd_dataset.h"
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
// One cooperative/data_info.json record. Paths as in the file (relative to the data set root);
// frame ids are the file stems of the point-cloud paths.
struct DairV2xCFrame
{
  std::string vehicle_frame;
  std::string infrastructure_frame;
  std::string infrastructure_image_path;
  std::string infrastructure_pointcloud_path;
  std::string vehicle_image_path;
  std::string vehicle_pointcloud_path;
  std::string cooperative_label_path;
  SystemErrorOffset system_error_offset;
};

// One record of a side's data_info.json (vehicle-side/ or infrastructure-side/). Paths as in
// the file (relative to the side folder); frame_id is the stem of pointcloud_path.
struct DairV2xCSideFrame
{
  std::string frame_id;
  std::string pointcloud_path;
  std::string image_path;
  std::int64_t pointcloud_timestamp_us = 0;
  std::int64_t image_timestamp_us = 0;  // pointcloud_timestamp when the record has none
  std::string label_lidar_path;         // label_lidar_std_path (label/lidar or label/virtuallidar)
  std::string batch_id;                 // "" when the record has none
  std::string intersection_loc;         // often "" on the vehicle side
};

// One record of the release: the frames of both sides that share a batch_id, each side sorted by
// pointcloud time, and the cooperative pairs among them (indices into frames()).
struct DairV2xCRecord
{
  std::string batch_id;
  // The roadside frames' intersection_loc (the vehicle side's is usually empty); "" when neither
  // names one.
  std::string intersection_loc;
  std::vector<std::size_t> vehicle_frames;         // into vehicleFrames()
  std::vector<std::size_t> infrastructure_frames;  // into infrastructureFrames()
  std::vector<std::size_t> pairs;                  // into frames()
};

class DairV2xCDataset
{
public:
  // root holds cooperative/, vehicle-side/ and infrastructure-side/. Checks that the point
  // clouds, labels and calibration files of every record exist (see DatasetOptions); the
  // images are not required (a separate download): loading a missing one throws.
  explicit DairV2xCDataset(const std::string& root, const DatasetOptions& options = DatasetOptions());

  const std::string& root() const
  {
    return root_;
  }
  const std::vector<DairV2xCFrame>& frames() const
  {
    return frames_;
  }
  const SkipReport& skipped() const
  {
    return skipped_;
  }
  // Whether vehicle-side/ and infrastructure-side/data_info.json were found (every side frame
  // and record accessor below is empty without them).
  bool hasSideFrames() const
  {
    return has_side_frames_;
  }
  const std::vector<DairV2xCSideFrame>& vehicleFrames() const
  {
    return vehicle_frames_;
  }
  const std::vector<DairV2xCSideFrame>& infrastructureFrames() const
  {
    return infrastructure_frames_;
  }
  // Records in order of their first vehicle sweep. A pair one of whose frames has no record in
  // its side's data_info.json is an error naming the file and frame, or with skip_missing
  // belongs to no record (a reason in skipped(); pairOfVehicleFrame does not return it).
  const std::vector<DairV2xCRecord>& records() const
  {
    return records_;
  }
  const DairV2xCRecord& record(const std::string& batch_id) const;
  // The side frame of a frame id, nullptr when the side's data_info has none.
  const DairV2xCSideFrame* vehicleFrame(const std::string& frame_id) const;
  const DairV2xCSideFrame* infrastructureFrame(const std::string& frame_id) const;
  // The pair (into frames()) of a vehicle frame id, nullptr when it has none.
  const DairV2xCFrame* pairOfVehicleFrame(const std::string& frame_id) const;

  PointCloud loadVehicleCloud(const DairV2xCSideFrame& frame) const;
  PointCloud loadInfrastructureCloud(const DairV2xCSideFrame& frame) const;
  cv::Mat loadVehicleImage(const DairV2xCSideFrame& frame) const;
  cv::Mat loadInfrastructureImage(const DairV2xCSideFrame& frame) const;
  // Each side's own labels: vehicle-side/label/lidar (vehicle LiDAR frame),
  // infrastructure-side/label/virtuallidar (roadside LiDAR frame).
  std::vector<Label> loadVehicleLabels(const DairV2xCSideFrame& frame) const;
  std::vector<Label> loadInfrastructureLabels(const DairV2xCSideFrame& frame) const;
  // vehicle-side/calib/{lidar_to_novatel,novatel_to_world,...}/{frame_id}.json.
  VehicleCalib loadVehicleCalib(const std::string& vehicle_frame_id) const;
  // infrastructure-side/calib/virtuallidar_to_world/{frame_id}.json (no offset applied).
  TransformCalib loadInfrastructureToWorld(const std::string& infrastructure_frame_id) const;
  // Absolute path of a data_info path: root/path when it exists or starts with side/, else
  // root/side/path (the side data_info files give paths relative to the side folder).
  std::string resolve(const std::string& side, const std::string& path) const;

  PointCloud loadVehicleCloud(const DairV2xCFrame& frame) const;
  PointCloud loadInfrastructureCloud(const DairV2xCFrame& frame) const;
  // Empty cv::Mat when the record has no image path; Error naming the file and field when the
  // file is missing or does not decode.
  cv::Mat loadVehicleImage(const DairV2xCFrame& frame) const;
  cv::Mat loadInfrastructureImage(const DairV2xCFrame& frame) const;
  // World-frame labels with world_8_points.
  std::vector<Label> loadCooperativeLabels(const DairV2xCFrame& frame) const;
  // vehicle-side/calib/lidar_to_novatel|novatel_to_world/{vehicle_frame}.json.
  VehicleCalib loadVehicleCalib(const DairV2xCFrame& frame) const;
  // infrastructure-side/calib/virtuallidar_to_world/{infrastructure_frame}.json (with its
  // optional relative_error).
  TransformCalib loadInfrastructureToWorld(const DairV2xCFrame& frame) const;
  // cooperative/calib/lidar_i2v/{vehicle_frame}.json, when present.
  std::optional<Eigen::Isometry3d> loadLidarI2v(const DairV2xCFrame& frame) const;
  // infrastructure lidar -> vehicle lidar from the calibration chain with the DAIR-V2X-C offset
  // convention (offset added to the infrastructure lidar -> world translation).
  Eigen::Isometry3d infraToVehicleLidar(const DairV2xCFrame& frame) const;
  // infrastructure lidar -> world with the offset applied.
  Eigen::Isometry3d infraLidarToWorld(const DairV2xCFrame& frame) const;

private:
  std::string root_;
  DatasetOptions options_;
  std::vector<DairV2xCFrame> frames_;
  SkipReport skipped_;
  bool has_side_frames_ = false;
  std::vector<DairV2xCSideFrame> vehicle_frames_;
  std::vector<DairV2xCSideFrame> infrastructure_frames_;
  std::map<std::string, std::size_t> vehicle_index_;         // frame_id -> vehicle_frames_
  std::map<std::string, std::size_t> infrastructure_index_;  // frame_id -> infrastructure_frames_
  std::map<std::string, std::size_t> pair_index_;            // vehicle frame_id -> frames_
  std::vector<DairV2xCRecord> records_;

  void readSideFrames();
  void groupRecords();
};

}  // namespace data
}  // namespace dh_vlm
