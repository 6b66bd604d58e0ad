// Live ego state and the infrastructure sweep schedule (see include/dh_vlm/cooperative/ego_state.h).
#include "dh_vlm/cooperative/ego_state.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace cooperative
{
model::EgoState EgoStateEstimator::update(double stamp, std::optional<double> speed,
                                          const std::optional<Eigen::Isometry3d>& lidar_to_world)
{
  if (speed && !std::isfinite(*speed))
  {
    speed = 0.0;
  }
  model::EgoState s;
  s.speed = speed.value_or(0.0);
  std::optional<double> yaw;
  if (lidar_to_world)
  {
    const Eigen::Vector3d x = lidar_to_world->linear() * Eigen::Vector3d::UnitX();
    yaw = std::atan2(x.y(), x.x());
  }
  if (last_ && stamp > last_->stamp)
  {
    const double dt = stamp - last_->stamp;
    if (speed && last_->speed)
    {
      s.acceleration = (*speed - *last_->speed) / dt;
    }
    if (yaw && last_->yaw)
    {
      s.yaw_rate = std::atan2(std::sin(*yaw - *last_->yaw), std::cos(*yaw - *last_->yaw)) / dt;
    }
  }
  if (!last_ || stamp != last_->stamp)
  {
    last_ = Last{stamp, speed, yaw};
  }
  return s;
}

SweepSchedule::SweepSchedule(int ratio, double period_s) : ratio_(ratio), period_s_(period_s)
{
  if (ratio < 1)
  {
    throw Error("", "ratio", "must be >= 1, got " + std::to_string(ratio));
  }
  if (!(period_s >= 0.0) || !std::isfinite(period_s))
  {
    throw Error("", "sweep_period", "must be a finite number >= 0 s, got " + std::to_string(period_s));
  }
}

SweepSchedule::Tick SweepSchedule::next(double stamp)
{
  Tick t;
  if (last_stamp_ && stamp == *last_stamp_)
  {
    t.index = index_;
    t.repeated = true;
    t.scheduled = false;
    return t;
  }
  if (last_stamp_ && stamp < *last_stamp_)
  {
    index_ = -1;
    t.restarted = true;
  }
  int64_t step = 1;
  if (period_s_ > 0.0 && last_stamp_ && !t.restarted)
  {
    step = std::max<int64_t>(1, std::llround((stamp - *last_stamp_) / period_s_));
  }
  index_ += step;
  t.missed = index_ == 0 ? 0 : step - 1;
  last_stamp_ = stamp;
  t.index = index_;
  t.scheduled = index_ % ratio_ == 0;
  return t;
}

}  // namespace cooperative
}  // namespace dh_vlm

namespace dh_vlm
{
namespace cooperative
{
void CommandHistory::add(double stamp, data::DrivingCommand command)
{
  std::lock_guard<std::mutex> lock(mutex_);
  if (!commands_.empty() && stamp < commands_.back().first)
  {
    commands_.clear();  // time went backwards: a bag loop
  }
  commands_.emplace_back(stamp, command);
  while (commands_.size() > capacity_)
  {
    commands_.pop_front();
  }
}

std::optional<data::DrivingCommand> CommandHistory::at(double stamp) const
{
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = commands_.rbegin(); it != commands_.rend(); ++it)
  {
    if (it->first <= stamp)
    {
      if (stamp - it->first <= max_age_s_)
      {
        return it->second;
      }
      return std::nullopt;
    }
  }
  return std::nullopt;
}

}  // namespace cooperative
}  // namespace dh_vlm
