// Scenario families: placement of the ego, the conflict agents and background traffic.
#include "dh_vlm/sim/scenario.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace sim
{
namespace
{
constexpr int kEgoArm = 3;

bool isTwoWheeler(AgentKind kind)
{
  return kind == AgentKind::kMotorcyclist || kind == AgentKind::kTricyclist || kind == AgentKind::kCyclist;
}

// Motorcyclists, tricyclists and cyclists ride straight through at the kerb side of the outer
// lane with a slow weave, so that they queue beside the cars of the inner lanes at a red light;
// the margins keep them clear of the parked row and the cones. A single-lane road has no room
// beside the cars: the agent becomes a car there.
void placeOnRoute(const Intersection& w, Agent& a, int arm, int lane, Maneuver m, Rng& rng)
{
  const int lanes = w.config().lanes;
  if (isTwoWheeler(a.kind) && lanes < 2)
  {
    sampleSize(AgentKind::kCar, rng, a);
  }
  if (!isTwoWheeler(a.kind))
  {
    a.route = w.route(arm, lane, m);
    a.path = a.route.path;
    return;
  }
  a.route = w.route(arm, lanes - 1, Maneuver::kStraight);
  // Offset to the right of travel, towards the kerb.
  const double offset = 1.0;
  const double amplitude = 0.1;
  const double phase = rng.uniform(0.0, 2.0 * M_PI);
  const Path2 fine = a.route.path.resampled(1.0);
  std::vector<Eigen::Vector2d> pts;
  double s = 0.0;
  for (std::size_t i = 0; i < fine.points().size(); ++i)
  {
    if (i > 0)
    {
      s += (fine.points()[i] - fine.points()[i - 1]).norm();
    }
    const Eigen::Vector2d t = fine.tangentAt(std::min(s, fine.length() - 1e-6));
    const Eigen::Vector2d right(t.y(), -t.x());
    pts.push_back(fine.points()[i] + right * (offset + amplitude * std::sin(2.0 * M_PI * s / 25.0 + phase)));
  }
  a.path = Path2(pts);
}

// Vehicle on a route whose front is dist_to_stop before the stop line (negative: past it).
Agent vehicleOnRoute(const Intersection& w, AgentKind kind, int arm, int lane, Maneuver m, double dist_to_stop,
                     double v, Rng& rng)
{
  Agent a;
  sampleSize(kind, rng, a);
  placeOnRoute(w, a, arm, lane, m, rng);
  a.s = a.route.stop_s - dist_to_stop - a.l / 2.0;
  a.v = v;
  return a;
}

// A pedestrian (or, with probability barrow_chance, a barrow pusher) on a crosswalk.
Agent pedestrian(const Intersection& w, int arm, int dir, double start, double offset, Rng& rng,
                 double barrow_chance = 0.0)
{
  Agent a;
  const bool barrow = barrow_chance > 0.0 && rng.chance(barrow_chance);
  sampleSize(barrow ? AgentKind::kBarrowlist : AgentKind::kPedestrian, rng, a);
  a.path = w.crosswalks()[arm].walk[dir];
  a.kerb_s = w.crosswalks()[arm].kerb_s;
  a.s = a.l / 2.0 + offset;
  a.start_time = start;
  return a;
}

// A parked car on the kerb side of an arm (outside the lanes), dist from the centre.
Agent parkedCar(const Intersection& w, int arm, bool incoming_side, double dist, Rng& rng)
{
  Agent a;
  sampleSize(rng.chance(0.8) ? AgentKind::kCar : AgentKind::kVan, rng, a);
  const Eigen::Vector2d d = Intersection::armDirection(arm);
  const Eigen::Vector2d left(-d.y(), d.x());
  const double lateral = w.halfWidth() + 0.15 + a.w / 2.0;
  const Eigen::Vector2d c = d * dist + (incoming_side ? left : -left) * lateral;
  const Eigen::Vector2d heading = incoming_side ? -d : d;
  a.path = Path2({c - heading * 5.0, c + heading * 5.0});
  a.s = 5.0;
  a.stalled = true;
  a.v_desired = 0.0;
  return a;
}

// Traffic mix of an urban intersection of the release: cars first, then many motorcyclists,
// some tricyclists and cyclists (every two-wheeler rides between the lanes, see placeOnRoute).
AgentKind randomVehicleKind(Rng& rng)
{
  const double u = rng.uniform();
  if (u < 0.46)
  {
    return AgentKind::kCar;
  }
  if (u < 0.56)
  {
    return AgentKind::kVan;
  }
  if (u < 0.61)
  {
    return AgentKind::kTruck;
  }
  if (u < 0.66)
  {
    return AgentKind::kBus;
  }
  if (u < 0.86)
  {
    return AgentKind::kMotorcyclist;
  }
  return u < 0.93 ? AgentKind::kTricyclist : AgentKind::kCyclist;
}

Maneuver randomManeuver(Rng& rng)
{
  const double u = rng.uniform();
  return u < 0.25 ? Maneuver::kLeft : (u < 0.75 ? Maneuver::kStraight : Maneuver::kRight);
}

// Speed from which a vehicle can still stop comfortably before a line dist ahead.
double stoppableSpeed(double wanted, double dist)
{
  return std::min(wanted, std::sqrt(2.0 * 2.0 * std::max(0.0, dist - 1.0)));
}

Agent makeEgo(const Intersection& w, int lane, Maneuver m, double dist_to_stop, double v, Rng& rng)
{
  Agent ego = vehicleOnRoute(w, AgentKind::kCar, kEgoArm, lane, m, dist_to_stop, v, rng);
  ego.l = 4.7;
  ego.w = 1.9;
  ego.h = 1.6;
  ego.is_ego = true;
  ego.v_desired = rng.uniform(9.0, 10.5);
  // The ego never leaves the scene: its path runs on 300 m past the end of the exit arm.
  std::vector<Eigen::Vector2d> pts = ego.path.points();
  const double end = ego.path.length();
  pts.push_back(ego.path.pointAt(end) + ego.path.tangentAt(end) * 300.0);
  ego.path = Path2(pts);
  return ego;
}

std::unique_ptr<Scenario> makeBase(ScenarioFamily family, IntersectionConfig wc, TrafficConfig tc, Rng& rng)
{
  auto sc = std::make_unique<Scenario>();
  sc->family = family;
  for (auto& b : wc.corner_buildings)
  {
    b = rng.chance(0.85);
  }
  wc.walls = rng.integer(0, 3);
  sc->world = std::make_unique<Intersection>(wc, rng);
  tc.signalised = wc.signalised;
  sc->traffic = std::make_unique<TrafficSim>(*sc->world, tc);
  return sc;
}

// Rows of parked cars on the kerb side of the approaches.
void addParkedRows(Scenario& sc, Rng& rng, double chance)
{
  const Intersection& w = *sc.world;
  TrafficSim& t = *sc.traffic;
  for (int arm = 0; arm < 4; ++arm)
  {
    for (const bool incoming : {true, false})
    {
      if (!rng.chance(chance))
      {
        continue;
      }
      const int n = rng.integer(3, 7);
      double dist = w.stopDistance() + rng.uniform(12.0, 30.0);
      for (int k = 0; k < n; ++k)
      {
        Agent a = parkedCar(w, arm, incoming, dist, rng);
        dist += a.l + rng.uniform(0.8, 2.5);
        t.addAgent(a);
      }
    }
  }
}

// Traffic cones and barrels (labelled Trafficcone, static): a line along the road edge of one
// approach (a work zone) and a few at the junction's kerbs.
void addCones(Scenario& sc, Rng& rng)
{
  const Intersection& w = *sc.world;
  TrafficSim& t = *sc.traffic;
  auto place = [&](const Eigen::Vector2d& c)
  {
    Agent a;
    sampleSize(AgentKind::kTrafficCone, rng, a);
    if (rng.chance(0.3))
    {
      a.l = rng.uniform(0.5, 0.6);
      a.w = a.l;
      a.h = rng.uniform(0.8, 1.0);
    }
    a.path = Path2({c - Eigen::Vector2d(0.5, 0.0), c + Eigen::Vector2d(0.5, 0.0)});
    a.s = 0.5;
    a.stalled = true;
    t.addAgent(a);
  };
  const int zones = rng.integer(1, 2);
  for (int z = 0; z < zones; ++z)
  {
    const int arm = rng.integer(0, 3);
    const double side = rng.chance(0.5) ? 1.0 : -1.0;
    const Eigen::Vector2d d = Intersection::armDirection(arm);
    const Eigen::Vector2d lat = Eigen::Vector2d(-d.y(), d.x()) * side;
    const int n = rng.integer(4, 9);
    double along = w.stopDistance() + rng.uniform(3.0, 30.0);
    for (int k = 0; k < n; ++k)
    {
      place(d * along + lat * (w.halfWidth() + 0.6));
      along += rng.uniform(2.0, 4.0);
    }
  }
  const int kerb = rng.integer(2, 5);
  for (int k = 0; k < kerb; ++k)
  {
    const int arm = rng.integer(0, 3);
    const double side = rng.chance(0.5) ? 1.0 : -1.0;
    const Eigen::Vector2d d = Intersection::armDirection(arm);
    const Eigen::Vector2d lat = Eigen::Vector2d(-d.y(), d.x()) * side;
    place(d * (w.crosswalkFar() + rng.uniform(0.5, 4.0)) + lat * (w.halfWidth() + rng.uniform(0.6, 1.2)));
  }
}

// Cross traffic waiting at red on arms 0 and 2, pedestrians on their crosswalks, parked cars.
void addBackground(Scenario& sc, Rng& rng, int queue_max, int pedestrians)
{
  const Intersection& w = *sc.world;
  TrafficSim& t = *sc.traffic;
  for (int arm : {0, 2})
  {
    for (int lane = 0; lane < w.config().lanes; ++lane)
    {
      double d = 0.6;
      const int n = rng.integer(0, queue_max);
      for (int k = 0; k < n; ++k)
      {
        Maneuver m = lane == 0 ? Maneuver::kLeft : Maneuver::kStraight;
        if (lane == w.config().lanes - 1 && rng.chance(0.4))
        {
          m = Maneuver::kRight;
        }
        if (!rng.chance(0.5) && lane == 0)
        {
          m = Maneuver::kStraight;
        }
        Agent a = vehicleOnRoute(w, randomVehicleKind(rng), arm, lane, m, d, 0.0, rng);
        t.addAgent(a);
        d += a.l + rng.uniform(2.5, 4.0);
      }
    }
  }
  for (int k = 0; k < pedestrians; ++k)
  {
    const int arm = rng.chance(0.5) ? 0 : 2;
    // One draw per statement: the order of argument evaluation is unspecified in C++.
    const int dir = rng.integer(0, 1);
    const double start = rng.uniform(0.0, 6.0);
    const double offset = rng.uniform(0.0, 1.5);
    t.addAgent(pedestrian(w, arm, dir, start, offset, rng, 0.25));
  }
  addParkedRows(sc, rng, 0.3);
  addCones(sc, rng);
  const int parked = rng.integer(1, 3);
  for (int k = 0; k < parked; ++k)
  {
    const int arm = rng.integer(0, 3);
    const bool incoming = rng.chance(0.5);
    const double dist = w.stopDistance() + rng.uniform(15.0, 70.0);
    t.addAgent(parkedCar(w, arm, incoming, dist, rng));
  }
}

std::unique_ptr<Scenario> occludedPedestrian(Rng& rng, int lanes)
{
  IntersectionConfig wc;
  wc.lanes = lanes > 0 ? std::max(2, lanes) : 2;
  wc.signalised = true;
  TrafficConfig tc;
  tc.green = rng.uniform(20.0, 26.0);
  auto sc = makeBase(ScenarioFamily::kOccludedPedestrian, wc, tc, rng);
  const Intersection& w = *sc->world;
  TrafficSim& t = *sc->traffic;
  sc->pole_corner = 0;
  const Maneuver ego_m = rng.chance(0.7) ? Maneuver::kStraight : Maneuver::kLeft;
  const double ego_d = rng.uniform(24.0, 34.0);
  const double ego_v = rng.uniform(6.5, 8.0);
  sc->ego = t.addAgent(makeEgo(w, 0, ego_m, ego_d, ego_v, rng));
  // A bus (or truck) halted at the stop line of the next lane, about to turn right.
  Agent big = vehicleOnRoute(w, rng.chance(0.65) ? AgentKind::kBus : AgentKind::kTruck, kEgoArm, 1,
                             w.config().lanes == 2 ? Maneuver::kRight : Maneuver::kStraight, 0.9, 0.0, rng);
  big.start_time = rng.uniform(9.0, 14.0);
  t.addAgent(big);
  // The pedestrian steps off the kerb on the bus side (walk line 1 runs from +x to -x on arm 3).
  const double ped_start = rng.uniform(0.0, 0.8);
  const double ped_offset = rng.uniform(0.0, 0.6);
  sc->key_agent = t.addAgent(pedestrian(w, kEgoArm, 1, ped_start, ped_offset, rng));
  addBackground(*sc, rng, 2, rng.integer(1, 3));
  sc->spawn_rate = 0.02;
  return sc;
}

std::unique_ptr<Scenario> unprotectedLeft(Rng& rng, int lanes)
{
  IntersectionConfig wc;
  wc.lanes = lanes > 0 ? std::max(2, lanes) : 2;
  wc.signalised = true;
  TrafficConfig tc;
  tc.green = rng.uniform(24.0, 30.0);
  auto sc = makeBase(ScenarioFamily::kUnprotectedLeft, wc, tc, rng);
  const Intersection& w = *sc->world;
  TrafficSim& t = *sc->traffic;
  sc->pole_corner = 3;
  const double ego_d = rng.uniform(14.0, 24.0);
  const double ego_v = rng.uniform(5.0, 6.5);
  sc->ego = t.addAgent(makeEgo(w, 0, Maneuver::kLeft, ego_d, ego_v, rng));
  // Oncoming left-turning truck waiting a few metres into the junction (left-turn waiting zone).
  Agent truck = vehicleOnRoute(w, rng.chance(0.7) ? AgentKind::kTruck : AgentKind::kBus, 1, 0, Maneuver::kLeft,
                               -rng.uniform(2.0, 4.0), 0.0, rng);
  truck.start_time = rng.uniform(10.0, 14.0);
  t.addAgent(truck);
  // Oncoming straight cars in the outer lane, hidden behind the truck while far.
  const double v = rng.uniform(10.5, 12.5);
  Agent car = vehicleOnRoute(w, AgentKind::kCar, 1, 1, Maneuver::kStraight, rng.uniform(50.0, 62.0), v, rng);
  car.v_desired = v;
  sc->key_agent = t.addAgent(car);
  if (rng.chance(0.7))
  {
    const AgentKind kind = randomVehicleKind(rng);
    const double gap = rng.uniform(14.0, 22.0);
    const Agent& key = t.agents()[sc->key_agent];
    Agent second = vehicleOnRoute(w, kind, 1, 1, Maneuver::kStraight, key.route.stop_s - key.front() + gap, v, rng);
    second.v_desired = v;
    if (second.s > second.l)
    {
      t.addAgent(second);
    }
  }
  addBackground(*sc, rng, 2, rng.integer(0, 2));
  sc->spawn_rate = 0.02;
  return sc;
}

std::unique_ptr<Scenario> stalledVehicle(Rng& rng, int lanes)
{
  IntersectionConfig wc;
  wc.lanes = rng.chance(0.3) ? 1 : 2;
  if (lanes > 0)
  {
    wc.lanes = lanes;
  }
  wc.signalised = true;
  TrafficConfig tc;
  tc.green = rng.uniform(24.0, 30.0);
  auto sc = makeBase(ScenarioFamily::kStalledVehicle, wc, tc, rng);
  const Intersection& w = *sc->world;
  TrafficSim& t = *sc->traffic;
  sc->pole_corner = 0;
  // A broken-down car blocks the ego's lane before the junction ...
  Agent stalled = vehicleOnRoute(w, rng.chance(0.7) ? AgentKind::kCar : AgentKind::kVan, kEgoArm, 0,
                                 Maneuver::kStraight, rng.uniform(6.0, 18.0), 0.0, rng);
  stalled.stalled = true;
  stalled.v_desired = 0.0;
  const double stalled_rear = stalled.s - stalled.l / 2.0;
  // ... and a truck or bus already queued behind it hides it from the approaching ego.
  Agent big = vehicleOnRoute(w, rng.chance(0.6) ? AgentKind::kTruck : AgentKind::kBus, kEgoArm, 0, Maneuver::kStraight,
                             0.0, 0.0, rng);
  big.s = stalled_rear - rng.uniform(2.2, 3.5) - big.l / 2.0;
  const double v = rng.uniform(7.0, 8.5);
  Agent ego = makeEgo(w, 0, Maneuver::kStraight, 0.0, v, rng);
  ego.s = big.s - big.l / 2.0 - rng.uniform(28.0, 40.0) - ego.l / 2.0;
  sc->ego = t.addAgent(ego);
  t.addAgent(big);
  sc->key_agent = t.addAgent(stalled);
  addBackground(*sc, rng, 2, rng.integer(0, 2));
  sc->spawn_rate = 0.0;
  return sc;
}

std::unique_ptr<Scenario> dense(Rng& rng, int lanes)
{
  IntersectionConfig wc;
  wc.lanes = rng.integer(2, 3);
  if (lanes > 0)
  {
    wc.lanes = lanes;
  }
  wc.signalised = rng.chance(0.7);
  TrafficConfig tc;
  tc.green = rng.uniform(14.0, 22.0);
  tc.offset = rng.uniform(0.0, 40.0);
  auto sc = makeBase(ScenarioFamily::kDense, wc, tc, rng);
  const Intersection& w = *sc->world;
  TrafficSim& t = *sc->traffic;
  // The roadside unit watches the ego's approach from one of the two far corners.
  sc->pole_corner = rng.integer(0, 1);
  const Maneuver ego_m = randomManeuver(rng);
  const auto ego_lanes = w.lanesFor(ego_m);
  const int ego_lane = ego_lanes[rng.integer(0, static_cast<int>(ego_lanes.size()) - 1)];
  const double ego_d = rng.uniform(15.0, 40.0);
  const bool ego_green = !wc.signalised || t.signal(kEgoArm, 0.0) == SignalState::kGreen;
  const double ego_v = ego_green ? rng.uniform(6.0, 9.0) : stoppableSpeed(rng.uniform(6.0, 9.0), ego_d);
  sc->ego = t.addAgent(makeEgo(w, ego_lane, ego_m, ego_d, ego_v, rng));
  for (int arm = 0; arm < 4; ++arm)
  {
    const bool green = !wc.signalised || t.signal(arm, 0.0) == SignalState::kGreen;
    for (int lane = 0; lane < wc.lanes; ++lane)
    {
      double d = rng.uniform(0.6, 10.0);
      const int n = rng.integer(1, 3);
      for (int k = 0; k < n; ++k)
      {
        Maneuver m = Maneuver::kStraight;
        if (lane == 0 && rng.chance(0.4))
        {
          m = Maneuver::kLeft;
        }
        else if (lane == wc.lanes - 1 && rng.chance(0.4))
        {
          m = Maneuver::kRight;
        }
        Agent a = vehicleOnRoute(w, randomVehicleKind(rng), arm, lane, m, d, 0.0, rng);
        a.v = green ? a.v_desired * rng.uniform(0.5, 0.8) : stoppableSpeed(a.v_desired * 0.7, d);
        if (!wc.signalised)
        {
          a.v = stoppableSpeed(a.v_desired * 0.7, d);
        }
        t.addAgent(a);
        d += a.l + rng.uniform(6.0, 22.0);
      }
      // Vehicles that already crossed, on the outgoing lanes.
      if (rng.chance(0.6))
      {
        Agent a = vehicleOnRoute(w, randomVehicleKind(rng), (arm + 2) % 4, lane, Maneuver::kStraight, 0.0, 0.0, rng);
        a.s = a.route.exit_s + rng.uniform(8.0, 50.0);
        a.v = a.v_desired * 0.8;
        a.entered = true;
        t.addAgent(a);
      }
    }
  }
  const int peds = rng.integer(4, 9);
  for (int k = 0; k < peds; ++k)
  {
    const int arm = rng.integer(0, 3);
    const int dir = rng.integer(0, 1);
    const double start = rng.uniform(0.0, 10.0);
    const double offset = rng.uniform(0.0, 2.0);
    t.addAgent(pedestrian(w, arm, dir, start, offset, rng, 0.25));
  }
  addParkedRows(*sc, rng, 0.4);
  addCones(*sc, rng);
  const int parked = rng.integer(1, 4);
  for (int k = 0; k < parked; ++k)
  {
    const int arm = rng.integer(0, 3);
    const bool incoming = rng.chance(0.5);
    const double dist = w.stopDistance() + rng.uniform(15.0, 70.0);
    t.addAgent(parkedCar(w, arm, incoming, dist, rng));
  }
  sc->spawn_rate = 0.12;
  return sc;
}
}  // namespace

const char* scenarioName(ScenarioFamily family)
{
  switch (family)
  {
    case ScenarioFamily::kOccludedPedestrian:
      return "occluded_pedestrian";
    case ScenarioFamily::kUnprotectedLeft:
      return "unprotected_left";
    case ScenarioFamily::kStalledVehicle:
      return "stalled_vehicle";
    case ScenarioFamily::kDense:
      return "dense";
  }
  return "dense";
}

ScenarioFamily parseScenarioFamily(const std::string& name)
{
  for (ScenarioFamily f : {ScenarioFamily::kOccludedPedestrian, ScenarioFamily::kUnprotectedLeft,
                           ScenarioFamily::kStalledVehicle, ScenarioFamily::kDense})
  {
    if (name == scenarioName(f))
    {
      return f;
    }
  }
  throw Error("", "scenario family",
              "unknown scenario '" + name + "' (mix, occluded_pedestrian, unprotected_left, stalled_vehicle, dense)");
}

std::unique_ptr<Scenario> buildScenario(ScenarioFamily family, Rng& rng, int lanes)
{
  switch (family)
  {
    case ScenarioFamily::kOccludedPedestrian:
      return occludedPedestrian(rng, lanes);
    case ScenarioFamily::kUnprotectedLeft:
      return unprotectedLeft(rng, lanes);
    case ScenarioFamily::kStalledVehicle:
      return stalledVehicle(rng, lanes);
    case ScenarioFamily::kDense:
      return dense(rng, lanes);
  }
  return dense(rng, lanes);
}

void Scenario::spawn(Rng& rng)
{
  if (spawn_rate <= 0.0)
  {
    return;
  }
  const double p = spawn_rate * traffic->config().dt;
  for (int arm = 0; arm < 4; ++arm)
  {
    // One draw per arm and step keeps the stream independent of the traffic state.
    const double u = rng.uniform();
    const Maneuver m = randomManeuver(rng);
    const auto lanes = world->lanesFor(m);
    const int lane = lanes[rng.integer(0, static_cast<int>(lanes.size()) - 1)];
    const AgentKind kind = randomVehicleKind(rng);
    Agent a;
    sampleSize(kind, rng, a);
    if (u >= p)
    {
      continue;
    }
    placeOnRoute(*world, a, arm, lane, m, rng);
    a.s = a.l / 2.0 + 0.5;
    a.v = a.v_desired * 0.8;
    // Enter only with a clear stretch ahead, so that nobody has to brake hard at once.
    Rect2 clear = traffic->footprint(a);
    clear.center = a.path.pointAt(a.s + 12.0);
    clear.l = a.l + 24.0;
    if (traffic->isFree(clear, 0.5))
    {
      traffic->addAgent(a);
    }
  }
}

}  // namespace sim
}  // namespace dh_vlm
