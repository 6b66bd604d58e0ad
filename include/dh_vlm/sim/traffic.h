// Microscopic traffic of the synthetic scenarios: vehicles follow route centre lines with the
// intelligent driver model (IDM), slow for curves, obey signals or an all-way stop, keep the
// junction clear of conflicting movements, yield on unprotected lefts and to pedestrians;
// pedestrians walk crosswalks with gap acceptance. The ego is one of the vehicles, driven by
// the same privileged rules with larger safety margins (the expert). A final guard refuses any
// move that would make two footprints overlap and counts it, so the tests can require that the
// rules alone kept everybody apart.
#pragma once

#include "dh_vlm/data/types.h"
#include "dh_vlm/sim/geometry.h"
#include "dh_vlm/sim/rng.h"
#include "dh_vlm/sim/world.h"

#include <string>
#include <vector>

namespace dh_vlm
{
namespace sim
{
enum class AgentKind
{
  kCar,
  kVan,
  kTruck,
  kBus,
  kCyclist,
  kPedestrian,
  kMotorcyclist,
  kTricyclist,
  kBarrowlist,   // a pedestrian pushing a barrow; walks like a pedestrian
  kTrafficCone,  // cones and barrels: static, labelled
};

data::ObjectClass objectClassOf(AgentKind kind);
const char* agentKindName(AgentKind kind);

struct Agent
{
  int id = -1;
  AgentKind kind = AgentKind::kCar;
  double l = 4.5;
  double w = 1.85;
  double h = 1.5;
  bool is_ego = false;
  Path2 path;
  Route route;     // vehicles only (route.connector < 0 for pedestrians and parked vehicles)
  double s = 0.0;  // arc length of the footprint centre on path
  double v = 0.0;
  double v_desired = 10.0;
  double start_time = 0.0;  // stays put before this time (waiting pedestrians, holding vehicles)
  bool stalled = false;     // never moves (parked or broken down)
  bool active = true;
  // Right-of-way bookkeeping.
  bool entered = false;    // front past the stop line
  bool committed = false;  // too close to stop: counts as occupying the junction
  bool permitted = false;
  double stop_arrival = -1.0;  // all-way stop: time it came to rest at the line
  bool blocked = false;        // pedestrians: waited last step
  double kerb_s = 0.0;         // pedestrians: arc length of the kerb; gap acceptance happens before it
  int guard_stops = 0;         // moves refused by the overlap guard
  float reflectivity = 0.3f;   // LiDAR reflectivity of its surface, 0..1

  bool isVehicle() const
  {
    return kind != AgentKind::kPedestrian && kind != AgentKind::kBarrowlist && kind != AgentKind::kTrafficCone;
  }
  double front() const
  {
    return s + l / 2.0;
  }
};

// Label sizes (l, w, h in m) around the class means of the real release, with a little random
// spread, and the class's desired speed and reflectivity.
void sampleSize(AgentKind kind, Rng& rng, Agent& agent);

struct TrafficConfig
{
  double dt = 0.05;
  bool signalised = true;
  // Signal cycle: arms 1 and 3 green first, then arms 0 and 2; `offset` shifts the cycle.
  double green = 16.0;
  double yellow = 3.0;
  double all_red = 2.0;
  double offset = 0.0;
  double gap_time = 4.5;      // unprotected left: oncoming time gap accepted by ordinary drivers
  double ego_gap_time = 6.0;  // ... by the expert ego
};

enum class SignalState
{
  kGreen,
  kYellow,
  kRed
};

// One agent's pose at one simulation step.
struct AgentPose
{
  bool active = false;
  double x = 0.0;
  double y = 0.0;
  double yaw = 0.0;
  double v = 0.0;
};

class TrafficSim
{
public:
  TrafficSim(const Intersection& world, const TrafficConfig& config);

  // Adds an agent when its footprint overlaps nobody (returns its id), else returns -1.
  int addAgent(Agent agent);
  // True when a footprint at this place overlaps no active agent (with a margin).
  bool isFree(const Rect2& footprint, double margin) const;
  void step();

  double time() const
  {
    return time_;
  }
  const std::vector<Agent>& agents() const
  {
    return agents_;
  }
  std::vector<Agent>& agents()
  {
    return agents_;
  }
  const TrafficConfig& config() const
  {
    return config_;
  }
  const Intersection& world() const
  {
    return world_;
  }
  SignalState signal(int arm, double t) const;
  Rect2 footprint(const Agent& agent) const;
  // Footprint with the agent's centre at arc length s of its path.
  Rect2 footprintAt(const Agent& agent, double s) const;
  AgentPose pose(const Agent& agent) const;
  // Sum of guard_stops over all agents.
  int guardStops() const;
  // Each refused move: time, the agent and the agent it would have overlapped.
  struct GuardEvent
  {
    double time = 0.0;
    int agent = -1;
    int other = -1;
  };
  const std::vector<GuardEvent>& guardEvents() const
  {
    return guard_events_;
  }

private:
  struct Obstacle
  {
    Rect2 rect;
    double c = 1.0;
    double sn = 0.0;
    double speed = 0.0;
    Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
    int agent = -1;
  };
  // Gap (m) from the agent's front to the first obstacle on its path within look, and that
  // obstacle's speed along the path; returns false when the path is clear.
  bool scanAhead(const Agent& a, const std::vector<Obstacle>& obstacles, double look, double margin, double& gap,
                 double& leader_speed) const;
  void updateRightOfWay();
  double vehicleAccel(const Agent& a, const std::vector<Obstacle>& obstacles) const;
  double pedestrianAccel(Agent& a, const std::vector<Obstacle>& obstacles) const;
  bool occupiesJunction(const Agent& a) const;

  const Intersection& world_;
  TrafficConfig config_;
  std::vector<Agent> agents_;
  std::vector<GuardEvent> guard_events_;
  double time_ = 0.0;
};

}  // namespace sim
}  // namespace dh_vlm
