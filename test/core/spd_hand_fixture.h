// A small hand-built V2X-Seq-SPD sequence for the data-layer tests, written through SpdWriter.
// It is hand-built rather than made by sim::synthesizeSpd for two reasons: the tests assert
// exact values computed by hand from its analytic geometry (the pole pose, the ego's first
// waypoint and speed, the 30 ms roadside lag), which the generator's random scenes do not
// give; and test/core/data_* link dh_vlm_data only, which lies below dh_vlm_sim. The bag
// test (test/ros/dairv2x_bag_test.cpp) uses it too, for an ego that turns within a few
// seconds (the synthetic ego drives straight for its first ~10 s).
//
// Geometry (world frame, m, rad): the ego's novatel drives at 6 m/s from (70, 48.25) along +x
// for 23 m, turns left on a quarter circle of radius 8.75 and leaves along +y; its LiDAR sits
// 1.2 m ahead, 1.5 m up, yawed 0.5 deg. A parked car (track "2") stands at (98.25, 64),
// facing -y. The roadside LiDAR is on a 6 m pole at (110, 40) looking north-west (yaw
// 135 deg); each infrastructure frame is 30-32 ms after its vehicle frame, and its
// virtuallidar_to_world is written off by the error that the pair's system_error_offset
// (0.3, -0.2) corrects under the SPD convention. Clouds are a few points each: the tests
// here are about calibration, labels and times, not about point content.
#pragma once

#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/spd_writer.h"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdint>
#include <string>

namespace dh_vlm_test
{
namespace hand_spd
{
constexpr double kEgoSpeed = 6.0;   // m/s
constexpr double kApproach = 23.0;  // straight metres before the turn
constexpr double kTurnRadius = 8.75;
constexpr std::int64_t kStartUs = 1626155123800000;
constexpr std::int64_t kInfraDelayUs = 30000;
constexpr double kOffsetX = 0.3;
constexpr double kOffsetY = -0.2;
constexpr double kLidarYaw = 0.5 * M_PI / 180.0;
const Eigen::Vector3d kPole(110.0, 40.0, 6.0);
constexpr double kPoleYaw = 0.75 * M_PI;
constexpr const char* kSequenceId = "0000";

inline Eigen::Isometry3d pose(double x, double y, double z, double yaw)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, z);
  return t;
}

// Ego novatel pose after driving s metres.
inline Eigen::Isometry3d egoNovatel(double s)
{
  const double x0 = 70.0;
  const double y0 = 48.25;
  if (s <= kApproach)
    return pose(x0 + s, y0, 0.4, 0.0);
  const double arc = M_PI / 2.0 * kTurnRadius;
  const double cx = x0 + kApproach;
  const double cy = y0 + kTurnRadius;
  if (s <= kApproach + arc)
  {
    const double a = (s - kApproach) / kTurnRadius;
    return pose(cx + kTurnRadius * std::sin(a), cy - kTurnRadius * std::cos(a), 0.4, a);
  }
  return pose(cx + kTurnRadius, cy + (s - kApproach - arc), 0.4, M_PI / 2.0);
}

inline Eigen::Isometry3d lidarToNovatel()
{
  return pose(1.2, 0.0, 1.5, kLidarYaw);
}

inline Eigen::Isometry3d infraTrue()
{
  return pose(kPole.x(), kPole.y(), kPole.z(), kPoleYaw);
}

inline dh_vlm::data::Label parkedCar(const Eigen::Isometry3d& world_to_sensor, const std::string& token)
{
  dh_vlm::data::Box3d world;
  world.center = Eigen::Vector3d(98.25, 64.0, 0.8);
  world.l = 4.6;
  world.w = 1.9;
  world.h = 1.6;
  world.yaw = -M_PI / 2.0;
  dh_vlm::data::Label l;
  l.token = token;
  l.type = dh_vlm::data::ObjectClass::kCar;
  l.track_id = "2";
  l.box = dh_vlm::data::transformBox(world, world_to_sensor);
  return l;
}

inline dh_vlm::data::PointCloud fewPoints(double t_end_s, bool with_time)
{
  dh_vlm::data::PointCloud c;
  for (int i = 0; i < 3; ++i)
  {
    c.points.emplace_back(2.0f + i, 0.5f * i, -1.0f);
    c.intensity.push_back(static_cast<float>(10 * i));
    if (with_time)
      c.timestamp.push_back(t_end_s - 0.1 + 0.03 * i);
  }
  return c;
}

// Writes `frames` vehicle frames (10 Hz), as many infrastructure frames and one pair each into
// dir. Frame k's ids are formatFrameId(k) on both sides.
inline void write(const std::string& dir, int frames)
{
  using namespace dh_vlm::data;
  SpdWriter writer(dir);
  writer.beginSequence(kSequenceId, "hand_crossing");
  for (int k = 0; k < frames; ++k)
  {
    const std::int64_t veh_us = kStartUs + 100000LL * k;
    const std::int64_t inf_us = veh_us + kInfraDelayUs + 1000LL * (k % 3);
    const Eigen::Isometry3d novatel = egoNovatel(kEgoSpeed * (veh_us - kStartUs) * 1e-6);
    const Eigen::Isometry3d veh_to_world = vehicleLidarToWorld(lidarToNovatel(), novatel);
    const std::string fid = formatFrameId(k);

    SpdVehicleFrameData v;
    v.frame_id = fid;
    v.pointcloud_timestamp_us = veh_us;
    v.lidar_to_novatel = lidarToNovatel();
    v.novatel_to_world = novatel;
    v.cloud = fewPoints(veh_us * 1e-6, true);
    v.lidar_labels = {parkedCar(veh_to_world.inverse(), "veh-" + fid)};
    writer.addVehicleFrame(v);

    // The written roadside pose carries the error that the SPD offset (vehicle LiDAR frame)
    // removes again: T_written = V * Shift(-d) * V^-1 * T_true.
    SpdInfraFrameData i;
    i.frame_id = fid;
    i.pointcloud_timestamp_us = inf_us;
    Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
    shift.translation() = Eigen::Vector3d(-kOffsetX, -kOffsetY, 0.0);
    i.virtuallidar_to_world = veh_to_world * shift * veh_to_world.inverse() * infraTrue();
    i.cloud = fewPoints(0.0, false);
    i.lidar_labels = {parkedCar(infraTrue().inverse(), "inf-" + fid)};
    writer.addInfrastructureFrame(i);

    SpdCooperativePairData p;
    p.vehicle_frame = fid;
    p.infrastructure_frame = fid;
    p.system_error_offset = {kOffsetX, kOffsetY};
    p.labels = v.lidar_labels;
    writer.addCooperativePair(p);
  }
  writer.endSequence();
  writer.finish();
}

}  // namespace hand_spd
}  // namespace dh_vlm_test
