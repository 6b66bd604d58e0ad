// Traffic rules and kinematics of the synthetic scenarios (IDM car-following, right of way,
// pedestrian gap acceptance, overlap guard).
#include "dh_vlm/sim/traffic.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace sim
{
namespace
{
constexpr double kMinGap = 2.0;        // IDM s0 (m)
constexpr double kStopLineGap = 0.8;   // vehicles stop this far before their stop line
constexpr double kCommitDecel = 3.0;   // a vehicle that would need more to stop is committed
constexpr double kLateralAccel = 2.0;  // curve speed limit (m/s^2)

double pointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  const Eigen::Vector2d d = b - a;
  const double len2 = d.squaredNorm();
  const double u = len2 > 0.0 ? std::clamp((p - a).dot(d) / len2, 0.0, 1.0) : 0.0;
  return (a + u * d - p).norm();
}
}  // namespace

data::ObjectClass objectClassOf(AgentKind kind)
{
  switch (kind)
  {
    case AgentKind::kCar:
      return data::ObjectClass::kCar;
    case AgentKind::kVan:
      return data::ObjectClass::kVan;
    case AgentKind::kTruck:
      return data::ObjectClass::kTruck;
    case AgentKind::kBus:
      return data::ObjectClass::kBus;
    case AgentKind::kCyclist:
      return data::ObjectClass::kCyclist;
    case AgentKind::kPedestrian:
      return data::ObjectClass::kPedestrian;
    case AgentKind::kMotorcyclist:
      return data::ObjectClass::kMotorcyclist;
    case AgentKind::kTricyclist:
      return data::ObjectClass::kTricyclist;
    case AgentKind::kBarrowlist:
      return data::ObjectClass::kBarrowlist;
    case AgentKind::kTrafficCone:
      return data::ObjectClass::kTrafficCone;
  }
  return data::ObjectClass::kCar;
}

const char* agentKindName(AgentKind kind)
{
  switch (kind)
  {
    case AgentKind::kCar:
      return "Car";
    case AgentKind::kVan:
      return "Van";
    case AgentKind::kTruck:
      return "Truck";
    case AgentKind::kBus:
      return "Bus";
    case AgentKind::kCyclist:
      return "Cyclist";
    case AgentKind::kPedestrian:
      return "Pedestrian";
    case AgentKind::kMotorcyclist:
      return "Motorcyclist";
    case AgentKind::kTricyclist:
      return "Tricyclist";
    case AgentKind::kBarrowlist:
      return "Barrowlist";
    case AgentKind::kTrafficCone:
      // The release's spelling.
      return "Trafficcone";
  }
  return "Car";
}

void sampleSize(AgentKind kind, Rng& rng, Agent& a)
{
  a.kind = kind;
  // Paint from black to white: vehicles spread widest in reflectivity.
  double refl_lo = 0.05;
  double refl_hi = 0.6;
  switch (kind)
  {
    case AgentKind::kCar:
      a.l = rng.uniform(4.2, 4.9);
      a.w = rng.uniform(1.75, 1.95);
      a.h = rng.uniform(1.4, 1.65);
      a.v_desired = rng.uniform(9.0, 12.5);
      break;
    case AgentKind::kVan:
      a.l = rng.uniform(4.8, 5.4);
      a.w = rng.uniform(1.9, 2.05);
      a.h = rng.uniform(1.9, 2.3);
      a.v_desired = rng.uniform(8.5, 11.5);
      break;
    case AgentKind::kTruck:
      a.l = rng.uniform(8.0, 10.0);
      a.w = rng.uniform(2.4, 2.55);
      a.h = rng.uniform(3.2, 3.8);
      a.v_desired = rng.uniform(7.5, 10.0);
      break;
    case AgentKind::kBus:
      a.l = rng.uniform(10.5, 12.0);
      a.w = rng.uniform(2.5, 2.6);
      a.h = rng.uniform(3.1, 3.4);
      a.v_desired = rng.uniform(7.5, 10.0);
      break;
    case AgentKind::kCyclist:
      a.l = rng.uniform(1.6, 1.85);
      a.w = rng.uniform(0.6, 0.75);
      a.h = rng.uniform(1.55, 1.75);
      a.v_desired = rng.uniform(3.5, 5.5);
      refl_lo = 0.08;
      refl_hi = 0.35;
      break;
    case AgentKind::kPedestrian:
      a.l = rng.uniform(0.45, 0.7);
      a.w = rng.uniform(0.45, 0.7);
      a.h = rng.uniform(1.55, 1.8);
      a.v_desired = rng.uniform(1.1, 1.6);
      refl_lo = 0.08;
      refl_hi = 0.3;
      break;
    case AgentKind::kMotorcyclist:
      // The reference size: ~1.8 x 0.8 x 1.6 m.
      a.l = rng.uniform(1.7, 1.95);
      a.w = rng.uniform(0.7, 0.9);
      a.h = rng.uniform(1.5, 1.7);
      a.v_desired = rng.uniform(6.0, 9.0);
      refl_lo = 0.08;
      refl_hi = 0.45;
      break;
    case AgentKind::kTricyclist:
      a.l = rng.uniform(2.4, 2.9);
      a.w = rng.uniform(1.1, 1.35);
      a.h = rng.uniform(1.5, 1.8);
      a.v_desired = rng.uniform(4.5, 7.0);
      refl_lo = 0.08;
      refl_hi = 0.45;
      break;
    case AgentKind::kBarrowlist:
      a.l = rng.uniform(1.4, 1.8);
      a.w = rng.uniform(0.7, 0.9);
      a.h = rng.uniform(1.1, 1.4);
      a.v_desired = rng.uniform(0.8, 1.2);
      refl_lo = 0.08;
      refl_hi = 0.3;
      break;
    case AgentKind::kTrafficCone:
      // The reference size: ~0.3 x 0.3 x 0.4 m; retro-reflective bands.
      a.l = rng.uniform(0.26, 0.36);
      a.w = a.l;
      a.h = rng.uniform(0.35, 0.5);
      a.v_desired = 0.0;
      refl_lo = 0.5;
      refl_hi = 0.9;
      break;
  }
  a.reflectivity = static_cast<float>(rng.uniform(refl_lo, refl_hi));
}

TrafficSim::TrafficSim(const Intersection& world, const TrafficConfig& config) : world_(world), config_(config) {}

Rect2 TrafficSim::footprint(const Agent& a) const
{
  return footprintAt(a, a.s);
}

Rect2 TrafficSim::footprintAt(const Agent& a, double s) const
{
  // Front and rear axle region both on the path: the body lies along the chord, so long
  // vehicles cut the inside of a turn (off-tracking) instead of swinging their ends out.
  const Eigen::Vector2d front = a.path.pointAt(s + 0.4 * a.l);
  const Eigen::Vector2d rear = a.path.pointAt(s - 0.4 * a.l);
  const Eigen::Vector2d d = front - rear;
  if (d.squaredNorm() < 1e-12)
  {
    return Rect2{a.path.pointAt(s), a.path.headingAt(s), a.l, a.w};
  }
  return Rect2{0.5 * (front + rear), std::atan2(d.y(), d.x()), a.l, a.w};
}

AgentPose TrafficSim::pose(const Agent& a) const
{
  const Rect2 r = footprint(a);
  return AgentPose{a.active, r.center.x(), r.center.y(), r.yaw, a.v};
}

bool TrafficSim::isFree(const Rect2& r, double margin) const
{
  for (const auto& other : agents_)
  {
    if (other.active && rectsOverlap(r, footprint(other), margin))
    {
      return false;
    }
  }
  return true;
}

int TrafficSim::addAgent(Agent agent)
{
  if (!isFree(footprint(agent), 0.3))
  {
    return -1;
  }
  agent.id = static_cast<int>(agents_.size());
  agent.active = true;
  if (agent.route.connector >= 0 && agent.front() >= agent.route.stop_s)
  {
    agent.entered = true;
  }
  agents_.push_back(agent);
  return agent.id;
}

SignalState TrafficSim::signal(int arm, double t) const
{
  if (!config_.signalised)
  {
    return SignalState::kGreen;
  }
  const double half = config_.green + config_.yellow + config_.all_red;
  double c = std::fmod(t + config_.offset, 2.0 * half);
  if (c < 0.0)
  {
    c += 2.0 * half;
  }
  // Arms 1 and 3 own the first half of the cycle.
  const bool first = (arm % 2) == 1;
  const double local = first ? c : std::fmod(c + half, 2.0 * half);
  if (local < config_.green)
  {
    return SignalState::kGreen;
  }
  if (local < config_.green + config_.yellow)
  {
    return SignalState::kYellow;
  }
  return SignalState::kRed;
}

int TrafficSim::guardStops() const
{
  int n = 0;
  for (const auto& a : agents_)
  {
    n += a.guard_stops;
  }
  return n;
}

bool TrafficSim::occupiesJunction(const Agent& a) const
{
  if (!a.active || a.route.connector < 0)
  {
    return false;
  }
  const bool inside = a.entered && a.s - a.l / 2.0 < a.route.exit_s;
  return inside || (a.committed && !a.entered);
}

bool TrafficSim::scanAhead(const Agent& a, const std::vector<Obstacle>& obstacles, double look, double margin,
                           double& gap, double& leader_speed) const
{
  const Eigen::Vector2d here = a.path.pointAt(a.s);
  std::vector<const Obstacle*> near;
  for (const auto& o : obstacles)
  {
    if (o.agent == a.id)
    {
      continue;
    }
    const double reach = look + a.l + 0.5 * (o.rect.l + o.rect.w) + 2.0;
    if ((o.rect.center - here).squaredNorm() < reach * reach)
    {
      near.push_back(&o);
    }
  }
  if (near.empty())
  {
    return false;
  }
  const double limit = a.w / 2.0 + margin;
  // Beyond `limit` from the centre line only the body's cut of a turn can still reach an
  // obstacle; those candidates get the exact footprint test.
  const double broad = limit + 0.25 * a.l;
  const double f = a.front();
  for (double d = 0.0; d <= look; d += 0.5)
  {
    const Eigen::Vector2d p = a.path.pointAt(f + d);
    for (const Obstacle* o : near)
    {
      const Eigen::Vector2d q = p - o->rect.center;
      const double lx = std::fabs(o->c * q.x() + o->sn * q.y()) - o->rect.l / 2.0;
      const double ly = std::fabs(-o->sn * q.x() + o->c * q.y()) - o->rect.w / 2.0;
      const double ox = std::max(lx, 0.0);
      const double oy = std::max(ly, 0.0);
      const double dist2 = ox * ox + oy * oy;
      const bool hit = dist2 < limit * limit || (a.isVehicle() && dist2 < broad * broad &&
                                                 rectsOverlap(footprintAt(a, a.s + d), o->rect, margin));
      if (hit)
      {
        gap = d;
        leader_speed = std::max(0.0, o->velocity.dot(a.path.tangentAt(f + d)));
        return true;
      }
    }
  }
  return false;
}

void TrafficSim::updateRightOfWay()
{
  const double t = time_;
  for (auto& a : agents_)
  {
    if (!a.active || a.route.connector < 0 || a.entered || a.stalled)
    {
      continue;
    }
    const double d = a.route.stop_s - a.front();
    if (!config_.signalised && a.stop_arrival < 0.0 && d < 2.5 && a.v < 0.3)
    {
      a.stop_arrival = t;
    }
  }
  std::vector<int> occupying;
  std::vector<int> candidates;
  for (const auto& a : agents_)
  {
    if (occupiesJunction(a))
    {
      occupying.push_back(a.id);
    }
    if (a.active && a.route.connector >= 0 && !a.entered && !a.stalled && !a.committed && t >= a.start_time &&
        a.route.stop_s - a.front() < 60.0)
    {
      candidates.push_back(a.id);
    }
  }
  std::sort(candidates.begin(), candidates.end(),
            [&](int x, int y)
            {
              const double dx = agents_[x].route.stop_s - agents_[x].front();
              const double dy = agents_[y].route.stop_s - agents_[y].front();
              return dx != dy ? dx < dy : x < y;
            });
  auto sameLane = [](const Agent& x, const Agent& y)
  { return x.route.arm_from == y.route.arm_from && x.route.lane_from == y.route.lane_from; };
  for (int id : candidates)
  {
    Agent& a = agents_[id];
    const double d = a.route.stop_s - a.front();
    bool ok = true;
    if (config_.signalised)
    {
      const SignalState st = signal(a.route.arm_from, t);
      if (st == SignalState::kRed || (st == SignalState::kYellow && d > a.v * a.v / (2.0 * kCommitDecel) + 1.0))
      {
        ok = false;
      }
    }
    else
    {
      if (a.stop_arrival < 0.0)
      {
        ok = false;
      }
      for (int other : candidates)
      {
        const Agent& b = agents_[other];
        if (!ok)
        {
          break;
        }
        if (other != id && b.stop_arrival >= 0.0 && world_.conflict(a.route, b.route) && !sameLane(a, b) &&
            (b.stop_arrival < a.stop_arrival || (b.stop_arrival == a.stop_arrival && b.id < a.id)))
        {
          ok = false;
        }
      }
    }
    for (int other : occupying)
    {
      if (!ok)
      {
        break;
      }
      const Agent& b = agents_[other];
      if (world_.conflict(a.route, b.route) && !sameLane(a, b))
      {
        ok = false;
      }
    }
    if (ok && config_.signalised && a.route.maneuver == Maneuver::kLeft)
    {
      const double gap_time = a.is_ego ? config_.ego_gap_time : config_.gap_time;
      for (const auto& b : agents_)
      {
        if (!b.active || b.route.connector < 0 || b.entered || b.stalled || b.route.maneuver == Maneuver::kLeft ||
            b.route.arm_from != (a.route.arm_from + 2) % 4 || !world_.conflict(a.route, b.route) ||
            signal(b.route.arm_from, t) == SignalState::kRed)
        {
          continue;
        }
        const double db = b.route.stop_s - b.front();
        if (db >= 0.0 && db < 80.0 && db / std::max(b.v, 1.0) < gap_time && t >= b.start_time)
        {
          ok = false;
          break;
        }
      }
    }
    a.permitted = ok;
    if (ok && d < a.v * a.v / (2.0 * kCommitDecel) + 2.5)
    {
      a.committed = true;
      occupying.push_back(id);
    }
  }
}

double TrafficSim::vehicleAccel(const Agent& a, const std::vector<Obstacle>& obstacles) const
{
  if (a.stalled || time_ < a.start_time)
  {
    return a.v > 0.0 ? -6.0 : 0.0;
  }
  const double a_max = 1.5;
  const double b_comf = a.is_ego ? 2.5 : 2.0;
  const double headway = a.is_ego ? 1.5 : 1.2;
  const double margin = a.is_ego ? 0.55 : 0.35;
  const double look = std::clamp(a.v * 4.0 + 15.0, 20.0, 60.0);
  double gap = 1e9;
  double vl = 0.0;
  bool leader = scanAhead(a, obstacles, look, margin, gap, vl);
  if (a.route.connector >= 0 && !a.entered && !a.permitted && !a.committed)
  {
    // The stop line acts as a standing obstacle; kMinGap is taken off so that the
    // vehicle halts kStopLineGap before the line instead of s0 before it.
    const double g = std::max(0.0, a.route.stop_s - a.front() - kStopLineGap) + kMinGap;
    if (g < gap)
    {
      gap = g;
      vl = 0.0;
      leader = true;
    }
  }
  // Desired speed, limited by the curvature of the path ahead and the braking to reach it.
  double v0 = a.v_desired;
  for (double ds = 0.0; ds <= 40.0; ds += 2.0)
  {
    const double k = a.path.curvatureAt(a.s + ds);
    if (k > 1e-3)
    {
      const double vc = std::sqrt(kLateralAccel / k);
      v0 = std::min(v0, std::sqrt(vc * vc + 2.0 * b_comf * ds));
    }
  }
  double acc = a_max * (1.0 - std::pow(a.v / std::max(v0, 0.1), 4.0));
  if (leader)
  {
    const double s_star = kMinGap + std::max(0.0, a.v * headway + a.v * (a.v - vl) / (2.0 * std::sqrt(a_max * b_comf)));
    const double ratio = s_star / std::max(gap, 0.05);
    acc -= a_max * ratio * ratio;
  }
  return std::clamp(acc, -8.0, a_max);
}

double TrafficSim::pedestrianAccel(Agent& a, const std::vector<Obstacle>& obstacles) const
{
  double target = a.v_desired;
  if (time_ < a.start_time || a.s >= a.path.length() - a.l / 2.0 - 0.05 || a.stalled)
  {
    target = 0.0;
  }
  else
  {
    double gap = 0.0;
    double vl = 0.0;
    bool blocked = scanAhead(a, obstacles, 1.5, 0.3, gap, vl);
    // Gap acceptance at the kerb: do not step into the path of a vehicle that could not stop
    // for it. Once on the road a pedestrian keeps walking (vehicles yield to it).
    const Eigen::Vector2d p0 = a.path.pointAt(a.s);
    const Eigen::Vector2d p1 = a.path.pointAt(a.s + 3.0);
    const bool at_kerb = a.front() < a.kerb_s + 0.3;
    for (const auto& v : agents_)
    {
      if (blocked || !at_kerb)
      {
        break;
      }
      if (!v.active || !v.isVehicle() || v.v < 0.3)
      {
        continue;
      }
      const double reach = v.v * v.v / (2.0 * 3.5) + 1.5;
      for (double d = 0.0; d <= reach; d += 0.5)
      {
        if (pointSegmentDistance(v.path.pointAt(v.front() + d), p0, p1) < v.w / 2.0 + 0.7)
        {
          blocked = true;
          break;
        }
      }
    }
    a.blocked = blocked;
    if (blocked)
    {
      target = 0.0;
    }
  }
  return std::clamp((target - a.v) / 0.4, -4.0, 1.5);
}

void TrafficSim::step()
{
  const double dt = config_.dt;
  updateRightOfWay();
  // Obstacles: every active agent as it is now, plus where walking pedestrians will be in the
  // next 4 s (vehicles yield to those, pedestrians ignore them).
  std::vector<Obstacle> vehicle_view;
  std::vector<Obstacle> pedestrian_view;
  for (const auto& b : agents_)
  {
    if (!b.active)
    {
      continue;
    }
    Obstacle o;
    o.rect = footprint(b);
    o.c = std::cos(o.rect.yaw);
    o.sn = std::sin(o.rect.yaw);
    o.speed = b.v;
    o.velocity = b.path.tangentAt(b.s) * b.v;
    o.agent = b.id;
    vehicle_view.push_back(o);
    pedestrian_view.push_back(o);
    const bool walking = !b.isVehicle() && !b.stalled && !b.blocked && time_ >= b.start_time - 1.0 &&
                         b.s < b.path.length() - b.l / 2.0 - 0.05;
    if (walking)
    {
      for (double tau = 0.5; tau <= 4.01; tau += 0.5)
      {
        const double sp = std::min(b.s + b.v_desired * tau, b.path.length() - b.l / 2.0);
        Obstacle pr = o;
        pr.rect = Rect2{b.path.pointAt(sp), b.path.headingAt(sp), b.l + 0.4, b.w + 0.4};
        pr.velocity = Eigen::Vector2d::Zero();
        vehicle_view.push_back(pr);
      }
    }
  }
  std::vector<double> acc(agents_.size(), 0.0);
  for (auto& a : agents_)
  {
    if (!a.active)
    {
      continue;
    }
    acc[a.id] = a.isVehicle() ? vehicleAccel(a, vehicle_view) : pedestrianAccel(a, pedestrian_view);
  }
  // Integrate and guard, one agent at a time, against everybody's latest footprint.
  for (auto& a : agents_)
  {
    if (!a.active || a.stalled)
    {
      continue;
    }
    const double v_new = std::max(0.0, a.v + acc[a.id] * dt);
    double ds = 0.5 * (a.v + v_new) * dt;
    if (v_new == 0.0 && acc[a.id] < 0.0)
    {
      // Stopped within the step: distance covered until standstill.
      ds = a.v * a.v / (2.0 * -acc[a.id]);
      ds = std::min(ds, a.v * dt);
    }
    if (ds <= 0.0)
    {
      a.v = v_new;
      continue;
    }
    const double old_s = a.s;
    a.s += ds;
    const Rect2 mine = footprint(a);
    int clash = -1;
    for (const auto& b : agents_)
    {
      if (b.id != a.id && b.active && rectsOverlap(mine, footprint(b), 0.0))
      {
        clash = b.id;
        break;
      }
    }
    if (clash >= 0)
    {
      a.s = old_s;
      a.v = 0.0;
      ++a.guard_stops;
      guard_events_.push_back(GuardEvent{time_, a.id, clash});
      continue;
    }
    a.v = v_new;
    if (a.route.connector >= 0 && !a.entered && a.front() >= a.route.stop_s)
    {
      a.entered = true;
    }
    if (a.isVehicle() && a.front() >= a.path.length())
    {
      a.active = false;
    }
  }
  time_ += dt;
}

}  // namespace sim
}  // namespace dh_vlm
