// Roadside sweeps of a DAIR-V2X-C / SPD root in time order (roadside_sweeps.h).
#include "dh_vlm/perception/roadside_sweeps.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>

namespace dh_vlm
{
namespace perception
{
namespace
{
namespace fs = std::filesystem;

std::string stringField(const nlohmann::json& r, const char* key, const std::string& file, const std::string& p,
                        bool required)
{
  const auto it = r.find(key);
  if (it == r.end() || it->is_null())
  {
    if (required)
    {
      throw Error(file, p + "." + key, "missing");
    }
    return "";
  }
  if (it->is_string())
  {
    return it->get<std::string>();
  }
  if (it->is_number_integer())
  {
    return std::to_string(it->get<std::int64_t>());
  }
  throw Error(file, p + "." + key, "expected a string");
}

// data_info paths are relative to the side folder, or to the root when they start with it.
std::string resolve(const std::string& root, const std::string& path)
{
  if (path.empty() || fs::path(path).is_absolute())
  {
    return path;
  }
  const fs::path at_root = fs::path(root) / path;
  if (path.rfind("infrastructure-side/", 0) == 0)
  {
    return at_root.string();
  }
  return (fs::path(root) / "infrastructure-side" / path).string();
}

}  // namespace

std::vector<RoadsideSweep> readRoadsideSweeps(const std::string& root, const std::string& format)
{
  if (format != "dair-v2x-c" && format != "spd")
  {
    throw Error("", "format", "expected dair-v2x-c or spd, got '" + format + "'");
  }
  const std::string file = (fs::path(root) / "infrastructure-side" / "data_info.json").string();
  std::ifstream in(file);
  if (!in)
  {
    throw Error(file, "", "file not found");
  }
  nlohmann::json list;
  try
  {
    list = nlohmann::json::parse(in);
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(file, "", std::string("malformed JSON: ") + e.what());
  }
  if (!list.is_array())
  {
    throw Error(file, "", "expected a JSON list of records");
  }
  std::vector<RoadsideSweep> sweeps;
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const nlohmann::json& r = list[i];
    const std::string p = "[" + std::to_string(i) + "]";
    if (!r.is_object())
    {
      throw Error(file, p, "expected an object");
    }
    RoadsideSweep s;
    const std::string cloud = stringField(r, "pointcloud_path", file, p, true);
    s.cloud_path = resolve(root, cloud);
    s.frame_id = fs::path(cloud).stem().string();
    s.sequence_id = stringField(r, "sequence_id", file, p, format == "spd");
    s.intersection = stringField(r, "intersection_loc", file, p, false);
    s.lidar_id = stringField(r, "lidar_id", file, p, false);
    const std::string stamp = stringField(r, "pointcloud_timestamp", file, p, true);
    try
    {
      std::size_t used = 0;
      s.timestamp_us = std::stoll(stamp, &used);
      if (used != stamp.size())
      {
        throw std::invalid_argument(stamp);
      }
    }
    catch (const std::exception&)
    {
      throw Error(file, p + ".pointcloud_timestamp", "expected an integer (microseconds), got '" + stamp + "'");
    }
    s.pose_path = resolve(root, stringField(r, "calib_virtuallidar_to_world_path", file, p, true));
    s.label_path = resolve(root, stringField(r, "label_lidar_std_path", file, p, false));
    for (const auto& [path, field] : {std::pair<const std::string&, const char*>{s.cloud_path, "pointcloud_path"},
                                      {s.pose_path, "calib_virtuallidar_to_world_path"}})
    {
      if (!fs::exists(path))
      {
        throw Error(path, file + " " + p + "." + field, "file not found");
      }
    }
    if (!s.label_path.empty() && !fs::exists(s.label_path))
    {
      s.label_path.clear();
    }
    sweeps.push_back(std::move(s));
  }
  std::stable_sort(
      sweeps.begin(), sweeps.end(),
      [](const RoadsideSweep& a, const RoadsideSweep& b)
      { return a.intersection != b.intersection ? a.intersection < b.intersection : a.timestamp_us < b.timestamp_us; });
  return sweeps;
}

data::PointCloud loadRoadsideCloud(const RoadsideSweep& sweep)
{
  return data::readPcd(sweep.cloud_path);
}

Eigen::Isometry3d loadRoadsidePose(const RoadsideSweep& sweep)
{
  return data::orthonormalized(data::readTransformCalib(sweep.pose_path).transform);
}

std::vector<data::Label> loadRoadsideLabels(const RoadsideSweep& sweep)
{
  return sweep.label_path.empty() ? std::vector<data::Label>() : data::readLabels(sweep.label_path);
}

}  // namespace perception
}  // namespace dh_vlm
