// Reader of DAIR-V2X-C (the older cooperative set): cooperative/data_info.json pairs,
// world-frame cooperative labels (label_world, with world_8_points), the optional
// cooperative/calib/lidar_i2v files, per-side calibration, point clouds and images.
#pragma once

#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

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
  // Absolute path of a data_info path: root/path when it exists, else root/side/path.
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
};

}  // namespace data
}  // namespace dh_vlm
