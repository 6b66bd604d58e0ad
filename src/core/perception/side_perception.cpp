// Detector + tracker + map queries of one side per sweep (side_perception.h).
#include "dh_vlm/perception/side_perception.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>

namespace dh_vlm
{
namespace perception
{
namespace
{
double msSince(std::chrono::steady_clock::time_point start)
{
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

const char* sideName(Side side)
{
  return side == Side::kVehicle ? "vehicle" : "infrastructure";
}

Side parseSide(const std::string& text, const std::string& field)
{
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (lower == "vehicle" || lower == "veh")
  {
    return Side::kVehicle;
  }
  if (lower == "infrastructure" || lower == "inf")
  {
    return Side::kInfrastructure;
  }
  throw Error("", field, "expected 'vehicle' or 'infrastructure', got '" + text + "'");
}

QuerySource sideSource(Side side)
{
  return side == Side::kVehicle ? QuerySource::kVehicle : QuerySource::kInfrastructure;
}

SidePerceptionConfig SidePerceptionConfig::defaults(Side side)
{
  SidePerceptionConfig config;
  config.side = side;
  // Two hits confirm a track: at 10 Hz the third sweep's wait cost more recall (a vehicle
  // coming out of occlusion) than the second hit lets clutter through (evaluate_perception).
  config.tracker.min_hits = 2;
  // The learned classifier's scores (1 - P(clutter)): clusters below min_detection_score are
  // dropped in the detector, tracks below confirm_score are never agents (evaluate_perception
  // on the DAIR-V2X-C development subset and generated scenes).
  config.detector.min_detection_score = kDefaultMinDetectionScore;
  config.tracker.confirm_score = kDefaultConfirmScore;
  config.tracker.instant_confirm_score = kDefaultInstantConfirmScore;
  // Fragment suppression on the roof LiDAR only: from the pole, queued cars' completed boxes
  // reach into each other and real cars were dropped (vehicle Car recall on generated seed 101
  // 0.89 -> 0.76 with it).
  if (side == Side::kInfrastructure)
  {
    config.detector.duplicate_margin = -1.0;
  }
  return config;
}

SidePerception::SidePerception(const SidePerceptionConfig& config)
    : config_(config), detector_(config.detector), tracker_(config.tracker)
{
}

SidePerception::SidePerception(const SidePerceptionConfig& config, std::shared_ptr<const ClusterClassifier> model)
    : config_(config), detector_(config.detector, std::move(model)), tracker_(config.tracker)
{
}

SideOutput SidePerception::process(const data::PointCloud& cloud, double stamp, const Eigen::Isometry3d& sensor_to_map,
                                   const data::HdMap* map)
{
  const auto start = std::chrono::steady_clock::now();
  SideOutput out;
  out.side = config_.side;
  out.stamp = stamp;

  auto t = std::chrono::steady_clock::now();
  out.detections = detector_.detect(cloud, &out.detector, background_.get());
  out.timing.detect_ms = msSince(t);
  if (background_ && config_.background_update)
  {
    t = std::chrono::steady_clock::now();
    background_->update(cloud);
    out.timing.background_ms = msSince(t);
  }

  t = std::chrono::steady_clock::now();
  const bool pose_ok = sensor_to_map.matrix().allFinite();
  if (!pose_ok)
  {
    ++bad_poses_;
  }
  // A replayed sequence (time going back) starts the ego motion afresh, as the tracker does.
  if (has_last_pose_ && std::isfinite(stamp) && stamp < last_pose_stamp_)
  {
    has_last_pose_ = false;
  }
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  if (config_.track_in_map_frame)
  {
    pose = pose_ok ? sensor_to_map : (has_last_pose_ ? last_pose_ : Eigen::Isometry3d::Identity());
  }
  const Eigen::Matrix3d map_to_sensor_rot = pose.linear().transpose();
  if (pose_ok && has_last_pose_ && std::isfinite(stamp) && stamp > last_pose_stamp_)
  {
    const Eigen::Vector3d v_map = (sensor_to_map.translation() - last_pose_.translation()) / (stamp - last_pose_stamp_);
    out.ego_velocity = sensor_to_map.linear().transpose() * v_map;
    out.ego_velocity_known = out.ego_velocity.allFinite();
    if (!out.ego_velocity_known)
    {
      out.ego_velocity.setZero();
    }
  }
  if (pose_ok && std::isfinite(stamp))
  {
    last_pose_ = sensor_to_map;
    last_pose_stamp_ = stamp;
    has_last_pose_ = true;
  }
  out.bad_poses = bad_poses_;
  if (config_.track_in_map_frame)
  {
    std::vector<Detection> in_map = out.detections;
    for (Detection& d : in_map)
    {
      d.box = data::transformBox(d.box, pose);
    }
    tracker_.update(stamp, in_map);
  }
  else
  {
    tracker_.update(stamp, out.detections);
  }
  out.timing.track_ms = msSince(t);

  t = std::chrono::steady_clock::now();
  const Eigen::Isometry3d to_sensor = pose.inverse();
  // Velocities of sensor-frame tracks are relative already; map-frame ones are over ground.
  const Eigen::Vector3d ego_v = config_.track_in_map_frame ? out.ego_velocity : Eigen::Vector3d::Zero();
  for (Track track : tracker_.confirmedTracks(config_.include_coasting))
  {
    const bool detected_now = track.last_seen == tracker_.lastStamp();
    if (config_.track_in_map_frame)
    {
      track.box = data::transformBox(track.box, to_sensor);
      const Eigen::Vector3d v = map_to_sensor_rot * Eigen::Vector3d(track.velocity.x(), track.velocity.y(), 0.0);
      track.velocity = (v - ego_v).head<2>();
    }
    out.agents.push_back(makeAgentQuery(track, sideSource(config_.side), detected_now));
  }
  out.timing.queries_ms = msSince(t);

  if (map && config_.map_queries)
  {
    t = std::chrono::steady_clock::now();
    try
    {
      out.map = makeMapQueries(*map, sensor_to_map, config_.lanes);
    }
    catch (const Error& e)
    {
      out.map = MapQueries();
      out.map_error = e.what();
    }
    out.timing.map_ms = msSince(t);
  }
  out.timing.total_ms = msSince(start);
  return out;
}

void SidePerception::reset()
{
  tracker_.reset();
  has_last_pose_ = false;
  last_pose_stamp_ = 0.0;
}

}  // namespace perception
}  // namespace dh_vlm
