// The cooperation-oriented QA set (qa.h).
#include "dh_vlm/dataset/qa.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/sample_io.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>

namespace dh_vlm
{
namespace dataset
{
namespace
{
using Json = nlohmann::json;

// ---------------------------------------------------------------- text helpers
std::uint64_t fnv1a(const std::string& s)
{
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s)
  {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

// One of several phrasings, chosen by the record id (deterministic, spread over the set).
const std::string& pick(const std::vector<std::string>& options, const std::string& id)
{
  return options[fnv1a(id) % options.size()];
}

std::string num(double v, int decimals)
{
  char b[64];
  const double r = std::round(v * std::pow(10.0, decimals)) / std::pow(10.0, decimals);
  std::snprintf(b, sizeof(b), "%.*f", decimals, r == 0.0 ? 0.0 : r);  // no "-0"
  return b;
}

// Replaces every {key} in a template.
std::string fill(std::string t, const std::map<std::string, std::string>& values)
{
  for (const auto& [k, v] : values)
  {
    const std::string key = "{" + k + "}";
    for (std::size_t p = t.find(key); p != std::string::npos; p = t.find(key, p + v.size()))
    {
      t.replace(p, key.size(), v);
    }
  }
  return t;
}

std::string capitalise(std::string s)
{
  if (!s.empty() && s[0] >= 'a' && s[0] <= 'z')
    s[0] = static_cast<char>(s[0] - 'a' + 'A');
  return s;
}

std::string className(data::ObjectClass c, bool plural = false)
{
  switch (c)
  {
    case data::ObjectClass::kCar:
      return plural ? "cars" : "car";
    case data::ObjectClass::kTruck:
      return plural ? "trucks" : "truck";
    case data::ObjectClass::kVan:
      return plural ? "vans" : "van";
    case data::ObjectClass::kBus:
      return plural ? "buses" : "bus";
    case data::ObjectClass::kPedestrian:
      return plural ? "pedestrians" : "pedestrian";
    case data::ObjectClass::kCyclist:
      return plural ? "cyclists" : "cyclist";
    case data::ObjectClass::kTricyclist:
      return plural ? "tricyclists" : "tricyclist";
    case data::ObjectClass::kMotorcyclist:
      return plural ? "motorcyclists" : "motorcyclist";
    case data::ObjectClass::kBarrowlist:
      return plural ? "people pushing barrows" : "person pushing a barrow";
    case data::ObjectClass::kTrafficCone:
      return plural ? "traffic cones" : "traffic cone";
    default:
      return plural ? "unknown objects" : "unknown object";
  }
}

std::string counted(int n, data::ObjectClass c)
{
  return std::to_string(n) + " " + className(c, n != 1);
}

std::string direction(const Eigen::Vector2d& p)
{
  const double a = std::atan2(p.y(), p.x()) * 180.0 / M_PI;
  const double b = std::abs(a);
  const char* side = a >= 0 ? "left" : "right";
  if (b <= 22.5)
    return "ahead";
  if (b <= 67.5)
    return std::string("ahead-") + side;
  if (b <= 112.5)
    return std::string("to the ") + side;
  if (b <= 157.5)
    return std::string("behind-") + side;
  return "behind";
}

std::string where(const Eigen::Vector2d& p)
{
  return num(p.norm(), 0) + " m " + direction(p);
}

std::string motion(const GtAgent& a)
{
  const double v = a.velocity.norm();
  if (v < 0.5)
    return "stationary";
  const double ang = std::atan2(a.velocity.y(), a.velocity.x()) * 180.0 / M_PI;
  std::string m;
  if (std::abs(ang) < 30.0)
    m = "moving the same way as the ego";
  else if (std::abs(ang) > 150.0)
    m = "coming towards the ego";
  else
    m = ang > 0 ? "crossing to the left" : "crossing to the right";
  return m + " at " + num(v, 1) + " m/s";
}

const std::vector<data::ObjectClass>& allClasses()
{
  static const std::vector<data::ObjectClass> c = {data::ObjectClass::kCar,        data::ObjectClass::kVan,
                                                   data::ObjectClass::kTruck,      data::ObjectClass::kBus,
                                                   data::ObjectClass::kPedestrian, data::ObjectClass::kCyclist,
                                                   data::ObjectClass::kTricyclist, data::ObjectClass::kMotorcyclist,
                                                   data::ObjectClass::kBarrowlist, data::ObjectClass::kTrafficCone};
  return c;
}

bool isVehicle(data::ObjectClass c)
{
  return c == data::ObjectClass::kCar || c == data::ObjectClass::kVan || c == data::ObjectClass::kTruck ||
         c == data::ObjectClass::kBus;
}
bool isVulnerable(data::ObjectClass c)
{
  return c == data::ObjectClass::kPedestrian || c == data::ObjectClass::kCyclist ||
         c == data::ObjectClass::kTricyclist || c == data::ObjectClass::kMotorcyclist ||
         c == data::ObjectClass::kBarrowlist;
}

std::string waypointText(const std::vector<Eigen::Vector2d>& xy)
{
  std::string s;
  for (std::size_t k = 0; k < xy.size(); ++k)
  {
    s += (k ? " (" : "(") + num(xy[k].x(), 1) + ", " + num(xy[k].y(), 1) + ")";
  }
  return s;
}

Json waypointJson(const std::vector<Eigen::Vector2d>& xy)
{
  Json j = Json::array();
  for (const auto& p : xy)
  {
    j.push_back({std::round(p.x() * 10.0) / 10.0, std::round(p.y() * 10.0) / 10.0});
  }
  return j;
}

// ---------------------------------------------------------------- map geometry (world)
using Polyline = std::vector<Eigen::Vector2d>;

double headingAtEnd(const Polyline& l)
{
  if (l.size() < 2)
    return 0.0;
  const Eigen::Vector2d d = l.back() - l[l.size() - 2];
  return std::atan2(d.y(), d.x());
}

double angleDiff(double a, double b)
{
  return std::abs(std::atan2(std::sin(a - b), std::cos(a - b)));
}

// Distance of p to a polyline, the arc length of the nearest point and the segment heading there.
struct Projection
{
  double distance = 1e300;
  double s = 0.0;
  double heading = 0.0;
};
Projection project(const Polyline& l, const Eigen::Vector2d& p)
{
  Projection best;
  double acc = 0.0;
  for (std::size_t i = 0; i + 1 < l.size(); ++i)
  {
    const Eigen::Vector2d d = l[i + 1] - l[i];
    const double len = d.norm();
    if (len < 1e-9)
      continue;
    const double u = std::clamp((p - l[i]).dot(d) / (len * len), 0.0, 1.0);
    const double dist = (l[i] + u * d - p).norm();
    if (dist < best.distance)
    {
      best.distance = dist;
      best.s = acc + u * len;
      best.heading = std::atan2(d.y(), d.x());
    }
    acc += len;
  }
  return best;
}

double length(const Polyline& l)
{
  double s = 0.0;
  for (std::size_t i = 0; i + 1 < l.size(); ++i)
    s += (l[i + 1] - l[i]).norm();
  return s;
}

// The point at arc length s (extrapolated along the last segment past the end).
Eigen::Vector2d pointAt(const Polyline& l, double s)
{
  double acc = 0.0;
  for (std::size_t i = 0; i + 1 < l.size(); ++i)
  {
    const double len = (l[i + 1] - l[i]).norm();
    if (acc + len >= s && len > 1e-9)
    {
      return l[i] + (l[i + 1] - l[i]) * ((s - acc) / len);
    }
    acc += len;
  }
  const std::size_t n = l.size();
  Eigen::Vector2d d = n >= 2 ? Eigen::Vector2d(l[n - 1] - l[n - 2]) : Eigen::Vector2d(1.0, 0.0);
  if (d.norm() < 1e-9)
    d = Eigen::Vector2d(1.0, 0.0);
  return l.back() + d.normalized() * (s - acc);
}

// Arc length where the polyline first crosses segment [a, b], or nothing.
std::optional<double> crossing(const Polyline& l, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  double acc = 0.0;
  for (std::size_t i = 0; i + 1 < l.size(); ++i)
  {
    const Eigen::Vector2d p = l[i], r = l[i + 1] - l[i], q = a, s = b - a;
    const double den = r.x() * s.y() - r.y() * s.x();
    if (std::abs(den) > 1e-12)
    {
      const Eigen::Vector2d qp = q - p;
      const double t = (qp.x() * s.y() - qp.y() * s.x()) / den;
      const double u = (qp.x() * r.y() - qp.y() * r.x()) / den;
      if (t >= 0.0 && t <= 1.0 && u >= 0.0 && u <= 1.0)
        return acc + t * r.norm();
    }
    acc += r.norm();
  }
  return std::nullopt;
}

struct EgoPlace
{
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();  // world
  double heading = 0.0;                          // world
};

EgoPlace egoPlace(const Sample& s)
{
  EgoPlace e;
  e.xy = s.vehicle_lidar_to_world.translation().head<2>();
  e.heading = std::atan2(s.vehicle_lidar_to_world.linear()(1, 0), s.vehicle_lidar_to_world.linear()(0, 0));
  return e;
}

Eigen::Vector2d toEgo(const Sample& s, const Eigen::Vector2d& world)
{
  const Eigen::Vector3d p(world.x(), world.y(), s.vehicle_lidar_to_world.translation().z());
  return (s.vehicle_lidar_to_world.inverse() * p).head<2>();
}

// The lane under the ego: nearest centreline within 4 m whose direction is within 60 deg.
const data::MapLane* egoLane(const data::HdMap& map, const EgoPlace& e, Projection* where_on = nullptr)
{
  const data::MapLane* best = nullptr;
  Projection bp;
  for (const auto& l : map.lanes)
  {
    const Projection p = project(l.centerline, e.xy);
    if (p.distance < 4.0 && angleDiff(p.heading, e.heading) < M_PI / 3 && p.distance < bp.distance)
    {
      bp = p;
      best = &l;
    }
  }
  if (where_on)
    *where_on = bp;
  return best;
}

struct Topology
{
  bool has_junction = false;
  int approaches = 0;
  int lanes_per_approach = 0;
  int crosswalks = 0;
  int stop_lines = 0;
  bool traffic_control = false;
  Eigen::Vector2d junction_centre = Eigen::Vector2d::Zero();  // world
};

Topology topology(const data::HdMap& map, const EgoPlace& e)
{
  Topology t;
  for (const auto& l : map.lanes)
    t.traffic_control = t.traffic_control || l.has_traffic_control;
  const data::MapPolygon* junction = nullptr;
  double best = 1e300;
  for (const auto& j : map.junctions)
  {
    if (j.points.empty())
      continue;
    Eigen::Vector2d c = Eigen::Vector2d::Zero();
    for (const auto& p : j.points)
      c += p;
    c /= static_cast<double>(j.points.size());
    if ((c - e.xy).norm() < best)
    {
      best = (c - e.xy).norm();
      junction = &j;
      t.junction_centre = c;
    }
  }
  if (!junction || best > 150.0)
    return t;
  t.has_junction = true;
  double radius = 0.0;
  for (const auto& p : junction->points)
    radius = std::max(radius, (p - t.junction_centre).norm());
  // Approaches: lanes leading into a junction lane and ending near this junction, grouped by
  // their final heading.
  std::vector<std::pair<double, int>> groups;
  for (const auto& l : map.lanes)
  {
    if (l.is_intersection || l.centerline.size() < 2 ||
        (l.centerline.back() - t.junction_centre).norm() > radius + 10.0)
      continue;
    bool into_junction = false;
    for (const auto& id : l.successors)
    {
      const data::MapLane* next = map.findLane(id);
      into_junction = into_junction || (next && next->is_intersection);
    }
    if (!into_junction)
      continue;
    const double h = headingAtEnd(l.centerline);
    bool placed = false;
    for (auto& g : groups)
    {
      if (angleDiff(g.first, h) < M_PI / 6)
      {
        ++g.second;
        placed = true;
        break;
      }
    }
    if (!placed)
      groups.push_back({h, 1});
  }
  t.approaches = static_cast<int>(groups.size());
  for (const auto& g : groups)
    t.lanes_per_approach = std::max(t.lanes_per_approach, g.second);
  const double near = radius + 15.0;
  for (const auto& c : map.crosswalks)
    t.crosswalks += (!c.points.empty() && (c.points[0] - t.junction_centre).norm() < near) ? 1 : 0;
  for (const auto& c : map.stop_lines)
    t.stop_lines += (!c.points.empty() && (c.points[0] - t.junction_centre).norm() < near) ? 1 : 0;
  return t;
}

std::string topologyText(const Topology& t)
{
  if (!t.has_junction)
    return "a road without a junction nearby";
  std::string kind = t.approaches == 4   ? "a four-way intersection"
                     : t.approaches == 3 ? "a three-way junction"
                                         : "a junction with " + std::to_string(t.approaches) + " approaches";
  std::string s = kind;
  if (t.lanes_per_approach > 0)
    s += " with " + std::to_string(t.lanes_per_approach) + (t.lanes_per_approach == 1 ? " lane" : " lanes") +
         " per approach";
  s += ", " + std::to_string(t.crosswalks) + (t.crosswalks == 1 ? " crosswalk" : " crosswalks") + " and " +
       std::to_string(t.stop_lines) + (t.stop_lines == 1 ? " stop line" : " stop lines");
  return s;
}

std::string controlText(const std::string& control, const Topology& t)
{
  if (control == "signal")
    return "traffic signals control the junction";
  if (control == "all_way_stop")
    return "an all-way stop controls the junction";
  return t.traffic_control ? "the map marks the junction lanes as traffic-controlled"
                           : "the map records no traffic control";
}

// ---------------------------------------------------------------- candidates
struct Route
{
  std::string maneuver;
  Polyline path;  // world, starting at the ego's projection on its lane
};

// Appends a lane's centreline (from arc length s0) to a path.
void appendLane(Polyline& path, const data::MapLane& l, double s0)
{
  double acc = 0.0;
  bool started = s0 <= 0.0;
  if (!started)
    path.push_back(pointAt(l.centerline, s0));
  for (std::size_t i = 0; i + 1 < l.centerline.size(); ++i)
  {
    const double len = (l.centerline[i + 1] - l.centerline[i]).norm();
    if (started || acc + len > s0)
    {
      if (started && (path.empty() || (path.back() - l.centerline[i]).norm() > 1e-6))
        path.push_back(l.centerline[i]);
      started = true;
    }
    acc += len;
  }
  if (!l.centerline.empty() && (path.empty() || (path.back() - l.centerline.back()).norm() > 1e-6))
    path.push_back(l.centerline.back());
}

std::vector<Route> routes(const data::HdMap* map, const EgoPlace& e)
{
  std::vector<Route> out;
  Projection pr;
  const data::MapLane* lane = map ? egoLane(*map, e, &pr) : nullptr;
  if (!lane)
  {
    Route r;
    r.maneuver = "keep_heading";
    const Eigen::Vector2d d(std::cos(e.heading), std::sin(e.heading));
    r.path = {e.xy, e.xy + d * 200.0};
    out.push_back(r);
    return out;
  }
  // Follows successors (the first one past the junction) until the path is long enough.
  auto extend = [&](Polyline& path, const data::MapLane* l)
  {
    for (int guard = 0; l && guard < 6 && length(path) < 120.0; ++guard)
    {
      const data::MapLane* next = nullptr;
      for (const auto& id : l->successors)
      {
        if ((next = map->findLane(id)))
          break;
      }
      if (!next)
        break;
      appendLane(path, *next, 0.0);
      l = next;
    }
  };
  Polyline base;
  appendLane(base, *lane, pr.s);
  if (lane->is_intersection)
  {
    Route r;
    r.maneuver =
        lane->turn_direction == "LEFT" ? "turn_left" : (lane->turn_direction == "RIGHT" ? "turn_right" : "keep_lane");
    r.path = base;
    extend(r.path, lane);
    out.push_back(r);
    return out;
  }
  // Before a junction: one route per connector turn, keep lane first; a lane that continues
  // without a junction gives keep lane only.
  std::vector<const data::MapLane*> connectors;
  const data::MapLane* plain = nullptr;
  for (const auto& id : lane->successors)
  {
    const data::MapLane* next = map->findLane(id);
    if (!next)
      continue;
    if (next->is_intersection)
      connectors.push_back(next);
    else if (!plain)
      plain = next;
  }
  for (const char* want : {"NO_TURN", "LEFT", "RIGHT"})
  {
    for (const data::MapLane* c : connectors)
    {
      const std::string turn = c->turn_direction.empty() ? "NO_TURN" : c->turn_direction;
      if (turn != want)
        continue;
      Route r;
      r.maneuver = turn == "LEFT" ? "turn_left" : (turn == "RIGHT" ? "turn_right" : "keep_lane");
      r.path = base;
      appendLane(r.path, *c, 0.0);
      extend(r.path, c);
      out.push_back(r);
      break;
    }
  }
  if (out.empty())
  {
    Route r;
    r.maneuver = "keep_lane";
    r.path = base;
    extend(r.path, plain ? lane : nullptr);
    out.push_back(r);
  }
  return out;
}

// Arc length travelled at time t under a profile.
double travelled(const std::string& profile, double v0, double t, double stop_decel)
{
  auto ramp = [](double v0_, double a, double vmax, double t_)
  {
    // Constant acceleration a until vmax (a > 0) or 0 (a < 0), then constant speed.
    const double target = a > 0 ? vmax : 0.0;
    const double t_end = (target - v0_) / a;
    if (t_ <= t_end)
      return v0_ * t_ + 0.5 * a * t_ * t_;
    return v0_ * t_end + 0.5 * a * t_end * t_end + target * (t_ - t_end);
  };
  if (profile == "keep_speed")
    return v0 * t;
  if (profile == "accelerate")
    return ramp(v0, 1.5, std::max(12.0, v0 + 2.0), t);
  if (profile == "go")
    return ramp(0.0, 1.5, 10.0, t);
  if (profile == "slow_down")
    return v0 > 0.0 ? ramp(v0, -2.0, 0.0, t) : 0.0;
  // stop
  return v0 > 0.0 ? ramp(v0, -stop_decel, 0.0, t) : 0.0;
}

std::string maneuverVerb(const std::string& m)
{
  if (m == "turn_left")
    return "turns left";
  if (m == "turn_right")
    return "turns right";
  if (m == "keep_heading")
    return "keeps its heading";
  return "keeps its lane";
}

std::string commandManeuver(data::DrivingCommand c)
{
  return c == data::DrivingCommand::kLeft ? "turn_left"
                                          : (c == data::DrivingCommand::kRight ? "turn_right" : "keep_lane");
}

// ---------------------------------------------------------------- safety
struct Verdict
{
  int step = -1;   // first colliding step (0..9), -1 none
  int agent = -1;  // index into that step's agents
  int close_step = -1;
  int close_agent = -1;
  int valid_steps = 0;  // steps with valid agent labels
};

Verdict assess(const std::vector<Eigen::Vector2d>& xy, const Sample& s, const QaOptions& o)
{
  Verdict v;
  const auto hits = trajectoryCollisions(xy, {}, s.future_agents, o.protocol, o.collision);
  CollisionConfig wide = o.collision;
  wide.ego_length += 2.0 * o.close_margin;
  wide.ego_width += 2.0 * o.close_margin;
  const auto near = trajectoryCollisions(xy, {}, s.future_agents, CollisionProtocol::kOriented, wide);
  for (int k = 0; k < kFutureSteps; ++k)
  {
    if (hits[k] == -2)
      continue;
    ++v.valid_steps;
    if (hits[k] >= 0 && v.step < 0)
    {
      v.step = k;
      v.agent = hits[k];
    }
    if (near[k] >= 0 && v.close_step < 0)
    {
      v.close_step = k;
      v.close_agent = near[k];
    }
  }
  return v;
}

// What the ego sees of a future agent NOW (the moment the question is asked): a collision
// partner that only the roadside labels at present is the case cooperation is for.
std::string visibilityNote(const Sample& s, const GtAgent& future_agent)
{
  for (const GtAgent& a : s.agents)
  {
    if (a.track_id == future_agent.track_id && !a.track_id.empty())
      return a.seen_by == kSeenByInfrastructure ? " (hidden from the ego now, seen by the roadside)" : "";
  }
  return " (not in view of either side now)";
}

std::string timeText(int step)
{
  return num((step + 1) * kStepSeconds, 1) + " s";
}

}  // namespace

const std::vector<std::string>& qaTypes()
{
  static const std::vector<std::string> t = {"scene_description", "traffic_rules", "presence",
                                             "counting",          "ego_grounding", "in_view_masking",
                                             "counterfactual",    "recommendation"};
  return t;
}

std::string qaRecordToJson(const QaRecord& r)
{
  Json j = {{"id", r.id},
            {"sequence_id", r.sequence_id},
            {"vehicle_frame", r.vehicle_frame},
            {"infrastructure_frame", r.infrastructure_frame},
            {"scenario", r.scenario},
            {"sample_index", r.sample_index},
            {"type", r.type},
            {"question", r.question},
            {"answer", r.answer},
            {"facts", r.facts}};
  return j.dump();
}

std::vector<Candidate> candidateTrajectories(const Sample& s, const data::HdMap* map, int max_candidates)
{
  const EgoPlace e = egoPlace(s);
  const std::vector<Route> rs = routes(map, e);
  const double v0 = std::max(0.0, s.ego.speed);
  const bool moving = v0 >= 0.5;
  const std::string commanded = commandManeuver(s.future.command);
  std::vector<Candidate> out;
  auto make = [&](const Route& r, const std::string& profile)
  {
    Candidate c;
    c.maneuver = r.maneuver;
    c.profile = profile;
    // The stop line the route crosses first (the ego's origin stops 3 m before it).
    std::optional<double> line;
    if (map)
    {
      for (const auto& sl : map->stop_lines)
      {
        for (std::size_t i = 0; i + 1 < sl.points.size(); ++i)
        {
          const auto x = crossing(r.path, sl.points[i], sl.points[i + 1]);
          if (x && *x > 0.5 && (!line || *x < *line))
            line = *x;
        }
      }
    }
    double decel = 3.5;
    if (profile == "stop" && line && *line - 3.0 > 0.5)
    {
      const double need = v0 * v0 / (2.0 * (*line - 3.0));
      if (need <= 6.0)
      {
        decel = std::max(need, 0.5);
        c.stops_at_line = true;
      }
    }
    for (int k = 1; k <= kFutureSteps; ++k)
    {
      const double sk = travelled(profile, v0, k * kStepSeconds, decel);
      c.xy.push_back(toEgo(s, pointAt(r.path, sk)));
    }
    const double s_end = travelled(profile, v0, kFutureSteps * kStepSeconds, decel);
    c.crosses_stop_line = line && s_end > *line;
    const std::string verb = maneuverVerb(r.maneuver);
    if (profile == "keep_speed")
      c.description = moving ? verb + " at its current " + num(v0, 1) + " m/s" : "stays where it is";
    else if (profile == "accelerate")
      c.description = verb + " and speeds up from " + num(v0, 1) + " m/s";
    else if (profile == "go")
      c.description = "starts moving and " + verb;
    else if (profile == "slow_down")
      c.description = verb + " and slows down gently";
    else
      c.description = c.stops_at_line ? "brakes to a stop before the stop line" : "brakes to a stop";
    out.push_back(c);
  };
  for (const Route& r : rs)
  {
    if (moving)
    {
      make(r, "keep_speed");
      make(r, "accelerate");
    }
    else
    {
      make(r, "go");
    }
  }
  // The commanded route (or the first) with the gentle and the full stop.
  const Route* cmd = &rs.front();
  for (const Route& r : rs)
    if (r.maneuver == commanded)
      cmd = &r;
  if (moving)
  {
    make(*cmd, "slow_down");
    make(*cmd, "stop");
  }
  else
  {
    make(*cmd, "keep_speed");  // stays where it is
  }
  if (max_candidates > 0 && static_cast<int>(out.size()) > max_candidates)
    out.resize(max_candidates);
  return out;
}

namespace
{
// ---------------------------------------------------------------- the question types
// Each type appends its records to one sample's list; they read the scene around the ego that
// the driver gathers once (QaScene).

// What every question type reads of one sample, gathered once.
struct QaScene
{
  QaScene(const Sample& sample, const data::HdMap* hd_map, const std::string& control_kind, const QaOptions& options)
      : s(sample),
        map(hd_map),
        control(control_kind),
        o(options),
        base(sample.sequence_id + "_" + sample.vehicle_frame),
        ego(egoPlace(sample)),
        topo(hd_map ? topology(*hd_map, ego) : Topology()),
        radius(num(options.scene_radius, 0))
  {
    for (const auto& a : s.agents)
      if (a.box.center.head<2>().norm() <= o.scene_radius)
        near.push_back(&a);
    std::stable_sort(near.begin(), near.end(),
                     [](const GtAgent* a, const GtAgent* b)
                     { return a->box.center.head<2>().norm() < b->box.center.head<2>().norm(); });
    for (const GtAgent* a : near)
      by_class[a->type].push_back(a);
  }

  std::string idOf(const std::string& type, int n) const
  {
    return base + "_" + type + "_" + std::to_string(n);
  }

  const Sample& s;
  const data::HdMap* map;
  const std::string& control;
  const QaOptions& o;
  std::string base;  // record id prefix: SEQUENCE_FRAME
  EgoPlace ego;
  Topology topo;
  std::string radius;  // the scene radius as the answers say it
  // Agents within the scene radius, nearest first, and the same by class.
  std::vector<const GtAgent*> near;
  std::map<data::ObjectClass, std::vector<const GtAgent*>> by_class;
};

void addRecord(std::vector<QaRecord>& out, const QaScene& sc, const std::string& type, int n, const std::string& q,
               const std::string& a, Json facts)
{
  QaRecord r;
  r.id = sc.idOf(type, n);
  r.sequence_id = sc.s.sequence_id;
  r.vehicle_frame = sc.s.vehicle_frame;
  r.infrastructure_frame = sc.s.infrastructure_frame;
  r.scenario = sc.s.scenario;
  r.type = type;
  r.question = q;
  r.answer = a;
  r.facts = std::move(facts);
  out.push_back(std::move(r));
}

// Layout, control and the agents within the radius per class.
void sceneDescriptionQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  const Topology& topo = sc.topo;
  std::string agents_text;
  Json classes = Json::object();
  int shown = 0;
  for (const auto& [cls, list] : sc.by_class)
  {
    classes[data::objectClassName(cls)] = list.size();
    std::string part = counted(static_cast<int>(list.size()), cls) + " (nearest " +
                       where(list[0]->box.center.head<2>()) + ", " + motion(*list[0]) + ")";
    agents_text += (shown++ ? "; " : "") + part;
  }
  if (agents_text.empty())
    agents_text = "no labelled agents";
  std::string a = capitalise(topologyText(topo)) + "; " + controlText(sc.control, topo) + ". ";
  if (topo.has_junction)
  {
    const Eigen::Vector2d jc = toEgo(sc.s, topo.junction_centre);
    a += "The junction centre is " + where(jc) + " of the ego. ";
  }
  a += "Within " + sc.radius + " m: " + agents_text + ".";
  const std::string q = pick(
      {"Describe the scene around the ego vehicle.", "What does the intersection look like, and who is around the ego?",
       "Give an overview of the traffic scene: layout, control and agents.",
       "Summarise the road layout and the road users near the ego."},
      sc.idOf("scene_description", 0));
  addRecord(out, sc, "scene_description", 0, q, a,
            {{"approaches", topo.approaches},
             {"lanes_per_approach", topo.lanes_per_approach},
             {"crosswalks", topo.crosswalks},
             {"stop_lines", topo.stop_lines},
             {"control", sc.control},
             {"radius", sc.o.scene_radius},
             {"agents_by_class", classes}});
}

// The rules of the junction's control, crosswalks and the commanded maneuver.
void trafficRulesQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  std::string rules;
  if (sc.control == "signal")
    rules = "Obey the traffic signal at the stop line";
  else if (sc.control == "all_way_stop")
    rules = "Come to a full stop at the stop line and go in order of arrival";
  else
    rules = sc.topo.traffic_control ? "Follow the junction's traffic control" : "Approach the junction with care";
  if (sc.topo.crosswalks > 0)
    rules += "; yield to pedestrians on the crosswalks";
  const std::string cmd = commandManeuver(sc.s.future.command);
  if (cmd == "turn_left")
    rules += "; on the left turn, yield to oncoming traffic going straight";
  else if (cmd == "turn_right")
    rules += "; on the right turn, watch for cyclists and pedestrians on the kerb side";
  else
    rules += "; keep the lane through the junction";
  rules += ".";
  const std::string q =
      pick({"Which traffic rules apply to the ego here?", "What rules must the ego follow at this junction?",
            "Which right-of-way rules matter for the ego's next move?"},
           sc.idOf("traffic_rules", 0));
  addRecord(out, sc, "traffic_rules", 0, q, rules,
            {{"control", sc.control},
             {"command", data::drivingCommandName(sc.s.future.command)},
             {"crosswalks", sc.topo.crosswalks}});
}

// Every class present (up to 3) and two absent ones.
void presenceQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  int n = 0;
  std::vector<data::ObjectClass> present, absent;
  for (data::ObjectClass c : allClasses())
    (sc.by_class.count(c) ? present : absent).push_back(c);
  if (present.size() > 3)
    present.resize(3);
  std::vector<data::ObjectClass> ask = present;
  for (int i = 0; i < 2 && !absent.empty(); ++i)
  {
    const std::size_t j = fnv1a(sc.base + "absent" + std::to_string(i)) % absent.size();
    ask.push_back(absent[j]);
    absent.erase(absent.begin() + static_cast<long>(j));
  }
  for (data::ObjectClass c : ask)
  {
    const std::string id = sc.idOf("presence", n);
    const std::string q = fill(pick({"Is there a {c} within {r} m of the ego?", "Do you see any {c} within {r} m?",
                                     "Are there {cs} near the ego (within {r} m)?"},
                                    id),
                               {{"c", className(c)}, {"cs", className(c, true)}, {"r", sc.radius}});
    const auto it = sc.by_class.find(c);
    std::string a;
    int count = 0;
    if (it == sc.by_class.end())
    {
      a = "No, there is no " + className(c) + " within " + sc.radius + " m.";
    }
    else
    {
      count = static_cast<int>(it->second.size());
      a = "Yes, " + counted(count, c) + ": ";
      for (std::size_t i = 0; i < it->second.size() && i < 3; ++i)
        a += (i ? ", " : "") + where(it->second[i]->box.center.head<2>());
      a += it->second.size() > 3 ? " and more." : ".";
    }
    addRecord(
        out, sc, "presence", n++, q, a,
        {{"class", data::objectClassName(c)}, {"present", count > 0}, {"count", count}, {"radius", sc.o.scene_radius}});
  }
}

// Vehicles and vulnerable road users within 30 m, and the first two present classes within the radius.
void countingQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  int n = 0;
  const double r30 = std::min(30.0, sc.o.scene_radius);
  auto countIf = [&](double r, auto pred)
  {
    int c = 0;
    for (const GtAgent* a : sc.near)
      c += (a->box.center.head<2>().norm() <= r && pred(a->type)) ? 1 : 0;
    return c;
  };
  const int veh = countIf(r30, isVehicle);
  const int vru = countIf(r30, isVulnerable);
  const std::string r30s = num(r30, 0);
  addRecord(out, sc, "counting", n,
            fill(pick({"How many vehicles are within {r} m of the ego?",
                       "Count the cars, vans, trucks and buses within {r} m."},
                      sc.idOf("counting", n)),
                 {{"r", r30s}}),
            "There " + std::string(veh == 1 ? "is " : "are ") + std::to_string(veh) +
                (veh == 1 ? " vehicle" : " vehicles") + " within " + r30s + " m.",
            {{"group", "vehicles"}, {"count", veh}, {"radius", r30}});
  ++n;
  addRecord(out, sc, "counting", n,
            fill(pick({"How many pedestrians and riders are within {r} m?",
                       "Count the vulnerable road users within {r} m of the ego."},
                      sc.idOf("counting", n)),
                 {{"r", r30s}}),
            "There " + std::string(vru == 1 ? "is " : "are ") + std::to_string(vru) +
                (vru == 1 ? " vulnerable road user" : " vulnerable road users") + " within " + r30s + " m.",
            {{"group", "vulnerable"}, {"count", vru}, {"radius", r30}});
  ++n;
  int per_class = 0;
  for (const auto& [cls, list] : sc.by_class)
  {
    if (per_class++ >= 2)
      break;
    const std::string id = sc.idOf("counting", n);
    addRecord(out, sc, "counting", n,
              fill(pick({"How many {cs} are within {r} m?", "Count the {cs} around the ego (within {r} m)."}, id),
                   {{"cs", className(cls, true)}, {"r", sc.radius}}),
              "There " + std::string(list.size() == 1 ? "is " : "are ") + counted(static_cast<int>(list.size()), cls) +
                  " within " + sc.radius + " m.",
              {{"group", data::objectClassName(cls)}, {"count", list.size()}, {"radius", sc.o.scene_radius}});
    ++n;
  }
}

// The ego's pose in the infrastructure frame and its lane (samples paired with a roadside sweep).
void egoGroundingQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  if (sc.s.infrastructure_frame_index < 0)
    return;
  const Eigen::Isometry3d v2i = sc.s.infrastructure_to_vehicle.inverse();
  const Eigen::Vector3d p = v2i.translation();
  const double yaw = std::atan2(v2i.linear()(1, 0), v2i.linear()(0, 0)) * 180.0 / M_PI;
  Projection pr;
  const data::MapLane* lane = sc.map ? egoLane(*sc.map, sc.ego, &pr) : nullptr;
  std::string lane_text = "it is on no mapped lane";
  Json lane_j = nullptr;
  if (lane)
  {
    int left = 0, right = 0;
    for (const data::MapLane* l = lane; l && !l->l_neighbor_id.empty() && left < 8; ++left)
      l = sc.map->findLane(l->l_neighbor_id);
    for (const data::MapLane* l = lane; l && !l->r_neighbor_id.empty() && right < 8; ++right)
      l = sc.map->findLane(l->r_neighbor_id);
    lane_text = "it drives in lane " + std::to_string(left + 1) + " of " + std::to_string(left + right + 1) +
                " counted from the left (map lane " + lane->id +
                (lane->is_intersection ? ", inside the junction" : "") + ")";
    lane_j = lane->id;
  }
  const std::string q =
      pick({"Where is the ego vehicle in the roadside sensor's frame, and which lane is it in?",
            "Locate the ego in the infrastructure coordinate system.",
            "Ground the ego: give its position and heading seen from the roadside unit, and its lane."},
           sc.idOf("ego_grounding", 0));
  const std::string a = "The ego is at (" + num(p.x(), 1) + ", " + num(p.y(), 1) +
                        ") m in the infrastructure LiDAR frame, heading " + num(yaw, 0) + " deg, " +
                        num(std::hypot(p.x(), p.y()), 0) + " m from the roadside sensor, moving at " +
                        num(sc.s.ego.speed, 1) + " m/s; " + lane_text + ".";
  addRecord(out, sc, "ego_grounding", 0, q, a,
            {{"x", std::round(p.x() * 10) / 10},
             {"y", std::round(p.y() * 10) / 10},
             {"yaw_deg", std::round(yaw)},
             {"speed", std::round(sc.s.ego.speed * 10) / 10},
             {"lane_id", lane_j}});
}

// The agents only the roadside sees, then yes/no visibility of up to two of them and the nearest visible one.
void inViewMaskingQa(const QaScene& sc, std::vector<QaRecord>& out)
{
  std::vector<const GtAgent*> hidden, visible;
  for (const GtAgent* a : sc.near)
    (a->seen_by == kSeenByInfrastructure ? hidden : visible).push_back(a);
  Json ids = Json::array();
  std::string list;
  for (std::size_t i = 0; i < hidden.size(); ++i)
  {
    ids.push_back(hidden[i]->track_id);
    if (i < 5)
      list += (i ? "; " : "") + std::string("a ") + className(hidden[i]->type) + " " +
              where(hidden[i]->box.center.head<2>()) + ", " + motion(*hidden[i]);
  }
  const std::string q = fill(pick({"Which agents within {r} m can the ego not see with its own sensors?",
                                   "What is hidden from the ego's view (within {r} m) that the roadside sees?",
                                   "List the road users the ego's LiDAR misses within {r} m."},
                                  sc.idOf("in_view_masking", 0)),
                             {{"r", sc.radius}});
  const std::string a = hidden.empty()
                            ? "None: the ego's own LiDAR sees every labelled agent within " + sc.radius + " m."
                            : std::to_string(hidden.size()) + (hidden.size() == 1 ? " agent is" : " agents are") +
                                  " hidden from the ego and seen only by the roadside: " + list +
                                  (hidden.size() > 5 ? "; and more." : ".");
  addRecord(out, sc, "in_view_masking", 0, q, a,
            {{"hidden", ids}, {"count", hidden.size()}, {"radius", sc.o.scene_radius}});
  std::vector<const GtAgent*> ask(hidden.begin(), hidden.begin() + std::min<std::size_t>(2, hidden.size()));
  if (!visible.empty())
    ask.push_back(visible.front());
  int n = 1;
  for (const GtAgent* g : ask)
  {
    const std::string id = sc.idOf("in_view_masking", n);
    const std::string qq =
        fill(pick({"Can the ego see the {c} {w}?", "Is the {c} {w} visible to the ego's own sensors?"}, id),
             {{"c", className(g->type)}, {"w", where(g->box.center.head<2>())}});
    const bool vis = g->seen_by & kSeenByVehicle;
    const std::string aa = vis ? std::string("Yes, the ego's LiDAR sees it") +
                                     (g->seen_by & kSeenByInfrastructure ? ", and so does the roadside." : ".")
                               : "No, it is hidden from the ego; only the roadside sees it.";
    addRecord(out, sc, "in_view_masking", n++, qq, aa, {{"track_id", g->track_id}, {"visible_to_ego", vis}});
  }
}

// One question per candidate trajectory with valid agent labels: safe or what it hits, and
// when. Returns every candidate's verdict (the recommendation's reason reads them).
std::vector<Verdict> counterfactualQa(const QaScene& sc, const std::vector<Candidate>& cands,
                                      std::vector<QaRecord>& out)
{
  const Sample& s = sc.s;
  const QaOptions& o = sc.o;
  std::vector<Verdict> verdicts;
  for (std::size_t i = 0; i < cands.size(); ++i)
  {
    const Candidate& c = cands[i];
    const Verdict v = assess(c.xy, s, o);
    verdicts.push_back(v);
    if (v.valid_steps == 0)
      continue;
    const std::string id = sc.idOf("counterfactual", static_cast<int>(i));
    const std::string q = fill(pick({"What if the ego {d}?", "Suppose the ego {d}. Is that safe over the next 5 s?",
                                     "Assess this option: the ego {d}."},
                                    id),
                               {{"d", c.description}});
    std::string a;
    Json hit = nullptr;
    Json hit_class = nullptr;
    if (v.step >= 0)
    {
      const GtAgent& g = s.future_agents[v.step].agents[v.agent];
      a = "Unsafe: it collides with the " + className(g.type) + visibilityNote(s, g) + " at " + timeText(v.step) +
          ", " + where(g.box.center.head<2>()) + " of the ego's current position.";
      hit = g.track_id;
      hit_class = data::objectClassName(g.type);
    }
    else
    {
      const int horizon = v.valid_steps;
      a = "Safe: it stays clear of every agent over the next " + num(horizon * kStepSeconds, 1) + " s";
      if (v.close_step >= 0)
      {
        const GtAgent& g = s.future_agents[v.close_step].agents[v.close_agent];
        a += ", though it passes within " + num(o.close_margin, 0) + " m of the " + className(g.type) +
             visibilityNote(s, g) + " at " + timeText(v.close_step);
      }
      a += ".";
    }
    const std::string commanded = commandManeuver(s.future.command);
    if (c.maneuver != commanded && c.maneuver != "keep_heading")
      a += " It also leaves the route the command asks for (" + data::drivingCommandName(s.future.command) + ").";
    if (sc.control == "all_way_stop" && c.crosses_stop_line && (c.profile == "keep_speed" || c.profile == "accelerate"))
      a += " It runs the all-way stop without stopping.";
    addRecord(out, sc, "counterfactual", static_cast<int>(i), q, a,
              {{"maneuver", c.maneuver},
               {"profile", c.profile},
               {"waypoints", waypointJson(c.xy)},
               {"collision_step", v.step},
               {"collision_track_id", hit},
               {"collision_class", hit_class},
               {"protocol", collisionProtocolName(o.protocol)}});
  }
  return verdicts;
}

// The speed profile of the expert's future in words.
std::string expertProfile(const Sample& s)
{
  const double v0 = std::max(0.0, s.ego.speed);
  const double v_end = (s.future.xy[9] - s.future.xy[8]).norm() / kStepSeconds;
  if (v0 < 0.5)
    return v_end >= 0.5 ? "start moving" : "stay stopped";
  if (v_end < 0.5)
    return "slow down to a stop";
  if (v_end < 0.8 * v0 - 0.5)
    return "slow down";
  if (v_end > 1.2 * v0 + 0.5)
    return "speed up";
  return "keep your speed";
}

// Why the recommendation: an unsafe faster option on the commanded route first, then on any
// route; else an agent near the ego that only the roadside sees; else a clear way.
std::string recommendationReason(const QaScene& sc, const std::vector<Candidate>& cands,
                                 const std::vector<Verdict>& verdicts, const std::string& cmd)
{
  const Sample& s = sc.s;
  std::string reason;
  for (int pass = 0; pass < 2 && reason.empty(); ++pass)
  {
    for (std::size_t i = 0; i < cands.size() && reason.empty(); ++i)
    {
      if (verdicts[i].step >= 0 && (pass == 1 || cands[i].maneuver == cmd) &&
          (cands[i].profile == "keep_speed" || cands[i].profile == "accelerate" || cands[i].profile == "go"))
      {
        const GtAgent& g = s.future_agents[verdicts[i].step].agents[verdicts[i].agent];
        reason = ", because if the ego " + cands[i].description + " it would hit the " + className(g.type) +
                 visibilityNote(s, g) + " at " + timeText(verdicts[i].step);
      }
    }
  }
  if (reason.empty())
  {
    for (const GtAgent* g : sc.near)
    {
      if (g->seen_by == kSeenByInfrastructure && g->box.center.head<2>().norm() < 30.0)
      {
        reason = ", watching the " + className(g->type) + " " + where(g->box.center.head<2>()) +
                 " that only the roadside sees";
        break;
      }
    }
  }
  if (reason.empty())
    reason = "; the way is clear";
  return reason;
}

// The expert's own future as advice and waypoints, when it is complete and collision-free.
void recommendationQa(const QaScene& sc, const std::vector<Candidate>& cands, const std::vector<Verdict>& verdicts,
                      std::vector<QaRecord>& out)
{
  const Sample& s = sc.s;
  if (s.future.numValid() != kFutureSteps)
    return;
  const auto own = trajectoryCollisions(s.future.xy, s.future.yaw, s.future_agents, sc.o.protocol, sc.o.collision);
  if (std::any_of(own.begin(), own.end(), [](int h) { return h >= 0; }))
    return;
  const std::string profile = expertProfile(s);
  const std::string cmd = commandManeuver(s.future.command);
  const std::string what = cmd == "turn_left" ? "Turn left" : (cmd == "turn_right" ? "Turn right" : "Go straight");
  const std::string advice = what + " and " + profile + recommendationReason(sc, cands, verdicts, cmd) + ".";
  const std::string q = pick({"What should the ego do next? Give advice and 10 waypoints.",
                              "Recommend a maneuver for the ego with its waypoints for the next 5 s.",
                              "As the roadside unit, advise the ego vehicle and suggest a trajectory."},
                             sc.idOf("recommendation", 0));
  addRecord(out, sc, "recommendation", 0, q, "advice: " + advice + "\nwaypoints: " + waypointText(s.future.xy),
            {{"waypoints", waypointJson(s.future.xy)},
             {"command", data::drivingCommandName(s.future.command)},
             {"profile", profile}});
}

}  // namespace

std::vector<QaRecord> generateSampleQa(const Sample& s, const data::HdMap* map, const std::string& control,
                                       const QaOptions& o)
{
  const QaScene sc(s, map, control, o);
  std::vector<QaRecord> out;
  sceneDescriptionQa(sc, out);
  trafficRulesQa(sc, out);
  presenceQa(sc, out);
  countingQa(sc, out);
  egoGroundingQa(sc, out);
  inViewMaskingQa(sc, out);
  const std::vector<Candidate> cands = candidateTrajectories(s, map, o.max_candidates);
  const std::vector<Verdict> verdicts = counterfactualQa(sc, cands, out);
  recommendationQa(sc, cands, verdicts, out);
  return out;
}

QaStats writeQaSet(const SampleSet& set, const std::string& out_path, const QaOptions& o,
                   const std::function<void(std::size_t, std::size_t)>& progress)
{
  if (o.stride < 1)
  {
    throw Error("", "stride", "must be at least 1");
  }
  std::ofstream out(out_path);
  if (!out)
  {
    throw Error(out_path, "", "cannot write");
  }
  QaStats st;
  std::map<std::string, data::HdMap> maps;
  const auto& seqs = set.header().sequences;
  for (std::size_t i = 0; i < seqs.size(); ++i)
  {
    const SequenceInfo& info = seqs[i];
    const data::HdMap* map = nullptr;
    auto it = maps.find(info.location);
    if (it == maps.end())
    {
      const std::string path = set.dir() + "/maps/" + info.location + ".json";
      if (std::ifstream(path).good())
        it = maps.emplace(info.location, set.loadMap(info.location)).first;
    }
    if (it != maps.end())
      map = &it->second;
    const std::vector<Sample> samples = set.readSequence(i);
    for (std::size_t k = 0; k < samples.size(); k += static_cast<std::size_t>(o.stride))
    {
      auto records = generateSampleQa(samples[k], map, info.control, o);
      ++st.samples;
      bool has_rec = false;
      for (auto& r : records)
      {
        r.sample_index = static_cast<long>(k);
        out << qaRecordToJson(r) << "\n";
        ++st.per_type[r.type];
        st.answer_chars[r.type] += static_cast<double>(r.answer.size());
        ++st.records;
        has_rec = has_rec || r.type == "recommendation";
      }
      st.no_recommendation += has_rec ? 0 : 1;
      if (!has_rec && samples[k].future.numValid() == kFutureSteps)
      {
        const auto own = trajectoryCollisions(samples[k].future.xy, samples[k].future.yaw, samples[k].future_agents,
                                              o.protocol, o.collision);
        st.expert_collides += std::any_of(own.begin(), own.end(), [](int h) { return h >= 0; }) ? 1 : 0;
      }
    }
    if (progress)
      progress(i + 1, seqs.size());
  }
  for (auto& [type, chars] : st.answer_chars)
    chars /= static_cast<double>(std::max<std::size_t>(1, st.per_type[type]));
  if (!out)
  {
    throw Error(out_path, "", "write failed");
  }
  return st;
}

}  // namespace dataset
}  // namespace dh_vlm
