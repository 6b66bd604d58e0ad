// Open-loop planning metrics as UniAD / UniV2X score them and the paper reports them
// (user documentation: docs/evaluation.md, "Planning metrics"):
//  - L2 at 1, 2, 3, 4, 5 s: the distance between the planned and the true waypoint at that
//    time (steps 2, 4, 6, 8, 10 of 0.5 s; the value at t, not the running mean), averaged over
//    the samples whose true waypoint at t is valid; "avg" is the mean of the five.
//  - Collision at the same horizons, in two protocols (report both, saying which is which):
//      kUniV2X: UniAD's PlanningMetric as UniV2X reuses it. The ground-truth boxes of vehicles
//        and riders (no pedestrians, barrows or cones) at step t are rasterised on a 200 x 200
//        grid over x, y in [-50, 50] m (0.5 m cells, a cell is occupied when its centre lies in
//        a box); the ego rectangle, 4.084 m long x 1.85 m wide, shifted 0.5 m forward, is
//        rasterised axis-aligned (not turned with the trajectory) at the planned waypoint;
//        any shared cell is a collision.
//      kOriented: stricter: the ego rectangle turned to the trajectory's heading (from the
//        neighbouring waypoints), every labelled agent, exact rectangle overlap.
//    A sample-step where the ground-truth trajectory itself collides under the same protocol
//    (label noise, a tight squeeze) is not counted as a collision, as in UniAD; the
//    denominator stays every sample with a valid true waypoint and valid agent labels at t.
//  - Transmission cost: bytes (and bits) per second from the bytes of each message and the
//    message rate. The paper's "BPS" figures equal BYTES per second (float32 BEV 200x200x256
//    at 2 Hz: 8.19e7; raw images 1080x1920x3 at 2 Hz: 1.24e7), so both are given.
#pragma once

#include "dh_vlm/dataset/geometry.h"
#include "dh_vlm/dataset/sample.h"

#include <array>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace dataset
{
constexpr int kHorizons = 5;  // 1..5 s

enum class CollisionProtocol
{
  kUniV2X = 0,
  kOriented = 1
};
constexpr int kNumProtocols = 2;
const char* collisionProtocolName(CollisionProtocol p);  // "univ2x", "oriented"

struct CollisionConfig
{
  double ego_length = 4.084;  // m, along the heading
  double ego_width = 1.85;    // m
  // kUniV2X: the ego rectangle's centre lies this far ahead of the waypoint (m), and the grid.
  double univ2x_forward_shift = 0.5;
  double univ2x_grid_min = -50.0;
  double univ2x_grid_max = 50.0;
  double univ2x_cell = 0.5;
  // kOriented: the ego rectangle's centre this far ahead of the waypoint along the heading (m);
  // our waypoints are vehicle_lidar origins, which sit near the roof centre.
  double oriented_forward_shift = 0.0;
};

// Constant-velocity plan of a sample: waypoint k = sample.ego.velocity (k + 1) 0.5 s (m,
// vehicle_lidar at its vehicle stamp), 10 of them: the evaluator's floor, and where the ego
// would be without reacting to anything (training::roadsideOnPath).
std::vector<Eigen::Vector2d> constantVelocityPlan(const Sample& sample);

// Classes in the kUniV2X occupancy: vehicles and riders.
bool inUniV2xOccupancy(data::ObjectClass cls);

// Heading of a trajectory at each waypoint (rad, vehicle_lidar), from the ego origin (0, 0)
// through the waypoints: the direction from the previous point to the next (one-sided at the
// end); a step shorter than 0.1 m keeps the previous heading (0 at the start), so a standing
// ego keeps its heading.
std::vector<double> trajectoryHeadings(const std::vector<Eigen::Vector2d>& xy);

// The agent (index into `agents`) the ego collides with at one pose, or -1.
int collidingAgent(const Eigen::Vector2d& xy, double heading, const std::vector<GtAgent>& agents,
                   CollisionProtocol protocol, const CollisionConfig& config = CollisionConfig());

// Per step (10): the agent the trajectory collides with, -1 for none, -2 where the step's agents
// are not valid. headings: empty to derive them with trajectoryHeadings.
std::array<int, kFutureSteps> trajectoryCollisions(const std::vector<Eigen::Vector2d>& xy,
                                                   const std::vector<double>& headings,
                                                   const std::array<FutureAgents, kFutureSteps>& future,
                                                   CollisionProtocol protocol,
                                                   const CollisionConfig& config = CollisionConfig());

struct MetricsRow
{
  std::array<double, kHorizons> l2{};  // m
  double l2_avg = 0.0;
  // Collision rate (0..1) per protocol and horizon, and the mean of the five.
  std::array<std::array<double, kHorizons>, kNumProtocols> collision{};
  std::array<double, kNumProtocols> collision_avg{};
  std::size_t samples = 0;
  std::array<std::size_t, kHorizons> counted{};  // samples with a valid true waypoint at t (L2)
  // ... and valid agent labels at t (the collision denominators).
  std::array<std::size_t, kHorizons> collision_counted{};
  // Collisions of the planned trajectory left uncounted because the true one collides too.
  std::array<std::array<std::size_t, kHorizons>, kNumProtocols> excluded{};
};

// One sample's scores at the five horizons, the terms PlanningMetrics sums.
struct FrameScore
{
  std::array<bool, kHorizons> counted{};            // the true waypoint at t is valid (L2 counted)
  std::array<double, kHorizons> l2{};               // m; 0 where not counted
  std::array<bool, kHorizons> collision_counted{};  // ... and the agent labels at t are valid
  // Per protocol and horizon: the agent (index into future_agents[k].agents) the plan hits, -1
  // for none; and whether the true trajectory collides there too (then the hit is excluded).
  std::array<std::array<int, kHorizons>, kNumProtocols> plan_hit{};
  std::array<std::array<bool, kHorizons>, kNumProtocols> truth_collides{};
  // A counted collision: counted, hit, and the truth does not collide.
  bool collides(int protocol, int h) const
  {
    return collision_counted[h] && plan_hit[protocol][h] >= 0 && !truth_collides[protocol][h];
  }
};

class PlanningMetrics
{
public:
  explicit PlanningMetrics(const CollisionConfig& config = CollisionConfig());

  // One sample's plan (10 waypoints, vehicle_lidar at the vehicle stamp) against its label and
  // ground-truth agents, counted overall and under the sample's scenario family. Throws
  // dh_vlm::Error when planned has another length than 10 or a non-finite value.
  void add(const Sample& sample, const std::vector<Eigen::Vector2d>& planned);
  void add(const std::string& family, const data::EgoFuture& truth,
           const std::array<FutureAgents, kFutureSteps>& future_agents, const std::vector<Eigen::Vector2d>& planned);

  // The scores add() counts, without counting them (same checks and errors).
  FrameScore score(const data::EgoFuture& truth, const std::array<FutureAgents, kFutureSteps>& future_agents,
                   const std::vector<Eigen::Vector2d>& planned) const;
  // Counts a score computed by score() under `family` and overall.
  void add(const std::string& family, const FrameScore& score);

  MetricsRow overall() const;
  // By family name ("" for samples of no known family).
  std::map<std::string, MetricsRow> perFamily() const;

private:
  struct Sums
  {
    std::size_t samples = 0;
    std::array<double, kHorizons> l2{};
    std::array<std::size_t, kHorizons> counted{};
    std::array<std::size_t, kHorizons> collision_counted{};
    std::array<std::array<std::size_t, kHorizons>, kNumProtocols> collisions{};
    std::array<std::array<std::size_t, kHorizons>, kNumProtocols> excluded{};
  };
  static MetricsRow finish(const Sums& s);

  CollisionConfig config_;
  Sums overall_;
  std::map<std::string, Sums> families_;
};

// Transmission cost of one message stream: mean bytes per message times the message rate.
class BandwidthMeter
{
public:
  void addMessage(std::size_t bytes);
  std::size_t messages() const
  {
    return messages_;
  }
  double meanBytes() const;
  // rate_hz: messages per second (the vehicle's 10 Hz / ratio for guidance at ratio:1).
  double bytesPerSecond(double rate_hz) const;
  double bitsPerSecond(double rate_hz) const
  {
    return 8.0 * bytesPerSecond(rate_hz);
  }

private:
  std::size_t messages_ = 0;
  double bytes_ = 0.0;
};

// Guidance messages per second at a communication ratio (vehicle_hz / ratio).
double guidanceRate(double vehicle_hz, int ratio);

}  // namespace dataset
}  // namespace dh_vlm
