// V2X-Seq-SPD reader: data_info records, sequences, pairs and per-frame loaders.
#include "dh_vlm/data/spd_dataset.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "json_util.h"

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <filesystem>
#include <set>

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

SpdSplitPart parseSplitPart(const Json& j, const std::string& key, const std::string& path)
{
  SpdSplitPart part;
  if (!detail::hasMember(j, key))
    return part;
  const Json& p = j.at(key);
  for (const auto& [name, dst] : {std::pair<const char*, std::vector<std::string>*>{"train", &part.train},
                                  {"val", &part.val},
                                  {"test", &part.test}})
  {
    if (!detail::hasMember(p, name))
      continue;
    const Json& list = p.at(name);
    const std::string f = key + "." + name;
    if (!list.is_array())
      throw Error(path, f, "expected a list of sequence ids");
    for (std::size_t i = 0; i < list.size(); ++i)
      dst->push_back(detail::toString(list[i], path, detail::indexField(f, i)));
  }
  return part;
}

Json splitPartToJson(const SpdSplitPart& part)
{
  return {{"train", part.train}, {"val", part.val}, {"test", part.test}};
}

std::string infoFile(const std::string& side)
{
  return side + "/data_info.json";
}

const Json& readInfoList(const std::string& path, Json& storage)
{
  storage = detail::readJsonFile(path);
  if (!storage.is_array())
    throw Error(path, "", "expected a JSON list of records");
  return storage;
}
}  // namespace

SpdSplit readSpdSplit(const std::string& path)
{
  const Json j = detail::readJsonFile(path);
  if (!j.is_object())
    throw Error(path, "", "expected a JSON object");
  if (!detail::hasMember(j, "cooperative_split"))
    throw Error(path, "cooperative_split", "missing");
  SpdSplit s;
  s.batch_split = parseSplitPart(j, "batch_split", path);
  s.vehicle_split = parseSplitPart(j, "vehicle_split", path);
  s.infrastructure_split = parseSplitPart(j, "infrastructure_split", path);
  s.cooperative_split = parseSplitPart(j, "cooperative_split", path);
  return s;
}

void writeSpdSplit(const std::string& path, const SpdSplit& split)
{
  const Json j = {{"batch_split", splitPartToJson(split.batch_split)},
                  {"vehicle_split", splitPartToJson(split.vehicle_split)},
                  {"infrastructure_split", splitPartToJson(split.infrastructure_split)},
                  {"cooperative_split", splitPartToJson(split.cooperative_split)}};
  detail::writeJsonFile(path, j);
}

Eigen::Isometry3d VehicleCalib::lidarToWorld() const
{
  return vehicleLidarToWorld(lidar_to_novatel, novatel_to_world);
}

SpdDataset::SpdDataset(const std::string& root, const DatasetOptions& options) : root_(root), options_(options)
{
  if (!fs::is_directory(root_))
    throw Error(root_, "", "data set folder not found");
  readVehicleInfo();
  readInfraInfo();
  readCooperativeInfo();
  buildSequences();
}

std::string SpdDataset::resolve(const std::string& side, const std::string& path) const
{
  if (path.empty())
    return path;
  const fs::path p(path);
  if (p.is_absolute())
    return path;
  if (path.rfind(side + "/", 0) == 0)
    return (fs::path(root_) / p).string();
  return (fs::path(root_) / side / p).string();
}

bool SpdDataset::checkFile(const std::string& side, const std::string& path, const std::string& info_file,
                           const std::string& field, const std::string& frame_id)
{
  if (path.empty())
    return true;
  const std::string full = resolve(side, path);
  if (detail::fileExists(full))
    return true;
  if (!options_.skip_missing)
    throw Error(full, info_file + " " + field, "file not found");
  skipped_.reasons.push_back(side + " frame " + frame_id + ": " + full + ": " + info_file + " " + field +
                             ": file not found");
  return false;
}

void SpdDataset::readVehicleInfo()
{
  const std::string file = infoFile(kVehicleSide);
  const std::string path = (fs::path(root_) / file).string();
  Json storage;
  const Json& list = readInfoList(path, storage);
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const Json& r = list[i];
    const std::string p = detail::indexField("", i);
    SpdVehicleFrame f;
    f.frame_id = detail::stringAt(r, "frame_id", path, p);
    f.sequence_id = detail::stringAt(r, "sequence_id", path, p);
    f.intersection_loc = detail::optionalStringAt(r, "intersection_loc", path, p);
    f.pointcloud_timestamp_us =
        detail::toTimestampUs(detail::member(r, "pointcloud_timestamp", path, p), path, p + ".pointcloud_timestamp");
    if (detail::hasMember(r, "image_timestamp"))
      f.image_timestamp_us = detail::toTimestampUs(r.at("image_timestamp"), path, p + ".image_timestamp");
    f.pointcloud_path = detail::stringAt(r, "pointcloud_path", path, p);
    f.calib_lidar_to_novatel_path = detail::stringAt(r, "calib_lidar_to_novatel_path", path, p);
    f.calib_novatel_to_world_path = detail::stringAt(r, "calib_novatel_to_world_path", path, p);
    f.image_path = detail::optionalStringAt(r, "image_path", path, p);
    f.calib_camera_intrinsic_path = detail::optionalStringAt(r, "calib_camera_intrinsic_path", path, p);
    f.calib_lidar_to_camera_path = detail::optionalStringAt(r, "calib_lidar_to_camera_path", path, p);
    f.label_camera_std_path = detail::optionalStringAt(r, "label_camera_std_path", path, p);
    f.label_lidar_std_path = detail::optionalStringAt(r, "label_lidar_std_path", path, p);
    f.start_frame_id = detail::optionalStringAt(r, "start_frame_id", path, p);
    f.end_frame_id = detail::optionalStringAt(r, "end_frame_id", path, p);
    if (detail::hasMember(r, "num_frames"))
      f.num_frames = detail::toInt(r.at("num_frames"), path, p + ".num_frames");
    if (vehicle_index_.count(f.frame_id) != 0)
      throw Error(path, p + ".frame_id", "duplicate frame id " + f.frame_id);

    // image_path is not checked: images are a separate download of the release (see
    // SpdDataset's constructor).
    bool ok = true;
    for (const auto& [field, value] :
         {std::pair<const char*, const std::string*>{"pointcloud_path", &f.pointcloud_path},
          {"calib_lidar_to_novatel_path", &f.calib_lidar_to_novatel_path},
          {"calib_novatel_to_world_path", &f.calib_novatel_to_world_path},
          {"label_lidar_std_path", &f.label_lidar_std_path},
          {"calib_camera_intrinsic_path", &f.calib_camera_intrinsic_path},
          {"calib_lidar_to_camera_path", &f.calib_lidar_to_camera_path},
          {"label_camera_std_path", &f.label_camera_std_path}})
      ok = ok && checkFile(kVehicleSide, *value, file, p + "." + field, f.frame_id);
    if (!ok)
      continue;
    vehicle_index_[f.frame_id] = vehicle_frames_.size();
    vehicle_frames_.push_back(std::move(f));
  }
}

void SpdDataset::readInfraInfo()
{
  const std::string file = infoFile(kInfraSide);
  const std::string path = (fs::path(root_) / file).string();
  Json storage;
  const Json& list = readInfoList(path, storage);
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const Json& r = list[i];
    const std::string p = detail::indexField("", i);
    SpdInfraFrame f;
    f.frame_id = detail::stringAt(r, "frame_id", path, p);
    f.sequence_id = detail::stringAt(r, "sequence_id", path, p);
    f.intersection_loc = detail::optionalStringAt(r, "intersection_loc", path, p);
    f.pointcloud_timestamp_us =
        detail::toTimestampUs(detail::member(r, "pointcloud_timestamp", path, p), path, p + ".pointcloud_timestamp");
    if (detail::hasMember(r, "image_timestamp"))
      f.image_timestamp_us = detail::toTimestampUs(r.at("image_timestamp"), path, p + ".image_timestamp");
    f.pointcloud_path = detail::stringAt(r, "pointcloud_path", path, p);
    f.calib_virtuallidar_to_world_path = detail::stringAt(r, "calib_virtuallidar_to_world_path", path, p);
    f.image_path = detail::optionalStringAt(r, "image_path", path, p);
    f.calib_camera_intrinsic_path = detail::optionalStringAt(r, "calib_camera_intrinsic_path", path, p);
    f.calib_virtuallidar_to_camera_path = detail::optionalStringAt(r, "calib_virtuallidar_to_camera_path", path, p);
    f.label_camera_std_path = detail::optionalStringAt(r, "label_camera_std_path", path, p);
    f.label_lidar_std_path = detail::optionalStringAt(r, "label_lidar_std_path", path, p);
    f.camera_ip = detail::optionalStringAt(r, "camera_ip", path, p);
    f.camera_id = detail::optionalStringAt(r, "camera_id", path, p);
    f.lidar_id = detail::optionalStringAt(r, "lidar_id", path, p);
    if (detail::hasMember(r, "valid_frames_splits"))
    {
      const Json& splits = r.at("valid_frames_splits");
      const std::string fs_field = p + ".valid_frames_splits";
      if (!splits.is_array())
        throw Error(path, fs_field, "expected a list of {start_frame_id, end_frame_id}");
      for (std::size_t k = 0; k < splits.size(); ++k)
      {
        const std::string sp = detail::indexField(fs_field, k);
        f.valid_frames_splits.push_back({detail::stringAt(splits[k], "start_frame_id", path, sp),
                                         detail::stringAt(splits[k], "end_frame_id", path, sp)});
      }
    }
    if (detail::hasMember(r, "num_frames"))
      f.num_frames = detail::toInt(r.at("num_frames"), path, p + ".num_frames");
    if (infra_index_.count(f.frame_id) != 0)
      throw Error(path, p + ".frame_id", "duplicate frame id " + f.frame_id);

    bool ok = true;  // image_path not checked, as on the vehicle side
    for (const auto& [field, value] :
         {std::pair<const char*, const std::string*>{"pointcloud_path", &f.pointcloud_path},
          {"calib_virtuallidar_to_world_path", &f.calib_virtuallidar_to_world_path},
          {"label_lidar_std_path", &f.label_lidar_std_path},
          {"calib_camera_intrinsic_path", &f.calib_camera_intrinsic_path},
          {"calib_virtuallidar_to_camera_path", &f.calib_virtuallidar_to_camera_path},
          {"label_camera_std_path", &f.label_camera_std_path}})
      ok = ok && checkFile(kInfraSide, *value, file, p + "." + field, f.frame_id);
    if (!ok)
      continue;
    infra_index_[f.frame_id] = infra_frames_.size();
    infra_frames_.push_back(std::move(f));
  }
}

void SpdDataset::readCooperativeInfo()
{
  const std::string file = infoFile(kCooperative);
  const std::string path = (fs::path(root_) / file).string();
  Json storage;
  const Json& list = readInfoList(path, storage);
  for (std::size_t i = 0; i < list.size(); ++i)
  {
    const Json& r = list[i];
    const std::string p = detail::indexField("", i);
    SpdCooperativePair c;
    c.vehicle_frame = detail::stringAt(r, "vehicle_frame", path, p);
    c.infrastructure_frame = detail::stringAt(r, "infrastructure_frame", path, p);
    c.vehicle_sequence = detail::optionalStringAt(r, "vehicle_sequence", path, p);
    c.infrastructure_sequence = detail::optionalStringAt(r, "infrastructure_sequence", path, p);
    if (detail::hasMember(r, "system_error_offset"))
    {
      const Json& o = r.at("system_error_offset");
      const std::string op = p + ".system_error_offset";
      // Some records carry "" for an unmeasured offset; that means zero.
      if (!(o.is_string() && o.get<std::string>().empty()))
      {
        c.system_error_offset.delta_x = detail::numberAt(o, "delta_x", path, op);
        c.system_error_offset.delta_y = detail::numberAt(o, "delta_y", path, op);
      }
    }
    const auto refer =
        [&](const std::map<std::string, std::size_t>& index, const std::string& id, const std::string& field)
    {
      if (index.count(id) != 0)
        return true;
      if (!options_.skip_missing)
        throw Error(path, p + "." + field, "frame " + id + " is not in that side's data_info.json");
      skipped_.reasons.push_back("cooperative pair " + c.vehicle_frame + "/" + c.infrastructure_frame + ": " + file +
                                 " " + p + "." + field + ": frame " + id + " missing");
      return false;
    };
    if (!refer(vehicle_index_, c.vehicle_frame, "vehicle_frame") ||
        !refer(infra_index_, c.infrastructure_frame, "infrastructure_frame"))
      continue;
    if (!checkFile(kCooperative, "label/" + c.vehicle_frame + ".json", file, p + ".vehicle_frame (label)",
                   c.vehicle_frame))
      continue;
    if (pair_index_.count(c.vehicle_frame) != 0)
      throw Error(path, p + ".vehicle_frame", "vehicle frame " + c.vehicle_frame + " paired twice");
    pair_index_[c.vehicle_frame] = pairs_.size();
    pairs_.push_back(std::move(c));
  }
}

void SpdDataset::buildSequences()
{
  for (std::size_t i = 0; i < vehicle_frames_.size(); ++i)
  {
    SpdSequence& s = sequences_[vehicle_frames_[i].sequence_id];
    s.sequence_id = vehicle_frames_[i].sequence_id;
    if (s.intersection_loc.empty())
      s.intersection_loc = vehicle_frames_[i].intersection_loc;
    s.vehicle_frames.push_back(i);
  }
  for (auto& [id, s] : sequences_)
  {
    std::stable_sort(s.vehicle_frames.begin(), s.vehicle_frames.end(),
                     [this](std::size_t a, std::size_t b) {
                       return vehicle_frames_[a].pointcloud_timestamp_us < vehicle_frames_[b].pointcloud_timestamp_us;
                     });
    std::set<std::string> infra_sequences;
    for (std::size_t v : s.vehicle_frames)
    {
      const auto it = pair_index_.find(vehicle_frames_[v].frame_id);
      if (it == pair_index_.end())
        continue;
      s.cooperative_pairs.push_back(it->second);
      const SpdCooperativePair& pair = pairs_[it->second];
      infra_sequences.insert(pair.infrastructure_sequence.empty()
                                 ? infra_frames_[infra_index_.at(pair.infrastructure_frame)].sequence_id
                                 : pair.infrastructure_sequence);
    }
    if (infra_sequences.empty())
      infra_sequences.insert(id);
    for (std::size_t k = 0; k < infra_frames_.size(); ++k)
      if (infra_sequences.count(infra_frames_[k].sequence_id) != 0)
        s.infrastructure_frames.push_back(k);
    std::stable_sort(s.infrastructure_frames.begin(), s.infrastructure_frames.end(),
                     [this](std::size_t a, std::size_t b)
                     { return infra_frames_[a].pointcloud_timestamp_us < infra_frames_[b].pointcloud_timestamp_us; });
  }
}

std::vector<std::string> SpdDataset::sequenceIds() const
{
  std::vector<std::string> out;
  for (const auto& entry : sequences_)
    out.push_back(entry.first);
  return out;
}

const SpdSequence& SpdDataset::sequence(const std::string& sequence_id) const
{
  const auto it = sequences_.find(sequence_id);
  if (it == sequences_.end())
    throw Error(root_, "sequence_id", "no sequence " + sequence_id);
  return it->second;
}

const SpdVehicleFrame& SpdDataset::vehicleFrame(const std::string& frame_id) const
{
  const auto it = vehicle_index_.find(frame_id);
  if (it == vehicle_index_.end())
    throw Error(root_ + "/" + infoFile(kVehicleSide), "frame_id", "no vehicle frame " + frame_id);
  return vehicle_frames_[it->second];
}

const SpdInfraFrame& SpdDataset::infrastructureFrame(const std::string& frame_id) const
{
  const auto it = infra_index_.find(frame_id);
  if (it == infra_index_.end())
    throw Error(root_ + "/" + infoFile(kInfraSide), "frame_id", "no infrastructure frame " + frame_id);
  return infra_frames_[it->second];
}

const SpdCooperativePair* SpdDataset::pairOfVehicleFrame(const std::string& vehicle_frame_id) const
{
  const auto it = pair_index_.find(vehicle_frame_id);
  return it == pair_index_.end() ? nullptr : &pairs_[it->second];
}

PointCloud SpdDataset::loadVehicleCloud(const SpdVehicleFrame& frame) const
{
  return readPcd(resolve(kVehicleSide, frame.pointcloud_path));
}

PointCloud SpdDataset::loadInfrastructureCloud(const SpdInfraFrame& frame) const
{
  return readPcd(resolve(kInfraSide, frame.pointcloud_path));
}

std::vector<Label> SpdDataset::loadVehicleLidarLabels(const SpdVehicleFrame& frame) const
{
  return frame.label_lidar_std_path.empty() ? std::vector<Label>()
                                            : readLabels(resolve(kVehicleSide, frame.label_lidar_std_path));
}

std::vector<Label> SpdDataset::loadVehicleCameraLabels(const SpdVehicleFrame& frame) const
{
  return frame.label_camera_std_path.empty() ? std::vector<Label>()
                                             : readLabels(resolve(kVehicleSide, frame.label_camera_std_path));
}

std::vector<Label> SpdDataset::loadInfrastructureLidarLabels(const SpdInfraFrame& frame) const
{
  return frame.label_lidar_std_path.empty() ? std::vector<Label>()
                                            : readLabels(resolve(kInfraSide, frame.label_lidar_std_path));
}

std::vector<Label> SpdDataset::loadInfrastructureCameraLabels(const SpdInfraFrame& frame) const
{
  return frame.label_camera_std_path.empty() ? std::vector<Label>()
                                             : readLabels(resolve(kInfraSide, frame.label_camera_std_path));
}

std::vector<Label> SpdDataset::loadCooperativeLabels(const SpdCooperativePair& pair) const
{
  return readLabels(resolve(kCooperative, "label/" + pair.vehicle_frame + ".json"));
}

VehicleCalib SpdDataset::loadVehicleCalib(const SpdVehicleFrame& frame) const
{
  VehicleCalib c;
  c.lidar_to_novatel = readLidarToNovatel(resolve(kVehicleSide, frame.calib_lidar_to_novatel_path));
  c.novatel_to_world = readTransform(resolve(kVehicleSide, frame.calib_novatel_to_world_path));
  if (!frame.calib_lidar_to_camera_path.empty())
    c.lidar_to_camera = readTransform(resolve(kVehicleSide, frame.calib_lidar_to_camera_path));
  if (!frame.calib_camera_intrinsic_path.empty())
    c.camera_intrinsic = readCameraIntrinsic(resolve(kVehicleSide, frame.calib_camera_intrinsic_path));
  return c;
}

InfraCalib SpdDataset::loadInfrastructureCalib(const SpdInfraFrame& frame) const
{
  InfraCalib c;
  c.virtuallidar_to_world = readTransform(resolve(kInfraSide, frame.calib_virtuallidar_to_world_path));
  if (!frame.calib_virtuallidar_to_camera_path.empty())
    c.virtuallidar_to_camera = readTransform(resolve(kInfraSide, frame.calib_virtuallidar_to_camera_path));
  if (!frame.calib_camera_intrinsic_path.empty())
    c.camera_intrinsic = readCameraIntrinsic(resolve(kInfraSide, frame.calib_camera_intrinsic_path));
  return c;
}

namespace
{
cv::Mat readImage(const std::string& path)
{
  if (!detail::fileExists(path))
    throw Error(path, "image_path", "file not found");
  cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
  if (image.empty())
    throw Error(path, "image_path", "OpenCV could not decode the image");
  return image;
}
}  // namespace

cv::Mat SpdDataset::loadVehicleImage(const SpdVehicleFrame& frame) const
{
  return frame.image_path.empty() ? cv::Mat() : readImage(resolve(kVehicleSide, frame.image_path));
}

cv::Mat SpdDataset::loadInfrastructureImage(const SpdInfraFrame& frame) const
{
  return frame.image_path.empty() ? cv::Mat() : readImage(resolve(kInfraSide, frame.image_path));
}

HdMap SpdDataset::loadMap(const std::string& location) const
{
  return readHdMap((fs::path(root_) / "maps" / (location + ".json")).string());
}

bool SpdDataset::hasMap(const std::string& location) const
{
  return detail::fileExists((fs::path(root_) / "maps" / (location + ".json")).string());
}

std::optional<SpdSplit> SpdDataset::loadSplit() const
{
  const std::string path = (fs::path(root_) / kSpdSplitFileName).string();
  if (!detail::fileExists(path))
    return std::nullopt;
  return readSpdSplit(path);
}

Eigen::Isometry3d SpdDataset::infraToVehicleLidar(const SpdCooperativePair& pair) const
{
  const VehicleCalib v = loadVehicleCalib(vehicleFrame(pair.vehicle_frame));
  const InfraCalib i = loadInfrastructureCalib(infrastructureFrame(pair.infrastructure_frame));
  return infraLidarToVehicleLidar(i.virtuallidar_to_world, v.lidar_to_novatel, v.novatel_to_world,
                                  pair.system_error_offset, OffsetConvention::kSpd);
}

std::vector<TimedPose> SpdDataset::vehiclePoses(const std::string& sequence_id) const
{
  std::vector<TimedPose> out;
  for (std::size_t idx : sequence(sequence_id).vehicle_frames)
  {
    const SpdVehicleFrame& f = vehicle_frames_[idx];
    const VehicleCalib c = loadVehicleCalib(f);
    out.push_back({f.pointcloud_timestamp_us, c.lidarToWorld()});
  }
  return out;
}

std::vector<EgoFuture> SpdDataset::egoFutures(const std::string& sequence_id, const EgoFutureOptions& options) const
{
  const std::vector<TimedPose> poses = vehiclePoses(sequence_id);
  std::vector<EgoFuture> out;
  out.reserve(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i)
    out.push_back(computeEgoFuture(poses, i, options));
  return out;
}

}  // namespace data
}  // namespace dh_vlm
