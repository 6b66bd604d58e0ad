// Ego planning ground truth as UniV2X builds it for V2X-Seq-SPD: future ego waypoints at 0.5 s
// steps from lidar_to_novatel + novatel_to_world of future frames, expressed in the current
// vehicle LiDAR frame, a validity mask for steps past the sequence end, and a driving command
// derived from that future.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// Same numbering as dh_vlm/DrivingCommand.msg.
enum class DrivingCommand : std::uint8_t
{
  kLeft = 0,
  kStraight = 1,
  kRight = 2
};

std::string drivingCommandName(DrivingCommand command);  // "LEFT", "STRAIGHT", "RIGHT"

// The pose of the vehicle LiDAR in the world at one LiDAR time.
struct TimedPose
{
  std::int64_t timestamp_us = 0;
  Eigen::Isometry3d lidar_to_world = Eigen::Isometry3d::Identity();
};

struct EgoFutureOptions
{
  int num_steps = 10;
  double step_s = 0.5;
  // A future frame counts for step k when its time is within this of t0 + k * step_s. At 10 Hz
  // the nearest frame is at most 0.05 s away, so 0.1 s tolerates jitter without borrowing a
  // neighbouring step's frame.
  double tolerance_s = 0.1;
  // Driving command rule, as UniV2X's SPDTraj.get_sdc_planning_label: on the lateral offset y of
  // the last valid waypoint (LiDAR frame: x forward, y left), y >= threshold -> LEFT,
  // y <= -threshold -> RIGHT, otherwise (or no valid waypoint) STRAIGHT.
  double command_lateral_threshold_m = 2.0;
};

struct EgoFuture
{
  // Waypoint k (k = 1..num_steps) at index k-1: position of the future LiDAR origin (m) and its
  // heading (rad) in the current vehicle LiDAR frame. Zero where invalid.
  std::vector<Eigen::Vector2d> xy;
  std::vector<double> yaw;
  // 1 when a future frame was found for the step, 0 past the sequence end (or in a gap).
  std::vector<std::uint8_t> valid;
  DrivingCommand command = DrivingCommand::kStraight;

  int numValid() const;
};

// poses: one sequence sorted by time; current: index of the frame the future starts from.
EgoFuture computeEgoFuture(const std::vector<TimedPose>& poses, std::size_t current,
                           const EgoFutureOptions& options = EgoFutureOptions());

// The command rule of EgoFutureOptions applied to given waypoints.
DrivingCommand commandFromFuture(const std::vector<Eigen::Vector2d>& xy, const std::vector<std::uint8_t>& valid,
                                 double lateral_threshold_m = 2.0);

// Speed (m/s) of the LiDAR origin at `current`, by finite difference with the neighbouring
// frames (0 when the sequence has a single frame).
double egoSpeed(const std::vector<TimedPose>& poses, std::size_t current);

}  // namespace data
}  // namespace dh_vlm
