// V2X-Seq-SPD writer (inverse of SpdDataset).
#include "dh_vlm/data/spd_writer.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "json_util.h"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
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

void writeImage(const std::string& path, const cv::Mat& image)
{
  if (image.empty())
    throw Error(path, "image", "empty image");
  detail::createParentDirs(path);
  if (!cv::imwrite(path, image))
    throw Error(path, "image", "OpenCV could not write the image");
}

template <typename Frame>
void checkFrameId(const std::vector<Frame>& records, const std::string& id, const std::string& side)
{
  for (const Frame& r : records)
    if (r.frame_id == id)
      throw Error(side, "frame_id", "duplicate frame id " + id);
}

// The next 6-digit id not yet used by an explicitly named frame.
template <typename Frame>
std::string nextFreeId(const std::vector<Frame>& records, int& next)
{
  for (;; ++next)
  {
    const std::string id = formatFrameId(next);
    bool used = false;
    for (const Frame& r : records)
      used = used || r.frame_id == id;
    if (!used)
      return id;
  }
}

template <typename Frame>
bool inRange(const std::vector<Frame>& records, std::size_t begin, const std::string& id)
{
  for (std::size_t i = begin; i < records.size(); ++i)
    if (records[i].frame_id == id)
      return true;
  return false;
}
}  // namespace

SpdWriter::SpdWriter(const std::string& root) : root_(root)
{
  for (const char* side : {kVehicleSide, kInfraSide, kCooperative})
  {
    std::error_code ec;
    fs::create_directories(fs::path(root_) / side, ec);
    if (ec)
      throw Error(root_, side, "cannot create folder: " + ec.message());
  }
}

void SpdWriter::beginSequence(const std::string& sequence_id, const std::string& intersection_loc)
{
  if (finished_)
    throw Error(root_, "sequence_id", "writer already finished");
  if (in_sequence_)
    endSequence();
  for (const auto& r : vehicle_records_)
    if (r.sequence_id == sequence_id)
      throw Error(root_, "sequence_id", "sequence " + sequence_id + " written twice");
  sequence_id_ = sequence_id;
  intersection_loc_ = intersection_loc;
  in_sequence_ = true;
  sequence_vehicle_begin_ = vehicle_records_.size();
  sequence_infra_begin_ = infra_records_.size();
}

std::string SpdWriter::addVehicleFrame(const SpdVehicleFrameData& frame)
{
  if (!in_sequence_)
    throw Error(root_, "sequence_id", "addVehicleFrame outside beginSequence/endSequence");
  const std::string id = frame.frame_id.empty() ? nextFreeId(vehicle_records_, next_vehicle_) : frame.frame_id;
  checkFrameId(vehicle_records_, id, std::string(kVehicleSide) + " frame " + id);
  const fs::path side = fs::path(root_) / kVehicleSide;

  SpdVehicleFrame r;
  r.frame_id = id;
  r.sequence_id = sequence_id_;
  r.intersection_loc = intersection_loc_;
  r.pointcloud_timestamp_us = frame.pointcloud_timestamp_us;
  r.pointcloud_path = "velodyne/" + id + ".pcd";
  r.calib_lidar_to_novatel_path = "calib/lidar_to_novatel/" + id + ".json";
  r.calib_novatel_to_world_path = "calib/novatel_to_world/" + id + ".json";
  r.label_lidar_std_path = "label/lidar/" + id + ".json";

  PointCloud cloud = frame.cloud;
  if (!cloud.hasTimestamp())
    cloud.timestamp.assign(cloud.size(), frame.pointcloud_timestamp_us * 1e-6);
  writePcd((side / r.pointcloud_path).string(), cloud, PcdLayout::kVehicle, PcdEncoding::kBinaryCompressed);
  writeTransform((side / r.calib_lidar_to_novatel_path).string(), frame.lidar_to_novatel, true);
  writeTransform((side / r.calib_novatel_to_world_path).string(), frame.novatel_to_world, false);
  writeLabels((side / r.label_lidar_std_path).string(), frame.lidar_labels);
  if (frame.camera)
  {
    r.image_timestamp_us = frame.camera->image_timestamp_us;
    r.image_path = "image/" + id + ".jpg";
    r.calib_camera_intrinsic_path = "calib/camera_intrinsic/" + id + ".json";
    r.calib_lidar_to_camera_path = "calib/lidar_to_camera/" + id + ".json";
    r.label_camera_std_path = "label/camera/" + id + ".json";
    writeImage((side / r.image_path).string(), frame.camera->image);
    writeCameraIntrinsic((side / r.calib_camera_intrinsic_path).string(), frame.camera->intrinsic);
    writeTransform((side / r.calib_lidar_to_camera_path).string(), frame.camera->lidar_to_camera, false);
    writeLabels((side / r.label_camera_std_path).string(), frame.camera->labels);
  }
  vehicle_records_.push_back(std::move(r));
  return id;
}

std::string SpdWriter::addInfrastructureFrame(const SpdInfraFrameData& frame)
{
  if (!in_sequence_)
    throw Error(root_, "sequence_id", "addInfrastructureFrame outside beginSequence/endSequence");
  const std::string id = frame.frame_id.empty() ? nextFreeId(infra_records_, next_infra_) : frame.frame_id;
  checkFrameId(infra_records_, id, std::string(kInfraSide) + " frame " + id);
  const fs::path side = fs::path(root_) / kInfraSide;

  SpdInfraFrame r;
  r.frame_id = id;
  r.sequence_id = sequence_id_;
  r.intersection_loc = intersection_loc_;
  r.pointcloud_timestamp_us = frame.pointcloud_timestamp_us;
  r.pointcloud_path = "velodyne/" + id + ".pcd";
  r.calib_virtuallidar_to_world_path = "calib/virtuallidar_to_world/" + id + ".json";
  r.label_lidar_std_path = "label/virtuallidar/" + id + ".json";
  r.camera_ip = frame.camera_ip;
  r.camera_id = frame.camera_id;
  r.lidar_id = frame.lidar_id;

  writePcd((side / r.pointcloud_path).string(), frame.cloud, PcdLayout::kInfrastructure,
           PcdEncoding::kBinaryCompressed);
  writeTransform((side / r.calib_virtuallidar_to_world_path).string(), frame.virtuallidar_to_world, false);
  writeLabels((side / r.label_lidar_std_path).string(), frame.lidar_labels);
  if (frame.camera)
  {
    r.image_timestamp_us = frame.camera->image_timestamp_us;
    r.image_path = "image/" + id + ".jpg";
    r.calib_camera_intrinsic_path = "calib/camera_intrinsic/" + id + ".json";
    r.calib_virtuallidar_to_camera_path = "calib/virtuallidar_to_camera/" + id + ".json";
    r.label_camera_std_path = "label/camera/" + id + ".json";
    writeImage((side / r.image_path).string(), frame.camera->image);
    writeCameraIntrinsic((side / r.calib_camera_intrinsic_path).string(), frame.camera->intrinsic);
    writeTransform((side / r.calib_virtuallidar_to_camera_path).string(), frame.camera->lidar_to_camera, false);
    writeLabels((side / r.label_camera_std_path).string(), frame.camera->labels);
  }
  infra_records_.push_back(std::move(r));
  return id;
}

void SpdWriter::addCooperativePair(const SpdCooperativePairData& pair)
{
  if (!in_sequence_)
    throw Error(root_, "vehicle_frame", "addCooperativePair outside beginSequence/endSequence");
  if (!inRange(vehicle_records_, sequence_vehicle_begin_, pair.vehicle_frame))
    throw Error(root_, "vehicle_frame", "frame " + pair.vehicle_frame + " is not in sequence " + sequence_id_);
  if (!inRange(infra_records_, sequence_infra_begin_, pair.infrastructure_frame))
    throw Error(root_, "infrastructure_frame",
                "frame " + pair.infrastructure_frame + " is not in sequence " + sequence_id_);
  for (const auto& p : pair_records_)
    if (p.vehicle_frame == pair.vehicle_frame)
      throw Error(root_, "vehicle_frame", "vehicle frame " + pair.vehicle_frame + " paired twice");
  writeLabels((fs::path(root_) / kCooperative / "label" / (pair.vehicle_frame + ".json")).string(), pair.labels);
  SpdCooperativePair r;
  r.vehicle_frame = pair.vehicle_frame;
  r.infrastructure_frame = pair.infrastructure_frame;
  r.vehicle_sequence = sequence_id_;
  r.infrastructure_sequence = sequence_id_;
  r.system_error_offset = pair.system_error_offset;
  pair_records_.push_back(std::move(r));
}

void SpdWriter::endSequence()
{
  if (!in_sequence_)
    return;
  const auto span = [](auto& records, std::size_t begin)
  {
    std::vector<std::size_t> order;
    for (std::size_t i = begin; i < records.size(); ++i)
      order.push_back(i);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b)
                     { return records[a].pointcloud_timestamp_us < records[b].pointcloud_timestamp_us; });
    return order;
  };
  const auto veh = span(vehicle_records_, sequence_vehicle_begin_);
  for (std::size_t i : veh)
  {
    vehicle_records_[i].start_frame_id = vehicle_records_[veh.front()].frame_id;
    vehicle_records_[i].end_frame_id = vehicle_records_[veh.back()].frame_id;
    vehicle_records_[i].num_frames = static_cast<int>(veh.size());
  }
  const auto inf = span(infra_records_, sequence_infra_begin_);
  for (std::size_t i : inf)
  {
    infra_records_[i].valid_frames_splits = {
        {infra_records_[inf.front()].frame_id, infra_records_[inf.back()].frame_id}};
    infra_records_[i].num_frames = static_cast<int>(inf.size());
  }
  in_sequence_ = false;
}

void SpdWriter::writeMap(const HdMap& map)
{
  if (map.location.empty())
    throw Error(root_, "location", "map without a location name");
  writeHdMap((fs::path(root_) / "maps" / (map.location + ".json")).string(), map);
}

void SpdWriter::setSplit(const SpdSplit& split)
{
  split_ = split;
}

void SpdWriter::finish()
{
  if (finished_)
    return;
  endSequence();
  const auto ts = [](std::int64_t us) { return std::to_string(us); };
  Json veh = Json::array();
  for (const auto& r : vehicle_records_)
    veh.push_back({{"image_path", r.image_path},
                   {"pointcloud_path", r.pointcloud_path},
                   {"calib_camera_intrinsic_path", r.calib_camera_intrinsic_path},
                   {"calib_lidar_to_camera_path", r.calib_lidar_to_camera_path},
                   {"calib_lidar_to_novatel_path", r.calib_lidar_to_novatel_path},
                   {"calib_novatel_to_world_path", r.calib_novatel_to_world_path},
                   {"label_camera_std_path", r.label_camera_std_path},
                   {"label_lidar_std_path", r.label_lidar_std_path},
                   {"intersection_loc", r.intersection_loc},
                   {"image_timestamp", ts(r.image_timestamp_us)},
                   {"pointcloud_timestamp", ts(r.pointcloud_timestamp_us)},
                   {"frame_id", r.frame_id},
                   {"start_frame_id", r.start_frame_id},
                   {"end_frame_id", r.end_frame_id},
                   {"num_frames", r.num_frames},
                   {"sequence_id", r.sequence_id}});
  Json inf = Json::array();
  for (const auto& r : infra_records_)
  {
    Json splits = Json::array();
    for (const auto& s : r.valid_frames_splits)
      splits.push_back({{"start_frame_id", s.start_frame_id}, {"end_frame_id", s.end_frame_id}});
    inf.push_back({{"image_path", r.image_path},
                   {"pointcloud_path", r.pointcloud_path},
                   {"calib_camera_intrinsic_path", r.calib_camera_intrinsic_path},
                   {"calib_virtuallidar_to_camera_path", r.calib_virtuallidar_to_camera_path},
                   {"calib_virtuallidar_to_world_path", r.calib_virtuallidar_to_world_path},
                   {"label_camera_std_path", r.label_camera_std_path},
                   {"label_lidar_std_path", r.label_lidar_std_path},
                   {"intersection_loc", r.intersection_loc},
                   {"camera_ip", r.camera_ip},
                   {"camera_id", r.camera_id},
                   {"lidar_id", r.lidar_id},
                   {"image_timestamp", ts(r.image_timestamp_us)},
                   {"pointcloud_timestamp", ts(r.pointcloud_timestamp_us)},
                   {"frame_id", r.frame_id},
                   {"valid_frames_splits", splits},
                   {"num_frames", r.num_frames},
                   {"sequence_id", r.sequence_id}});
  }
  Json coop = Json::array();
  for (const auto& r : pair_records_)
    coop.push_back({{"vehicle_frame", r.vehicle_frame},
                    {"infrastructure_frame", r.infrastructure_frame},
                    {"vehicle_sequence", r.vehicle_sequence},
                    {"infrastructure_sequence", r.infrastructure_sequence},
                    {"system_error_offset",
                     {{"delta_x", r.system_error_offset.delta_x}, {"delta_y", r.system_error_offset.delta_y}}}});
  detail::writeJsonFile((fs::path(root_) / kVehicleSide / "data_info.json").string(), veh);
  detail::writeJsonFile((fs::path(root_) / kInfraSide / "data_info.json").string(), inf);
  detail::writeJsonFile((fs::path(root_) / kCooperative / "data_info.json").string(), coop);
  if (split_)
    writeSpdSplit((fs::path(root_) / kSpdSplitFileName).string(), *split_);
  finished_ = true;
}

}  // namespace data
}  // namespace dh_vlm
