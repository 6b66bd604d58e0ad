// DAIR-V2X / V2X-Seq-SPD -> rosbag writer (see include/dh_vlm/ros/dairv2x_bag.h for the tf
// tree and where the system_error_offset goes).
#include "dh_vlm/ros/dairv2x_bag.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <ros/serialization.h>
#include <rosbag/bag.h>
#include <tf2_msgs/TFMessage.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
// Two calibrations count as the same when they differ by less than this (m, rad).
constexpr double kSameTranslation = 1e-3;
constexpr double kSameRotation = 1e-4;
// Height of the vehicle roof LiDAR above the road (m; docs/architecture.md, "Frames"): places
// the map's rviz lines at road height.
constexpr double kVehicleLidarHeight = 1.95;

bool sameTransform(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
{
  const Eigen::Isometry3d d = a.inverse() * b;
  return d.translation().norm() < kSameTranslation && Eigen::AngleAxisd(d.rotation()).angle() < kSameRotation;
}

// Records messages into a bag and keeps the per-topic statistics and time range.
class BagRecorder
{
public:
  BagRecorder(const std::string& path, BagSummary& summary) : summary_(summary)
  {
    const std::filesystem::path parent = std::filesystem::path(path).parent_path();
    if (!parent.empty())
    {
      std::filesystem::create_directories(parent);
    }
    try
    {
      bag_.open(path, rosbag::bagmode::Write);
    }
    catch (const rosbag::BagException& e)
    {
      throw Error(path, "", std::string("cannot open the bag for writing: ") + e.what());
    }
    summary_.bag_path = path;
  }

  template <class M>
  void write(const std::string& topic, const ros::Time& time, const M& msg, bool latched = false)
  {
    if (latched)
    {
      // rosbag play re-publishes a topic latched when its connection header says so; that is
      // what /tf_static needs for listeners that start after the first message.
      auto header = boost::make_shared<ros::M_string>();
      (*header)["callerid"] = "/dairv2x_to_bag";
      (*header)["latching"] = "1";
      (*header)["type"] = ros::message_traits::datatype(msg);
      (*header)["md5sum"] = ros::message_traits::md5sum(msg);
      (*header)["message_definition"] = ros::message_traits::definition(msg);
      bag_.write(topic, time, msg, header);
    }
    else
    {
      bag_.write(topic, time, msg);
    }
    TopicStats& stats = summary_.topics[topic];
    ++stats.messages;
    stats.bytes += ros::serialization::serializationLength(msg);
    if (summary_.start.isZero() || time < summary_.start)
    {
      summary_.start = time;
    }
    if (time > summary_.end)
    {
      summary_.end = time;
    }
  }

  void close()
  {
    bag_.close();
    summary_.file_bytes = std::filesystem::file_size(summary_.bag_path);
  }

private:
  rosbag::Bag bag_;
  BagSummary& summary_;
};

std_msgs::Header makeHeader(const ros::Time& stamp, const std::string& frame)
{
  std_msgs::Header header;
  header.stamp = stamp;
  header.frame_id = frame;
  return header;
}

// Runs `load` for one frame; with skip_missing a dh_vlm::Error skips the frame (false), else
// it propagates.
template <class F>
bool tryFrame(const BagWriterOptions& options, BagSummary& summary, const std::string& what, F&& load)
{
  try
  {
    load();
    return true;
  }
  catch (const Error& e)
  {
    if (!options.skip_missing)
    {
      throw;
    }
    ++summary.skipped_frames;
    summary.skip_reasons.push_back(what + ": " + e.what());
    return false;
  }
}

tf2_msgs::TFMessage tfMessage(std::vector<geometry_msgs::TransformStamped> transforms)
{
  tf2_msgs::TFMessage msg;
  msg.transforms = std::move(transforms);
  return msg;
}

// The labels of one frame twice: rviz markers and the typed list evaluation reads.
void writeGroundTruth(BagRecorder& bag, const char* markers_topic, const char* list_topic, const ros::Time& stamp,
                      const std::vector<data::Label>& labels, const std::string& frame, LabelSet set)
{
  const std_msgs::Header header = makeHeader(stamp, frame);
  bag.write(markers_topic, stamp, toBoxMarkers(labels, header));
  bag.write(list_topic, stamp, toGroundTruthObjectsMsg(labels, header, set));
}

// Camera images are a separate download of the DAIR-V2X releases, so a root may lack them: a
// missing image file leaves only that image out (the frame's clouds, labels and tf are still
// written) and is reported in the summary, naming the file. An image that exists but does not
// decode is a broken frame like any other (`load` throws). file is the resolved path, empty
// when the record has no image.
template <class Load>
cv::Mat loadImageIfPresent(const std::string& file, const std::string& what, BagSummary& summary, Load&& load)
{
  if (file.empty())
  {
    return cv::Mat();
  }
  if (!std::filesystem::exists(file))
  {
    ++summary.missing_images;
    summary.skip_reasons.push_back(what + ": " + file + ": file not found (frame written without the image)");
    return cv::Mat();
  }
  return load();
}

}  // namespace

DatasetFormat parseDatasetFormat(const std::string& text)
{
  if (text == "spd")
  {
    return DatasetFormat::kSpd;
  }
  if (text == "dair-v2x-c")
  {
    return DatasetFormat::kDairV2xC;
  }
  throw Error("", "data set format", "unknown format '" + text + "' (expected spd or dair-v2x-c)");
}

Eigen::Isometry3d spdCorrectedNovatelToWorld(const Eigen::Isometry3d& novatel_to_world,
                                             const Eigen::Isometry3d& lidar_to_novatel,
                                             const data::SystemErrorOffset& offset)
{
  const Eigen::Isometry3d shift(Eigen::Translation3d(-offset.delta_x, -offset.delta_y, 0.0));
  return novatel_to_world * lidar_to_novatel * shift * lidar_to_novatel.inverse();
}

std::vector<data::SystemErrorOffset> spdOffsetsPerVehicleFrame(const data::SpdDataset& dataset,
                                                               const data::SpdSequence& sequence)
{
  const std::size_t n = sequence.vehicle_frames.size();
  std::vector<std::optional<data::SystemErrorOffset>> own(n);
  std::vector<std::int64_t> times(n);
  for (std::size_t i = 0; i < n; ++i)
  {
    const data::SpdVehicleFrame& frame = dataset.vehicleFrames()[sequence.vehicle_frames[i]];
    times[i] = frame.pointcloud_timestamp_us;
    if (const data::SpdCooperativePair* pair = dataset.pairOfVehicleFrame(frame.frame_id))
    {
      own[i] = pair->system_error_offset;
    }
  }
  std::vector<data::SystemErrorOffset> result(n);
  for (std::size_t i = 0; i < n; ++i)
  {
    if (own[i])
    {
      result[i] = *own[i];
      continue;
    }
    std::int64_t best = std::numeric_limits<std::int64_t>::max();
    for (std::size_t j = 0; j < n; ++j)
    {
      const std::int64_t gap = std::llabs(times[j] - times[i]);
      if (own[j] && gap < best)
      {
        best = gap;
        result[i] = *own[j];
      }
    }
  }
  return result;
}

namespace
{
// The per-sequence state every step of writeSpdSequenceBag reads: what is converted, how,
// and where the counts go.
struct SpdSequenceJob
{
  const data::SpdDataset& dataset;
  const data::SpdSequence& sequence;
  const BagWriterOptions& options;
  BagSummary& summary;
  std::size_t total = 0;  // vehicle + infrastructure frames, for the progress callback
  std::size_t done = 0;

  const data::SpdVehicleFrame& vehicleFrame(std::size_t i) const
  {
    return dataset.vehicleFrames()[sequence.vehicle_frames[i]];
  }
  const data::SpdInfraFrame& infraFrame(std::size_t i) const
  {
    return dataset.infrastructureFrames()[sequence.infrastructure_frames[i]];
  }
  // Called once per frame, written or not.
  void frameDone()
  {
    ++done;
    if (options.progress)
    {
      options.progress(done, total);
    }
  }
};

// Calibration of every frame of the sequence (nullopt where it failed under skip_missing),
// read before anything is written: the static transforms and the ego futures need all of it.
struct SpdSequenceCalibration
{
  std::vector<std::optional<data::VehicleCalib>> vehicle;  // like sequence.vehicle_frames
  std::vector<std::optional<data::InfraCalib>> infra;      // like sequence.infrastructure_frames

  // The first readable ones: they give the static transforms. nullptr when there is none
  // (readSequenceCalibration guarantees a vehicle one).
  const data::VehicleCalib* firstVehicle() const
  {
    return firstOf(vehicle);
  }
  const data::InfraCalib* firstInfra() const
  {
    return firstOf(infra);
  }

private:
  template <class C>
  static const C* firstOf(const std::vector<std::optional<C>>& list)
  {
    const auto it = std::find_if(list.begin(), list.end(), [](const auto& c) { return c.has_value(); });
    return it == list.end() ? nullptr : &**it;
  }
};

// The ego's LiDAR poses over the frames with calibration, and for each vehicle frame its index
// into them.
struct EgoTrack
{
  std::vector<data::TimedPose> poses;
  std::vector<std::size_t> pose_index;
};

SpdSequenceCalibration readSequenceCalibration(SpdSequenceJob& job, const std::string& sequence_id)
{
  SpdSequenceCalibration calib;
  calib.vehicle.resize(job.sequence.vehicle_frames.size());
  calib.infra.resize(job.sequence.infrastructure_frames.size());
  for (std::size_t i = 0; i < calib.vehicle.size(); ++i)
  {
    const data::SpdVehicleFrame& frame = job.vehicleFrame(i);
    tryFrame(job.options, job.summary, "vehicle frame " + frame.frame_id,
             [&]() { calib.vehicle[i] = job.dataset.loadVehicleCalib(frame); });
  }
  for (std::size_t i = 0; i < calib.infra.size(); ++i)
  {
    const data::SpdInfraFrame& frame = job.infraFrame(i);
    tryFrame(job.options, job.summary, "infrastructure frame " + frame.frame_id,
             [&]() { calib.infra[i] = job.dataset.loadInfrastructureCalib(frame); });
  }
  if (calib.firstVehicle() == nullptr)
  {
    throw Error(job.dataset.root(), "sequence " + sequence_id, "no vehicle frame with readable calibration");
  }
  return calib;
}

EgoTrack egoTrack(const SpdSequenceJob& job, const SpdSequenceCalibration& calib)
{
  EgoTrack track;
  track.pose_index.assign(calib.vehicle.size(), 0);
  for (std::size_t i = 0; i < calib.vehicle.size(); ++i)
  {
    if (calib.vehicle[i])
    {
      track.pose_index[i] = track.poses.size();
      data::TimedPose pose;
      pose.timestamp_us = job.vehicleFrame(i).pointcloud_timestamp_us;
      pose.lidar_to_world = calib.vehicle[i]->lidarToWorld();
      track.poses.push_back(pose);
    }
  }
  return track;
}

// Earliest sensor time of the sequence: the static transforms are stamped with it.
ros::Time sequenceStartStamp(const SpdSequenceJob& job)
{
  std::int64_t t0 = std::numeric_limits<std::int64_t>::max();
  for (std::size_t i : job.sequence.vehicle_frames)
  {
    t0 = std::min(t0, job.dataset.vehicleFrames()[i].pointcloud_timestamp_us);
  }
  for (std::size_t i : job.sequence.infrastructure_frames)
  {
    t0 = std::min(t0, job.dataset.infrastructureFrames()[i].pointcloud_timestamp_us);
  }
  return timeFromMicroseconds(t0);
}

// vehicle_novatel -> vehicle_lidar is written once (static) from the first frame; a warning
// says so when a later frame's mounting differs.
void warnIfLidarMountingVaries(SpdSequenceJob& job, const SpdSequenceCalibration& calib)
{
  for (std::size_t i = 0; i < calib.vehicle.size(); ++i)
  {
    if (calib.vehicle[i] && !sameTransform(calib.vehicle[i]->lidar_to_novatel, calib.firstVehicle()->lidar_to_novatel))
    {
      job.summary.warnings.push_back("lidar_to_novatel of vehicle frame " + job.vehicleFrame(i).frame_id +
                                     " differs from the sequence's first; the first is used (static)");
      return;
    }
  }
}

// The roadside LiDAR does not move, so its calibration is normally one value per sequence:
// then world -> infrastructure_lidar is static. Should it vary, each infrastructure sweep gets
// its own calibration on /tf at its time (what the devkit pairs use). Sets
// summary.infrastructure_pose_static.
void decideInfrastructurePoseStatic(SpdSequenceJob& job, const SpdSequenceCalibration& calib,
                                    const std::string& sequence_id)
{
  job.summary.infrastructure_pose_static = true;
  if (calib.firstInfra() == nullptr)
  {
    return;
  }
  for (std::size_t i = 0; i < calib.infra.size(); ++i)
  {
    if (calib.infra[i] &&
        !sameTransform(calib.infra[i]->virtuallidar_to_world, calib.firstInfra()->virtuallidar_to_world))
    {
      job.summary.infrastructure_pose_static = false;
      job.summary.warnings.push_back("virtuallidar_to_world varies within sequence " + sequence_id + " (frame " +
                                     job.infraFrame(i).frame_id + "): world -> " + kInfrastructureLidarFrame +
                                     " written per sweep on /tf");
      return;
    }
  }
}

void writeStaticTransforms(BagRecorder& bag, SpdSequenceJob& job, const SpdSequenceCalibration& calib,
                           const std::string& sequence_id, const ros::Time& stamp)
{
  std::vector<geometry_msgs::TransformStamped> statics;
  statics.push_back(
      toTransformStamped(calib.firstVehicle()->lidar_to_novatel, stamp, kVehicleNovatelFrame, kVehicleLidarFrame));
  if (calib.firstInfra() != nullptr)
  {
    if (job.summary.infrastructure_pose_static)
    {
      statics.push_back(
          toTransformStamped(calib.firstInfra()->virtuallidar_to_world, stamp, kWorldFrame, kInfrastructureLidarFrame));
    }
    if (job.options.images && calib.firstInfra()->virtuallidar_to_camera)
    {
      statics.push_back(toTransformStamped(calib.firstInfra()->virtuallidar_to_camera->inverse(), stamp,
                                           kInfrastructureLidarFrame, kInfrastructureCameraFrame));
    }
  }
  else
  {
    job.summary.warnings.push_back("sequence " + sequence_id + " has no infrastructure calibration: no " +
                                   std::string(kInfrastructureLidarFrame) + " frame");
  }
  if (job.options.images && calib.firstVehicle()->lidar_to_camera)
  {
    statics.push_back(toTransformStamped(calib.firstVehicle()->lidar_to_camera->inverse(), stamp, kVehicleLidarFrame,
                                         kVehicleCameraFrame));
  }
  bag.write(kTfStaticTopic, stamp, tfMessage(statics), true);
}

// The sequence's HD map on /map and its line lists on /map/markers, latched, once at the start,
// so that the bag replays without the data set. A sequence without a map file gets a warning
// and neither topic.
void writeMap(BagRecorder& bag, SpdSequenceJob& job, const SpdSequenceCalibration& calib, const ros::Time& stamp)
{
  const std::string& location = job.sequence.intersection_loc;
  if (location.empty() || !job.dataset.hasMap(location))
  {
    job.summary.warnings.push_back(
        "sequence " + job.summary.sequence_id + ": no HD map" +
        (location.empty() ? std::string(" (no intersection_loc)") : " maps/" + location + ".json") + ": no " +
        kMapTopic + " topic");
    return;
  }
  const data::HdMap map = job.dataset.loadMap(location);
  const std_msgs::Header header = makeHeader(stamp, kWorldFrame);
  bag.write(kMapTopic, stamp, toHdMapMsg(map, header), true);
  // World z is an elevation in the releases: draw the lines at the road below the ego's first
  // LiDAR pose rather than at z = 0.
  const double road_z = calib.firstVehicle()->lidarToWorld().translation().z() - kVehicleLidarHeight;
  bag.write(kMapMarkersTopic, stamp, toMapMarkers(map, header, road_z), true);
  job.summary.map_location = location;
}

void writeVehicleFrames(BagRecorder& bag, SpdSequenceJob& job, const SpdSequenceCalibration& calib, const EgoTrack& ego)
{
  const std::vector<data::SystemErrorOffset> offsets = spdOffsetsPerVehicleFrame(job.dataset, job.sequence);
  const Eigen::Isometry3d& lidar_to_novatel = calib.firstVehicle()->lidar_to_novatel;
  for (std::size_t i = 0; i < calib.vehicle.size(); ++i)
  {
    const data::SpdVehicleFrame& frame = job.vehicleFrame(i);
    if (!calib.vehicle[i])
    {
      job.frameDone();
      continue;
    }
    const ros::Time stamp = timeFromMicroseconds(frame.pointcloud_timestamp_us);
    data::PointCloud cloud;
    std::vector<data::Label> labels;
    cv::Mat image;
    const data::SpdCooperativePair* pair = job.dataset.pairOfVehicleFrame(frame.frame_id);
    const bool ok = tryFrame(job.options, job.summary, "vehicle frame " + frame.frame_id,
                             [&]()
                             {
                               cloud = job.dataset.loadVehicleCloud(frame);
                               // Cooperative labels are the cooperative ground truth (vehicle LiDAR frame, vehicle
                               // time); frames without a pair fall back to the vehicle side's own LiDAR labels.
                               labels = pair != nullptr ? job.dataset.loadCooperativeLabels(*pair)
                                                        : job.dataset.loadVehicleLidarLabels(frame);
                               if (job.options.images)
                               {
                                 image = loadImageIfPresent(job.dataset.resolve("vehicle-side", frame.image_path),
                                                            "vehicle image of frame " + frame.frame_id, job.summary,
                                                            [&]() { return job.dataset.loadVehicleImage(frame); });
                               }
                             });
    if (!ok)
    {
      job.frameDone();
      continue;
    }
    const Eigen::Isometry3d novatel_to_world =
        spdCorrectedNovatelToWorld(calib.vehicle[i]->novatel_to_world, lidar_to_novatel, offsets[i]);
    bag.write(kTfTopic, stamp,
              tfMessage({toTransformStamped(novatel_to_world, stamp, kWorldFrame, kVehicleNovatelFrame)}));
    bag.write(kVehiclePointsTopic, stamp, toPointCloud2(cloud, makeHeader(stamp, kVehicleLidarFrame)));
    writeGroundTruth(bag, kGroundTruthObjectsTopic, kGroundTruthObjectListTopic, stamp, labels, kVehicleLidarFrame,
                     pair != nullptr ? LabelSet::kCooperative : LabelSet::kVehicle);
    ++(pair != nullptr ? job.summary.cooperative_label_frames : job.summary.vehicle_label_frames);

    const data::EgoFuture future = data::computeEgoFuture(ego.poses, ego.pose_index[i]);
    const double speed = data::egoSpeed(ego.poses, ego.pose_index[i]);
    bag.write(kVehicleCommandTopic, stamp,
              toDrivingCommandMsg(future.command, speed, makeHeader(stamp, kVehicleLidarFrame)));
    bag.write(kGroundTruthEgoFutureTopic, stamp, toPath(future, makeHeader(stamp, kVehicleLidarFrame)));
    if (!image.empty())
    {
      const ros::Time image_stamp = timeFromMicroseconds(frame.image_timestamp_us);
      bag.write(kVehicleImageTopic, image_stamp, toImageMsg(image, makeHeader(image_stamp, kVehicleCameraFrame)));
    }
    ++job.summary.vehicle_frames;
    if (pair != nullptr)
    {
      ++job.summary.cooperative_frames;
    }
    job.frameDone();
  }
}

// Infrastructure frames, at their own times (asynchronous to the vehicle's, as recorded).
void writeInfrastructureFrames(BagRecorder& bag, SpdSequenceJob& job, const SpdSequenceCalibration& calib)
{
  for (std::size_t i = 0; i < calib.infra.size(); ++i)
  {
    const data::SpdInfraFrame& frame = job.infraFrame(i);
    if (!calib.infra[i])
    {
      job.frameDone();
      continue;
    }
    const ros::Time stamp = timeFromMicroseconds(frame.pointcloud_timestamp_us);
    data::PointCloud cloud;
    cv::Mat image;
    const bool ok = tryFrame(job.options, job.summary, "infrastructure frame " + frame.frame_id,
                             [&]()
                             {
                               cloud = job.dataset.loadInfrastructureCloud(frame);
                               if (job.options.images)
                               {
                                 image =
                                     loadImageIfPresent(job.dataset.resolve("infrastructure-side", frame.image_path),
                                                        "infrastructure image of frame " + frame.frame_id, job.summary,
                                                        [&]() { return job.dataset.loadInfrastructureImage(frame); });
                               }
                             });
    if (!ok)
    {
      job.frameDone();
      continue;
    }
    if (!job.summary.infrastructure_pose_static)
    {
      bag.write(kTfTopic, stamp,
                tfMessage({toTransformStamped(calib.infra[i]->virtuallidar_to_world, stamp, kWorldFrame,
                                              kInfrastructureLidarFrame)}));
    }
    bag.write(kInfrastructurePointsTopic, stamp, toPointCloud2(cloud, makeHeader(stamp, kInfrastructureLidarFrame)));
    if (!image.empty())
    {
      const ros::Time image_stamp = timeFromMicroseconds(frame.image_timestamp_us);
      bag.write(kInfrastructureImageTopic, image_stamp,
                toImageMsg(image, makeHeader(image_stamp, kInfrastructureCameraFrame)));
    }
    ++job.summary.infrastructure_frames;
    job.frameDone();
  }
}

}  // namespace

BagSummary writeSpdSequenceBag(const data::SpdDataset& dataset, const std::string& sequence_id,
                               const std::string& bag_path, const BagWriterOptions& options)
{
  BagSummary summary;
  summary.sequence_id = sequence_id;
  const data::SpdSequence& sequence = dataset.sequence(sequence_id);
  SpdSequenceJob job{dataset, sequence, options, summary};
  job.total = sequence.vehicle_frames.size() + sequence.infrastructure_frames.size();

  const SpdSequenceCalibration calib = readSequenceCalibration(job, sequence_id);
  const EgoTrack ego = egoTrack(job, calib);
  warnIfLidarMountingVaries(job, calib);
  decideInfrastructurePoseStatic(job, calib, sequence_id);

  BagRecorder bag(bag_path, summary);
  const ros::Time start = sequenceStartStamp(job);
  writeStaticTransforms(bag, job, calib, sequence_id, start);
  writeMap(bag, job, calib, start);
  writeVehicleFrames(bag, job, calib, ego);
  writeInfrastructureFrames(bag, job, calib);
  bag.close();
  return summary;
}

namespace
{
// The per-record state every step of writeDairV2xCRecordBag reads.
struct DairV2xCJob
{
  const data::DairV2xCDataset& dataset;
  const data::DairV2xCRecord& record;
  const BagWriterOptions& options;
  BagSummary& summary;
  std::size_t total = 0;
  std::size_t done = 0;

  const data::DairV2xCSideFrame& vehicleFrame(std::size_t i) const
  {
    return dataset.vehicleFrames()[record.vehicle_frames[i]];
  }
  const data::DairV2xCSideFrame& infraFrame(std::size_t i) const
  {
    return dataset.infrastructureFrames()[record.infrastructure_frames[i]];
  }
  void frameDone()
  {
    ++done;
    if (options.progress)
    {
      options.progress(done, total);
    }
  }
};

// Vehicle calibration per frame of the record. A frame whose pose file (novatel_to_world or
// lidar_to_novatel) does not exist has no pose: it is written without tf, ego future and command,
// and the summary says so; other calibration errors are errors (or skips with skip_missing).
struct DairV2xCVehiclePoses
{
  std::vector<std::optional<data::VehicleCalib>> calib;  // like record.vehicle_frames
  std::vector<bool> skipped;                             // failed to load (not just absent)
  std::vector<data::TimedPose> poses;                    // the frames with calibration, in time order
  std::vector<std::size_t> pose_index;                   // frame -> poses (valid where calib)
  const data::VehicleCalib* first = nullptr;
};

DairV2xCVehiclePoses readVehiclePoses(DairV2xCJob& job)
{
  namespace fs = std::filesystem;
  DairV2xCVehiclePoses out;
  const std::size_t n = job.record.vehicle_frames.size();
  out.calib.resize(n);
  out.skipped.assign(n, false);
  out.pose_index.assign(n, 0);
  std::size_t without_pose = 0;
  for (std::size_t i = 0; i < n; ++i)
  {
    const data::DairV2xCSideFrame& frame = job.vehicleFrame(i);
    const fs::path calib_dir = fs::path(job.dataset.root()) / "vehicle-side" / "calib";
    std::string absent;
    for (const char* kind : {"novatel_to_world", "lidar_to_novatel"})
    {
      const fs::path file = calib_dir / kind / (frame.frame_id + ".json");
      if (absent.empty() && !fs::exists(file))
      {
        absent = file.string();
      }
    }
    if (!absent.empty())
    {
      ++without_pose;
      job.summary.warnings.push_back("vehicle frame " + frame.frame_id + ": no pose (" + absent +
                                     ": file not found): written without tf, " + kGroundTruthEgoFutureTopic +
                                     " and " + kVehicleCommandTopic);
      continue;
    }
    out.skipped[i] = !tryFrame(job.options, job.summary, "vehicle frame " + frame.frame_id,
                               [&]() { out.calib[i] = job.dataset.loadVehicleCalib(frame.frame_id); });
    if (out.calib[i])
    {
      out.pose_index[i] = out.poses.size();
      out.poses.push_back({frame.pointcloud_timestamp_us, out.calib[i]->lidarToWorld()});
      if (out.first == nullptr)
      {
        out.first = &*out.calib[i];
      }
    }
  }
  job.summary.frames_without_pose = without_pose;
  return out;
}

// The DAIR-V2X-C offset (a world-frame shift of the roadside pose) that applies to each roadside
// frame: its own pair's, else that of the pair nearest in roadside time, else zero.
std::vector<data::SystemErrorOffset> dairV2xCOffsetsPerInfraFrame(const DairV2xCJob& job)
{
  std::vector<std::pair<std::int64_t, data::SystemErrorOffset>> known;  // roadside time, offset
  std::map<std::string, data::SystemErrorOffset> own;
  for (std::size_t p : job.record.pairs)
  {
    const data::DairV2xCFrame& pair = job.dataset.frames()[p];
    own[pair.infrastructure_frame] = pair.system_error_offset;
    if (const data::DairV2xCSideFrame* f = job.dataset.infrastructureFrame(pair.infrastructure_frame))
    {
      known.emplace_back(f->pointcloud_timestamp_us, pair.system_error_offset);
    }
  }
  std::vector<data::SystemErrorOffset> out(job.record.infrastructure_frames.size());
  for (std::size_t i = 0; i < out.size(); ++i)
  {
    const data::DairV2xCSideFrame& frame = job.infraFrame(i);
    if (const auto it = own.find(frame.frame_id); it != own.end())
    {
      out[i] = it->second;
      continue;
    }
    std::int64_t best = std::numeric_limits<std::int64_t>::max();
    for (const auto& [t, offset] : known)
    {
      const std::int64_t gap = std::llabs(t - frame.pointcloud_timestamp_us);
      if (gap < best)
      {
        best = gap;
        out[i] = offset;
      }
    }
  }
  return out;
}

void writeDairV2xCVehicleFrames(BagRecorder& bag, DairV2xCJob& job, const DairV2xCVehiclePoses& ego)
{
  for (std::size_t i = 0; i < job.record.vehicle_frames.size(); ++i)
  {
    const data::DairV2xCSideFrame& frame = job.vehicleFrame(i);
    if (ego.skipped[i])
    {
      job.frameDone();
      continue;
    }
    const data::DairV2xCFrame* pair = job.dataset.pairOfVehicleFrame(frame.frame_id);
    const ros::Time stamp = timeFromMicroseconds(frame.pointcloud_timestamp_us);
    data::PointCloud cloud;
    std::vector<data::Label> labels;
    cv::Mat image;
    const bool ok = tryFrame(job.options, job.summary, "vehicle frame " + frame.frame_id,
                             [&]()
                             {
                               cloud = job.dataset.loadVehicleCloud(frame);
                               // Cooperative labels (world frame) on paired frames, the vehicle's own
                               // LiDAR labels elsewhere.
                               labels = pair != nullptr ? job.dataset.loadCooperativeLabels(*pair)
                                                        : job.dataset.loadVehicleLabels(frame);
                               if (job.options.images)
                               {
                                 image = loadImageIfPresent(
                                     frame.image_path.empty() ? std::string()
                                                              : job.dataset.resolve("vehicle-side", frame.image_path),
                                     "vehicle image of frame " + frame.frame_id, job.summary,
                                     [&]() { return job.dataset.loadVehicleImage(frame); });
                               }
                             });
    if (!ok)
    {
      job.frameDone();
      continue;
    }
    const std::optional<data::VehicleCalib>& calib = ego.calib[i];
    if (calib)
    {
      bag.write(kTfTopic, stamp,
                tfMessage({toTransformStamped(calib->novatel_to_world, stamp, kWorldFrame, kVehicleNovatelFrame)}));
    }
    bag.write(kVehiclePointsTopic, stamp, toPointCloud2(cloud, makeHeader(stamp, kVehicleLidarFrame)));
    if (pair != nullptr)
    {
      writeGroundTruth(bag, kGroundTruthObjectsTopic, kGroundTruthObjectListTopic, stamp, labels, kWorldFrame,
                       LabelSet::kCooperative);
      ++job.summary.cooperative_label_frames;
      ++job.summary.cooperative_frames;
    }
    else
    {
      writeGroundTruth(bag, kGroundTruthObjectsTopic, kGroundTruthObjectListTopic, stamp, labels, kVehicleLidarFrame,
                       LabelSet::kVehicle);
      ++job.summary.vehicle_label_frames;
    }
    if (calib)
    {
      const data::EgoFuture future = data::computeEgoFuture(ego.poses, ego.pose_index[i]);
      const double speed = data::egoSpeed(ego.poses, ego.pose_index[i]);
      bag.write(kVehicleCommandTopic, stamp,
                toDrivingCommandMsg(future.command, speed, makeHeader(stamp, kVehicleLidarFrame)));
      bag.write(kGroundTruthEgoFutureTopic, stamp, toPath(future, makeHeader(stamp, kVehicleLidarFrame)));
    }
    if (!image.empty())
    {
      const ros::Time image_stamp = timeFromMicroseconds(frame.image_timestamp_us);
      bag.write(kVehicleImageTopic, image_stamp, toImageMsg(image, makeHeader(image_stamp, kVehicleCameraFrame)));
    }
    ++job.summary.vehicle_frames;
    job.frameDone();
  }
}

void writeDairV2xCInfraFrames(BagRecorder& bag, DairV2xCJob& job, const std::vector<Eigen::Isometry3d>& infra_to_world,
                              const std::vector<bool>& have_pose, bool pose_static)
{
  for (std::size_t i = 0; i < job.record.infrastructure_frames.size(); ++i)
  {
    const data::DairV2xCSideFrame& frame = job.infraFrame(i);
    if (!have_pose[i])
    {
      job.frameDone();
      continue;
    }
    const ros::Time stamp = timeFromMicroseconds(frame.pointcloud_timestamp_us);
    data::PointCloud cloud;
    std::vector<data::Label> labels;
    cv::Mat image;
    const bool ok = tryFrame(job.options, job.summary, "infrastructure frame " + frame.frame_id,
                             [&]()
                             {
                               cloud = job.dataset.loadInfrastructureCloud(frame);
                               labels = job.dataset.loadInfrastructureLabels(frame);
                               if (job.options.images)
                               {
                                 image = loadImageIfPresent(
                                     frame.image_path.empty()
                                         ? std::string()
                                         : job.dataset.resolve("infrastructure-side", frame.image_path),
                                     "infrastructure image of frame " + frame.frame_id, job.summary,
                                     [&]() { return job.dataset.loadInfrastructureImage(frame); });
                               }
                             });
    if (!ok)
    {
      job.frameDone();
      continue;
    }
    if (!pose_static)
    {
      bag.write(kTfTopic, stamp,
                tfMessage({toTransformStamped(infra_to_world[i], stamp, kWorldFrame, kInfrastructureLidarFrame)}));
    }
    bag.write(kInfrastructurePointsTopic, stamp, toPointCloud2(cloud, makeHeader(stamp, kInfrastructureLidarFrame)));
    writeGroundTruth(bag, kInfrastructureGroundTruthObjectsTopic, kInfrastructureGroundTruthObjectListTopic, stamp,
                     labels, kInfrastructureLidarFrame, LabelSet::kInfrastructure);
    ++job.summary.infrastructure_label_frames;
    if (!image.empty())
    {
      const ros::Time image_stamp = timeFromMicroseconds(frame.image_timestamp_us);
      bag.write(kInfrastructureImageTopic, image_stamp,
                toImageMsg(image, makeHeader(image_stamp, kInfrastructureCameraFrame)));
    }
    ++job.summary.infrastructure_frames;
    job.frameDone();
  }
}

}  // namespace

BagSummary writeDairV2xCRecordBag(const data::DairV2xCDataset& dataset, const std::string& batch_id,
                                  const std::string& bag_path, const BagWriterOptions& options)
{
  if (!dataset.hasSideFrames())
  {
    throw Error(dataset.root(), "vehicle-side/data_info.json, infrastructure-side/data_info.json",
                "not found: the side records are needed for every frame's time and pose");
  }
  const data::DairV2xCRecord& record = dataset.record(batch_id);
  BagSummary summary;
  summary.sequence_id = record.batch_id;
  summary.intersection = record.intersection_loc;
  DairV2xCJob job{dataset, record, options, summary};
  job.total = record.vehicle_frames.size() + record.infrastructure_frames.size();
  if (record.vehicle_frames.empty())
  {
    throw Error(dataset.root(), "vehicle-side/data_info.json",
                "record with batch_id '" + record.batch_id + "' has no vehicle frame");
  }

  const DairV2xCVehiclePoses ego = readVehiclePoses(job);
  if (ego.first == nullptr)
  {
    throw Error(dataset.root(), "record " + record.batch_id, "no vehicle frame with a readable pose");
  }
  for (const auto& c : ego.calib)
  {
    if (c && !sameTransform(c->lidar_to_novatel, ego.first->lidar_to_novatel))
    {
      summary.warnings.push_back("lidar_to_novatel varies within record " + record.batch_id +
                                 "; the first frame's is used (static)");
      break;
    }
  }

  // The roadside pose with the record's offsets; static when one value holds for every sweep.
  const std::vector<data::SystemErrorOffset> offsets = dairV2xCOffsetsPerInfraFrame(job);
  const std::size_t ni = record.infrastructure_frames.size();
  std::vector<Eigen::Isometry3d> infra_to_world(ni, Eigen::Isometry3d::Identity());
  std::vector<bool> have_pose(ni, false);
  for (std::size_t i = 0; i < ni; ++i)
  {
    const data::DairV2xCSideFrame& frame = job.infraFrame(i);
    have_pose[i] = tryFrame(options, summary, "infrastructure frame " + frame.frame_id,
                            [&]()
                            {
                              infra_to_world[i] = data::infraLidarToWorld(
                                  dataset.loadInfrastructureToWorld(frame.frame_id).transform, offsets[i],
                                  data::OffsetConvention::kDairV2xC);
                            });
  }
  const auto first_infra = std::find(have_pose.begin(), have_pose.end(), true);
  bool pose_static = first_infra != have_pose.end();
  for (std::size_t i = 0; pose_static && i < ni; ++i)
  {
    pose_static = !have_pose[i] || sameTransform(infra_to_world[i], infra_to_world[first_infra - have_pose.begin()]);
  }
  summary.infrastructure_pose_static = pose_static;

  BagRecorder bag(bag_path, summary);
  std::int64_t t0 = job.vehicleFrame(0).pointcloud_timestamp_us;
  if (ni > 0)
  {
    t0 = std::min(t0, job.infraFrame(0).pointcloud_timestamp_us);
  }
  const ros::Time start = timeFromMicroseconds(t0);
  std::vector<geometry_msgs::TransformStamped> statics = {
      toTransformStamped(ego.first->lidar_to_novatel, start, kVehicleNovatelFrame, kVehicleLidarFrame)};
  if (pose_static)
  {
    statics.push_back(toTransformStamped(infra_to_world[first_infra - have_pose.begin()], start, kWorldFrame,
                                         kInfrastructureLidarFrame));
  }
  bag.write(kTfStaticTopic, start, tfMessage(statics), true);
  summary.warnings.push_back("DAIR-V2X-C ships no HD map: no " + std::string(kMapTopic) + " topic");
  writeDairV2xCVehicleFrames(bag, job, ego);
  writeDairV2xCInfraFrames(bag, job, infra_to_world, have_pose, pose_static);
  if (summary.vehicle_frames == 0)
  {
    throw Error(dataset.root(), "record " + record.batch_id, "no vehicle frame could be written");
  }
  bag.close();
  return summary;
}

BagSummary writeDairV2xCBag(const data::DairV2xCDataset& dataset, const std::string& bag_path,
                            const BagWriterOptions& options)
{
  if (dataset.hasSideFrames() && dataset.records().size() != 1)
  {
    std::string ids;
    for (const data::DairV2xCRecord& r : dataset.records())
    {
      ids += (ids.empty() ? "'" : ", '") + r.batch_id + "'";
    }
    throw Error(dataset.root(), "vehicle-side/data_info.json batch_id",
                std::to_string(dataset.records().size()) + " records (" + (ids.empty() ? "none" : ids) +
                    "): one bag holds one record; write each with writeDairV2xCRecordBag");
  }
  return writeDairV2xCRecordBag(dataset, dataset.hasSideFrames() ? dataset.records().front().batch_id : "", bag_path,
                                options);
}

}  // namespace rosglue
}  // namespace dh_vlm
