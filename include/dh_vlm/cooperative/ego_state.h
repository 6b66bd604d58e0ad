// Live ego state for the prompts (model::EgoState) and the sweep schedule of the infrastructure
// model, as the ROS pipeline computes them frame by frame, from the past only (the data set's
// dataset::egoStateAt takes the same backward differences of the recorded poses):
//   - speed: the measured over-ground speed at the sweep (PerceptionQueries.sensor_velocity,
//     BEV norm);
//   - acceleration: the change of that speed since the previous sweep / the time between them;
//   - yaw rate: the change of the vehicle_lidar heading in the fixed frame since the previous
//     sweep / the time (0 without a pose).
// The first sweep (or the first after time went backwards, a bag loop) has acceleration and
// yaw rate 0.
// A sweep whose speed is unknown (PerceptionQueries.sensor_velocity_known false: the first
// vehicle sweep of a stream, no earlier pose to difference) gets speed and acceleration 0, and
// its speed is no base for a difference: the next sweep's acceleration is 0 too (a 0 -> 8 m/s
// step over 0.1 s read as 80 m/s^2 otherwise). Its heading still counts for the yaw rate.
#pragma once

#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/model/scene_prompt.h"

#include <Eigen/Geometry>

#include <cstdint>
#include <deque>
#include <mutex>
#include <optional>
#include <utility>

namespace dh_vlm
{
namespace cooperative
{
class EgoStateEstimator
{
public:
  // stamp (s); speed (m/s), nullopt when unknown; lidar_to_world: the vehicle_lidar pose in the
  // fixed frame, when known.
  model::EgoState update(double stamp, std::optional<double> speed,
                         const std::optional<Eigen::Isometry3d>& lidar_to_world);
  void reset()
  {
    last_.reset();
  }

private:
  struct Last
  {
    double stamp;
    std::optional<double> speed;  // nullopt: unknown
    std::optional<double> yaw;
  };
  std::optional<Last> last_;
};

// Counts the infrastructure sweeps of one stream from start-up (index 0 = the first sweep seen)
// and says which ones the infrastructure model runs on: index % ratio == 0, the rule of
// dataset::scheduledGuidance. A stamp not after the previous one starts the count again (a bag
// loop or restart: a new sequence). A repeated stamp is the same sweep (not counted twice).
// With a sweep period (> 0), a sweep that comes k periods after the previous one (rounded)
// advances the index by k: sweeps lost before this point (a perception queue dropping under
// load, a gap in a recording) are counted as missed, so the schedule stays on the stream's
// own sweep numbering instead of shifting by one at every loss (stamps may jitter by up to a
// quarter period between sweeps; a LiDAR's jitter is ~1 ms). Period 0 counts arrivals.
class SweepSchedule
{
public:
  // ratio >= 1, period_s >= 0 (s), else dh_vlm::Error("", "ratio" / "sweep_period", ...)
  explicit SweepSchedule(int ratio, double period_s = 0.0);

  struct Tick
  {
    int64_t index = 0;       // sweep index in the current sequence
    bool scheduled = false;  // index % ratio == 0
    bool restarted = false;  // this sweep started a new sequence (index 0 after an earlier one)
    bool repeated = false;   // same stamp as the previous sweep: not a new sweep
    int64_t missed = 0;      // sweeps counted as lost between the previous one and this
  };
  Tick next(double stamp);
  int ratio() const
  {
    return ratio_;
  }

private:
  int ratio_;
  double period_s_;
  std::optional<double> last_stamp_;
  int64_t index_ = -1;
};

}  // namespace cooperative
}  // namespace dh_vlm

namespace dh_vlm
{
namespace cooperative
{
// The driving commands received (stamp, command), to look up the one that applies at a sweep:
// the latest with stamp <= the sweep stamp and at most max_age_s older. Thread-safe.
class CommandHistory
{
public:
  explicit CommandHistory(double max_age_s, std::size_t capacity = 64) : max_age_s_(max_age_s), capacity_(capacity) {}
  void add(double stamp, data::DrivingCommand command);
  std::optional<data::DrivingCommand> at(double stamp) const;

private:
  double max_age_s_;
  std::size_t capacity_;
  mutable std::mutex mutex_;
  std::deque<std::pair<double, data::DrivingCommand>> commands_;  // ascending stamp
};

}  // namespace cooperative
}  // namespace dh_vlm
