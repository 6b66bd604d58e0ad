// DAIR-V2X-C reader: cooperative pairs with world-frame labels and per-side calibration.
#include "dh_vlm/data/dair_v2x_c.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "json_util.h"

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

namespace dh_vlm
{
namespace data
{
using detail::Json;
namespace fs = std::filesystem;

namespace
{
constexpr const char* kVehicleSide = "vehicle-side";
constexpr const char* kInfraSide = "infrastructure-side";
constexpr const char* kCooperative = "cooperative";

cv::Mat readImage(const std::string& path, const std::string& field)
{
  if (!detail::fileExists(path))
    throw Error(path, field, "file not found");
  cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
  if (image.empty())
    throw Error(path, field, "OpenCV could not decode the image");
  return image;
}
}  // namespace

DairV2xCDataset::DairV2xCDataset(const std::string& root, const DatasetOptions& options)
    : root_(root), options_(options)
{
  if (!fs::is_directory(root_))
    throw Error(root_, "", "data set folder not found");
  const std::string info = std::string(kCooperative) + "/data_info.json";
  const std::string path = (fs::path(root_) / info).string();
  const Json list = detail::readJsonFile(path);
  if (!list.is_array())
    throw Error(path, "", "expected a JSON list of records");
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const Json& r = list[i];
    const std::string p = detail::indexField("", i);
    DairV2xCFrame f;
    f.infrastructure_pointcloud_path = detail::stringAt(r, "infrastructure_pointcloud_path", path, p);
    f.vehicle_pointcloud_path = detail::stringAt(r, "vehicle_pointcloud_path", path, p);
    f.cooperative_label_path = detail::stringAt(r, "cooperative_label_path", path, p);
    f.infrastructure_image_path = detail::optionalStringAt(r, "infrastructure_image_path", path, p);
    f.vehicle_image_path = detail::optionalStringAt(r, "vehicle_image_path", path, p);
    f.vehicle_frame = fs::path(f.vehicle_pointcloud_path).stem().string();
    f.infrastructure_frame = fs::path(f.infrastructure_pointcloud_path).stem().string();
    if (detail::hasMember(r, "system_error_offset"))
    {
      const Json& o = r.at("system_error_offset");
      if (!(o.is_string() && o.get<std::string>().empty()))
      {
        f.system_error_offset.delta_x = detail::numberAt(o, "delta_x", path, p + ".system_error_offset");
        f.system_error_offset.delta_y = detail::numberAt(o, "delta_y", path, p + ".system_error_offset");
      }
    }
    // Images are not checked: the release ships them as a separate download from the clouds,
    // labels and calibration, so a root without them is complete for everything but images.
    const std::pair<std::string, std::string> files[] = {
        {resolve(kVehicleSide, f.vehicle_pointcloud_path), p + ".vehicle_pointcloud_path"},
        {resolve(kInfraSide, f.infrastructure_pointcloud_path), p + ".infrastructure_pointcloud_path"},
        {resolve(kCooperative, f.cooperative_label_path), p + ".cooperative_label_path"},
        {(fs::path(root_) / kVehicleSide / "calib/lidar_to_novatel" / (f.vehicle_frame + ".json")).string(),
         p + ".vehicle_pointcloud_path (calib/lidar_to_novatel)"},
        {(fs::path(root_) / kVehicleSide / "calib/novatel_to_world" / (f.vehicle_frame + ".json")).string(),
         p + ".vehicle_pointcloud_path (calib/novatel_to_world)"},
        {(fs::path(root_) / kInfraSide / "calib/virtuallidar_to_world" / (f.infrastructure_frame + ".json")).string(),
         p + ".infrastructure_pointcloud_path (calib/virtuallidar_to_world)"},
    };
    bool ok = true;
    for (const auto& [file, field] : files)
    {
      if (detail::fileExists(file))
        continue;
      if (!options_.skip_missing)
        throw Error(file, info + " " + field, "file not found");
      skipped_.reasons.push_back("cooperative frame " + f.vehicle_frame + ": " + file + ": " + info + " " + field +
                                 ": file not found");
      ok = false;
      break;
    }
    if (ok)
      frames_.push_back(std::move(f));
  }
}

std::string DairV2xCDataset::resolve(const std::string& side, const std::string& path) const
{
  const fs::path p(path);
  if (p.is_absolute())
    return path;
  const std::string direct = (fs::path(root_) / p).string();
  if (detail::fileExists(direct) || path.rfind(side + "/", 0) == 0)
    return direct;
  const std::string in_side = (fs::path(root_) / side / p).string();
  return detail::fileExists(in_side) ? in_side : direct;
}

PointCloud DairV2xCDataset::loadVehicleCloud(const DairV2xCFrame& frame) const
{
  return readPcd(resolve(kVehicleSide, frame.vehicle_pointcloud_path));
}

PointCloud DairV2xCDataset::loadInfrastructureCloud(const DairV2xCFrame& frame) const
{
  return readPcd(resolve(kInfraSide, frame.infrastructure_pointcloud_path));
}

cv::Mat DairV2xCDataset::loadVehicleImage(const DairV2xCFrame& frame) const
{
  return frame.vehicle_image_path.empty()
             ? cv::Mat()
             : readImage(resolve(kVehicleSide, frame.vehicle_image_path), "vehicle_image_path");
}

cv::Mat DairV2xCDataset::loadInfrastructureImage(const DairV2xCFrame& frame) const
{
  return frame.infrastructure_image_path.empty()
             ? cv::Mat()
             : readImage(resolve(kInfraSide, frame.infrastructure_image_path), "infrastructure_image_path");
}

std::vector<Label> DairV2xCDataset::loadCooperativeLabels(const DairV2xCFrame& frame) const
{
  return readLabels(resolve(kCooperative, frame.cooperative_label_path));
}

VehicleCalib DairV2xCDataset::loadVehicleCalib(const DairV2xCFrame& frame) const
{
  const fs::path calib = fs::path(root_) / kVehicleSide / "calib";
  VehicleCalib c;
  c.lidar_to_novatel = readLidarToNovatel((calib / "lidar_to_novatel" / (frame.vehicle_frame + ".json")).string());
  c.novatel_to_world = readTransform((calib / "novatel_to_world" / (frame.vehicle_frame + ".json")).string());
  const fs::path cam = calib / "lidar_to_camera" / (frame.vehicle_frame + ".json");
  if (detail::fileExists(cam.string()))
    c.lidar_to_camera = readTransform(cam.string());
  const fs::path intr = calib / "camera_intrinsic" / (frame.vehicle_frame + ".json");
  if (detail::fileExists(intr.string()))
    c.camera_intrinsic = readCameraIntrinsic(intr.string());
  return c;
}

TransformCalib DairV2xCDataset::loadInfrastructureToWorld(const DairV2xCFrame& frame) const
{
  return readTransformCalib(
      (fs::path(root_) / kInfraSide / "calib/virtuallidar_to_world" / (frame.infrastructure_frame + ".json")).string());
}

std::optional<Eigen::Isometry3d> DairV2xCDataset::loadLidarI2v(const DairV2xCFrame& frame) const
{
  const std::string path =
      (fs::path(root_) / kCooperative / "calib/lidar_i2v" / (frame.vehicle_frame + ".json")).string();
  if (!detail::fileExists(path))
    return std::nullopt;
  return readTransform(path);
}

Eigen::Isometry3d DairV2xCDataset::infraLidarToWorld(const DairV2xCFrame& frame) const
{
  return data::infraLidarToWorld(loadInfrastructureToWorld(frame).transform, frame.system_error_offset,
                                 OffsetConvention::kDairV2xC);
}

Eigen::Isometry3d DairV2xCDataset::infraToVehicleLidar(const DairV2xCFrame& frame) const
{
  const VehicleCalib v = loadVehicleCalib(frame);
  return infraLidarToVehicleLidar(loadInfrastructureToWorld(frame).transform, v.lidar_to_novatel, v.novatel_to_world,
                                  frame.system_error_offset, OffsetConvention::kDairV2xC);
}

}  // namespace data
}  // namespace dh_vlm
