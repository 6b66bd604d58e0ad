// Ego future-trajectory labels and driving command (UniV2X-style ground truth).
#include "dh_vlm/data/planning_labels.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace data
{
std::string drivingCommandName(DrivingCommand command)
{
  switch (command)
  {
    case DrivingCommand::kLeft:
      return "LEFT";
    case DrivingCommand::kRight:
      return "RIGHT";
    case DrivingCommand::kStraight:
      break;
  }
  return "STRAIGHT";
}

int EgoFuture::numValid() const
{
  return static_cast<int>(std::count(valid.begin(), valid.end(), std::uint8_t{1}));
}

DrivingCommand commandFromFuture(const std::vector<Eigen::Vector2d>& xy, const std::vector<std::uint8_t>& valid,
                                 double lateral_threshold_m)
{
  for (std::size_t k = std::min(xy.size(), valid.size()); k-- > 0;)
  {
    if (!valid[k])
      continue;
    const double lateral = xy[k].y();
    if (lateral >= lateral_threshold_m)
      return DrivingCommand::kLeft;
    if (lateral <= -lateral_threshold_m)
      return DrivingCommand::kRight;
    return DrivingCommand::kStraight;
  }
  return DrivingCommand::kStraight;
}

EgoFuture computeEgoFuture(const std::vector<TimedPose>& poses, std::size_t current, const EgoFutureOptions& options)
{
  if (current >= poses.size())
    throw Error(
        "", "current",
        "frame index " + std::to_string(current) + " outside a sequence of " + std::to_string(poses.size()) + " poses");
  const int n = std::max(0, options.num_steps);
  EgoFuture out;
  out.xy.assign(n, Eigen::Vector2d::Zero());
  out.yaw.assign(n, 0.0);
  out.valid.assign(n, 0);
  const Eigen::Isometry3d world_to_current = poses[current].lidar_to_world.inverse();
  const double t0 = poses[current].timestamp_us * 1e-6;
  const auto later_begin = poses.begin() + static_cast<std::ptrdiff_t>(current) + 1;
  for (int k = 1; k <= n; ++k)
  {
    const double target = t0 + k * options.step_s;
    const std::int64_t target_us = static_cast<std::int64_t>(std::llround(target * 1e6));
    // Nearest later frame in time: the first at or after the target, or the one before it.
    auto it = std::lower_bound(later_begin, poses.end(), target_us,
                               [](const TimedPose& p, std::int64_t t) { return p.timestamp_us < t; });
    const TimedPose* best = nullptr;
    double best_gap = 0.0;
    for (auto cand : {it, it == later_begin ? poses.end() : it - 1})
    {
      if (cand == poses.end())
        continue;
      const double gap = std::abs(cand->timestamp_us * 1e-6 - target);
      if (best == nullptr || gap < best_gap)
      {
        best = &*cand;
        best_gap = gap;
      }
    }
    if (best == nullptr || best_gap > options.tolerance_s)
      continue;
    const Eigen::Isometry3d rel = world_to_current * best->lidar_to_world;
    out.xy[k - 1] = rel.translation().head<2>();
    out.yaw[k - 1] = std::atan2(rel.linear()(1, 0), rel.linear()(0, 0));
    out.valid[k - 1] = 1;
  }
  out.command = commandFromFuture(out.xy, out.valid, options.command_lateral_threshold_m);
  return out;
}

double egoSpeed(const std::vector<TimedPose>& poses, std::size_t current)
{
  if (poses.size() < 2 || current >= poses.size())
    return 0.0;
  const std::size_t a = current == 0 ? 0 : current - 1;
  const std::size_t b = current + 1 < poses.size() ? current + 1 : current;
  const double dt = (poses[b].timestamp_us - poses[a].timestamp_us) * 1e-6;
  if (dt <= 0.0)
    return 0.0;
  return (poses[b].lidar_to_world.translation() - poses[a].lidar_to_world.translation()).head<2>().norm() / dt;
}

}  // namespace data
}  // namespace dh_vlm
