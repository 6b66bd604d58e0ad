// DAIR-V2X-C reader: cooperative pairs with world-frame labels and per-side calibration.
#include "dh_vlm/data/dair_v2x_c.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "json_util.h"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <filesystem>
#include <limits>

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
  readSideFrames();
  groupRecords();
  // Without side records every pair counts; with them, the pairs of the records.
  for (std::size_t i = 0; i < frames_.size(); ++i)
    if (!has_side_frames_)
      pair_index_[frames_[i].vehicle_frame] = i;
  for (const DairV2xCRecord& r : records_)
    for (std::size_t i : r.pairs)
      pair_index_[frames_[i].vehicle_frame] = i;
}

namespace
{
// The records of one side's data_info.json; an absent file gives nothing (the caller decides).
std::vector<DairV2xCSideFrame> readSideInfo(const std::string& path)
{
  std::vector<DairV2xCSideFrame> out;
  const Json list = detail::readJsonFile(path);
  if (!list.is_array())
    throw Error(path, "", "expected a JSON list of records");
  out.reserve(list.size());
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const Json& r = list[i];
    const std::string p = detail::indexField("", i);
    DairV2xCSideFrame f;
    // The release names frames by their point-cloud file; some tools write frame_id instead.
    if (detail::hasMember(r, "pointcloud_path"))
    {
      f.pointcloud_path = detail::stringAt(r, "pointcloud_path", path, p);
      f.frame_id = detail::optionalStringAt(r, "frame_id", path, p, fs::path(f.pointcloud_path).stem().string());
    }
    else if (detail::hasMember(r, "frame_id"))
    {
      f.frame_id = detail::stringAt(r, "frame_id", path, p);
      f.pointcloud_path = "velodyne/" + f.frame_id + ".pcd";
    }
    else
    {
      throw Error(path, detail::joinField(p, "pointcloud_path"), "missing (and no frame_id)");
    }
    f.image_path = detail::optionalStringAt(r, "image_path", path, p);
    f.pointcloud_timestamp_us =
        detail::toTimestampUs(detail::member(r, "pointcloud_timestamp", path, p), path, p + ".pointcloud_timestamp");
    f.image_timestamp_us =
        detail::hasMember(r, "image_timestamp")
            ? detail::toTimestampUs(r.at("image_timestamp"), path, p + ".image_timestamp")
            : f.pointcloud_timestamp_us;
    f.label_lidar_path = detail::optionalStringAt(r, "label_lidar_std_path", path, p);
    f.batch_id = detail::hasMember(r, "batch_id") && !r.at("batch_id").is_null()
                     ? detail::toString(r.at("batch_id"), path, p + ".batch_id")
                     : std::string();
    f.intersection_loc = detail::optionalStringAt(r, "intersection_loc", path, p);
    out.push_back(std::move(f));
  }
  return out;
}
}  // namespace

void DairV2xCDataset::readSideFrames()
{
  const std::string vehicle = (fs::path(root_) / kVehicleSide / "data_info.json").string();
  const std::string infra = (fs::path(root_) / kInfraSide / "data_info.json").string();
  if (!detail::fileExists(vehicle) || !detail::fileExists(infra))
    return;
  vehicle_frames_ = readSideInfo(vehicle);
  infrastructure_frames_ = readSideInfo(infra);
  has_side_frames_ = true;
  for (std::size_t i = 0; i < vehicle_frames_.size(); ++i)
    vehicle_index_[vehicle_frames_[i].frame_id] = i;
  for (std::size_t i = 0; i < infrastructure_frames_.size(); ++i)
    infrastructure_index_[infrastructure_frames_[i].frame_id] = i;
}

void DairV2xCDataset::groupRecords()
{
  if (!has_side_frames_)
    return;
  std::map<std::string, DairV2xCRecord> by_batch;
  for (std::size_t i = 0; i < vehicle_frames_.size(); ++i)
    by_batch[vehicle_frames_[i].batch_id].vehicle_frames.push_back(i);
  for (std::size_t i = 0; i < infrastructure_frames_.size(); ++i)
  {
    DairV2xCRecord& r = by_batch[infrastructure_frames_[i].batch_id];
    r.infrastructure_frames.push_back(i);
    if (r.intersection_loc.empty())
      r.intersection_loc = infrastructure_frames_[i].intersection_loc;
  }
  for (std::size_t i = 0; i < frames_.size(); ++i)
  {
    // A pair both of whose sweeps have a time and a record: anything else cannot be placed.
    const DairV2xCFrame& pair = frames_[i];
    const DairV2xCSideFrame* v = vehicleFrame(pair.vehicle_frame);
    const bool has_infra = infrastructureFrame(pair.infrastructure_frame) != nullptr;
    if (v == nullptr || !has_infra)
    {
      const std::string side = v == nullptr ? kVehicleSide : kInfraSide;
      const std::string id = v == nullptr ? pair.vehicle_frame : pair.infrastructure_frame;
      const std::string file = (fs::path(root_) / side / "data_info.json").string();
      const std::string what = "no record for frame " + id + " (cooperative pair " + pair.vehicle_frame + " / " +
                               pair.infrastructure_frame + ")";
      if (!options_.skip_missing)
        throw Error(file, "frame_id", what);
      skipped_.reasons.push_back("cooperative frame " + pair.vehicle_frame + ": " + file + ": frame_id: " + what +
                                 ": pair left out");
      continue;
    }
    by_batch[v->batch_id].pairs.push_back(i);
  }
  for (auto& [batch, record] : by_batch)
  {
    record.batch_id = batch;
    const auto by_time = [](const std::vector<DairV2xCSideFrame>& frames)
    {
      return [&frames](std::size_t a, std::size_t b)
      { return frames[a].pointcloud_timestamp_us < frames[b].pointcloud_timestamp_us; };
    };
    std::stable_sort(record.vehicle_frames.begin(), record.vehicle_frames.end(), by_time(vehicle_frames_));
    std::stable_sort(record.infrastructure_frames.begin(), record.infrastructure_frames.end(),
                     by_time(infrastructure_frames_));
    if (record.intersection_loc.empty())
      for (std::size_t i : record.vehicle_frames)
        if (!vehicle_frames_[i].intersection_loc.empty())
        {
          record.intersection_loc = vehicle_frames_[i].intersection_loc;
          break;
        }
    records_.push_back(std::move(record));
  }
  const auto first_time = [this](const DairV2xCRecord& r)
  {
    return r.vehicle_frames.empty() ? std::numeric_limits<std::int64_t>::max()
                                    : vehicle_frames_[r.vehicle_frames.front()].pointcloud_timestamp_us;
  };
  std::stable_sort(records_.begin(), records_.end(),
                   [&](const DairV2xCRecord& a, const DairV2xCRecord& b) { return first_time(a) < first_time(b); });
}

const DairV2xCRecord& DairV2xCDataset::record(const std::string& batch_id) const
{
  for (const DairV2xCRecord& r : records_)
    if (r.batch_id == batch_id)
      return r;
  std::string known;
  for (const DairV2xCRecord& r : records_)
    known += (known.empty() ? "" : ", ") + ("'" + r.batch_id + "'");
  throw Error((fs::path(root_) / kVehicleSide / "data_info.json").string(), "batch_id",
              "no record with batch_id '" + batch_id + "' (records: " + (known.empty() ? "none" : known) + ")");
}

const DairV2xCSideFrame* DairV2xCDataset::vehicleFrame(const std::string& frame_id) const
{
  const auto it = vehicle_index_.find(frame_id);
  return it == vehicle_index_.end() ? nullptr : &vehicle_frames_[it->second];
}

const DairV2xCSideFrame* DairV2xCDataset::infrastructureFrame(const std::string& frame_id) const
{
  const auto it = infrastructure_index_.find(frame_id);
  return it == infrastructure_index_.end() ? nullptr : &infrastructure_frames_[it->second];
}

const DairV2xCFrame* DairV2xCDataset::pairOfVehicleFrame(const std::string& frame_id) const
{
  const auto it = pair_index_.find(frame_id);
  return it == pair_index_.end() ? nullptr : &frames_[it->second];
}

PointCloud DairV2xCDataset::loadVehicleCloud(const DairV2xCSideFrame& frame) const
{
  return readPcd(resolve(kVehicleSide, frame.pointcloud_path));
}

PointCloud DairV2xCDataset::loadInfrastructureCloud(const DairV2xCSideFrame& frame) const
{
  return readPcd(resolve(kInfraSide, frame.pointcloud_path));
}

cv::Mat DairV2xCDataset::loadVehicleImage(const DairV2xCSideFrame& frame) const
{
  return frame.image_path.empty() ? cv::Mat() : readImage(resolve(kVehicleSide, frame.image_path), "image_path");
}

cv::Mat DairV2xCDataset::loadInfrastructureImage(const DairV2xCSideFrame& frame) const
{
  return frame.image_path.empty() ? cv::Mat() : readImage(resolve(kInfraSide, frame.image_path), "image_path");
}

std::vector<Label> DairV2xCDataset::loadVehicleLabels(const DairV2xCSideFrame& frame) const
{
  return readLabels(resolve(kVehicleSide, frame.label_lidar_path.empty() ? "label/lidar/" + frame.frame_id + ".json"
                                                                         : frame.label_lidar_path));
}

std::vector<Label> DairV2xCDataset::loadInfrastructureLabels(const DairV2xCSideFrame& frame) const
{
  return readLabels(resolve(kInfraSide, frame.label_lidar_path.empty()
                                            ? "label/virtuallidar/" + frame.frame_id + ".json"
                                            : frame.label_lidar_path));
}

std::string DairV2xCDataset::resolve(const std::string& side, const std::string& path) const
{
  const fs::path p(path);
  if (p.is_absolute())
    return path;
  const std::string direct = (fs::path(root_) / p).string();
  if (detail::fileExists(direct) || path.rfind(side + "/", 0) == 0)
    return direct;
  // Neither exists: a path without the side's prefix is relative to the side folder, as the
  // side data_info files write them, so that is the file an error names.
  return (fs::path(root_) / side / p).string();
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
  return loadVehicleCalib(frame.vehicle_frame);
}

VehicleCalib DairV2xCDataset::loadVehicleCalib(const std::string& vehicle_frame_id) const
{
  const fs::path calib = fs::path(root_) / kVehicleSide / "calib";
  VehicleCalib c;
  c.lidar_to_novatel = readLidarToNovatel((calib / "lidar_to_novatel" / (vehicle_frame_id + ".json")).string());
  c.novatel_to_world = readTransform((calib / "novatel_to_world" / (vehicle_frame_id + ".json")).string());
  const fs::path cam = calib / "lidar_to_camera" / (vehicle_frame_id + ".json");
  if (detail::fileExists(cam.string()))
    c.lidar_to_camera = readTransform(cam.string());
  const fs::path intr = calib / "camera_intrinsic" / (vehicle_frame_id + ".json");
  if (detail::fileExists(intr.string()))
    c.camera_intrinsic = readCameraIntrinsic(intr.string());
  return c;
}

TransformCalib DairV2xCDataset::loadInfrastructureToWorld(const DairV2xCFrame& frame) const
{
  return loadInfrastructureToWorld(frame.infrastructure_frame);
}

TransformCalib DairV2xCDataset::loadInfrastructureToWorld(const std::string& infrastructure_frame_id) const
{
  return readTransformCalib(
      (fs::path(root_) / kInfraSide / "calib/virtuallidar_to_world" / (infrastructure_frame_id + ".json")).string());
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
