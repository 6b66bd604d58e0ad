// Per-side frame lists of DAIR-V2X-C (dair_v2x_c_sides.h).
#include "dh_vlm/data/dair_v2x_c_sides.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

#include <algorithm>
#include <filesystem>

namespace dh_vlm
{
namespace data
{
namespace fs = std::filesystem;

std::vector<DairSideSweep> readDairV2xCSideFrames(const std::string& root, DairSide side, bool skip_missing,
                                                      int* skipped)
{
  const bool vehicle = side == DairSide::kVehicle;
  const fs::path dir = fs::path(root) / (vehicle ? "vehicle-side" : "infrastructure-side");
  const std::string info = (dir / "data_info.json").string();
  const detail::Json list = detail::readJsonFile(info);
  if (!list.is_array())
  {
    throw Error(info, "", "expected a JSON list of records");
  }
  auto path = [&](const std::string& p) { return fs::path(p).is_absolute() ? p : (dir / p).string(); };
  std::vector<DairSideSweep> frames;
  int skip_count = 0;
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const detail::Json& r = list[i];
    const std::string field = detail::indexField("", i);
    DairSideSweep f;
    f.side = side;
    f.pointcloud_path = path(detail::stringAt(r, "pointcloud_path", info, field));
    f.frame_id = fs::path(f.pointcloud_path).stem().string();
    f.pointcloud_timestamp_us = detail::toTimestampUs(detail::member(r, "pointcloud_timestamp", info, field), info,
                                                      detail::joinField(field, "pointcloud_timestamp"));
    f.label_path = path(detail::stringAt(r, "label_lidar_std_path", info, field));
    if (vehicle)
    {
      f.lidar_to_novatel_path = path(detail::stringAt(r, "calib_lidar_to_novatel_path", info, field));
      f.to_world_path = path(detail::stringAt(r, "calib_novatel_to_world_path", info, field));
    }
    else
    {
      f.to_world_path = path(detail::stringAt(r, "calib_virtuallidar_to_world_path", info, field));
    }
    const std::string cam = detail::optionalStringAt(
        r, vehicle ? "calib_lidar_to_camera_path" : "calib_virtuallidar_to_camera_path", info, field);
    const std::string intr = detail::optionalStringAt(r, "calib_camera_intrinsic_path", info, field);
    if (!cam.empty() && !intr.empty())
    {
      f.lidar_to_camera_path = path(cam);
      f.camera_intrinsic_path = path(intr);
    }
    bool ok = true;
    for (const std::string* p : {&f.pointcloud_path, &f.label_path, &f.to_world_path, &f.lidar_to_novatel_path})
    {
      if (p->empty() || detail::fileExists(*p))
      {
        continue;
      }
      if (!skip_missing)
      {
        throw Error(*p, info + " " + field, "file not found");
      }
      ok = false;
    }
    if (ok)
    {
      frames.push_back(std::move(f));
    }
    else
    {
      ++skip_count;
    }
  }
  std::sort(frames.begin(), frames.end(),
            [](const DairSideSweep& a, const DairSideSweep& b)
            {
              return a.pointcloud_timestamp_us != b.pointcloud_timestamp_us
                         ? a.pointcloud_timestamp_us < b.pointcloud_timestamp_us
                         : a.frame_id < b.frame_id;
            });
  if (skipped)
  {
    *skipped = skip_count;
  }
  return frames;
}

Eigen::Isometry3d dairSideLidarToWorld(const DairSideSweep& frame)
{
  if (frame.side == DairSide::kVehicle)
  {
    VehicleCalib c;
    c.lidar_to_novatel = readLidarToNovatel(frame.lidar_to_novatel_path);
    c.novatel_to_world = readTransform(frame.to_world_path);
    return c.lidarToWorld();
  }
  return orthonormalized(readTransformCalib(frame.to_world_path).transform);
}

bool CameraView::sees(const Eigen::Vector3d& p_lidar, double margin_px) const
{
  const Eigen::Vector3d c = lidar_to_camera * p_lidar;
  if (!(c.z() > 0.1))
  {
    return false;
  }
  const Eigen::Vector3d uv = K * (c / c.z());
  return uv.x() >= -margin_px && uv.x() <= width + margin_px && uv.y() >= -margin_px && uv.y() <= height + margin_px;
}

std::optional<CameraView> dairSideCameraView(const DairSideSweep& frame)
{
  if (frame.lidar_to_camera_path.empty() || !detail::fileExists(frame.lidar_to_camera_path) ||
      !detail::fileExists(frame.camera_intrinsic_path))
  {
    return std::nullopt;
  }
  CameraView v;
  v.lidar_to_camera = readTransform(frame.lidar_to_camera_path);
  const CameraIntrinsic k = readCameraIntrinsic(frame.camera_intrinsic_path);
  v.K = k.K;
  if (k.width > 0 && k.height > 0)
  {
    v.width = k.width;
    v.height = k.height;
  }
  return v;
}

}  // namespace data
}  // namespace dh_vlm
