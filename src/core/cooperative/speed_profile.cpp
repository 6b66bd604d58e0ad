// The speed-limiting planning layer and the planner's decision between the model's plan, the
// speed-limited one and the braking fallback (see include/dh_vlm/cooperative/speed_profile.h).
#include "dh_vlm/cooperative/speed_profile.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/geometry.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace cooperative
{
namespace
{
// Footprints that only touch (to rounding) do not block: the safety check's rule.
constexpr double kTouchTolerance = 1e-6;

// Arc-length samples of a polyline: position and heading of the segment each lies on.
struct PathSample
{
  Eigen::Vector2d p;
  double heading;
};

// The polyline origin -> points, sampled every `step` from s = 0 to its length plus `extension`
// (straight on along the last heading). Zero-length segments take the previous heading (+x first).
std::vector<PathSample> samplePath(const std::vector<Eigen::Vector2d>& points, double step, double extension)
{
  std::vector<Eigen::Vector2d> vertices{Eigen::Vector2d::Zero()};
  vertices.insert(vertices.end(), points.begin(), points.end());
  std::vector<double> cumulative{0.0};
  std::vector<double> headings;
  double heading = 0.0;
  for (std::size_t i = 1; i < vertices.size(); ++i)
  {
    const Eigen::Vector2d d = vertices[i] - vertices[i - 1];
    if (d.norm() > 1e-9)
    {
      heading = std::atan2(d.y(), d.x());
    }
    headings.push_back(heading);
    cumulative.push_back(cumulative.back() + d.norm());
  }
  const double length = cumulative.back();
  const double total = length + std::max(0.0, extension);
  const int n = static_cast<int>(std::floor(total / step)) + 1;
  std::vector<PathSample> out;
  out.reserve(n);
  std::size_t seg = 0;
  for (int i = 0; i < n; ++i)
  {
    const double s = i * step;
    if (s >= length || headings.empty())
    {
      const Eigen::Vector2d end = vertices.back();
      const Eigen::Vector2d dir(std::cos(heading), std::sin(heading));
      out.push_back({end + (s - length) * dir, heading});
      continue;
    }
    while (seg + 1 < headings.size() && cumulative[seg + 1] <= s)
    {
      ++seg;
    }
    const double seg_len = cumulative[seg + 1] - cumulative[seg];
    const double f = seg_len > 1e-9 ? (s - cumulative[seg]) / seg_len : 0.0;
    out.push_back({vertices[seg] + f * (vertices[seg + 1] - vertices[seg]), headings[seg]});
  }
  return out;
}

// The point at arc length s of the polyline origin -> points (s clamped to [0, length]).
Eigen::Vector2d pointAt(const std::vector<Eigen::Vector2d>& points, double s)
{
  Eigen::Vector2d prev = Eigen::Vector2d::Zero();
  double acc = 0.0;
  for (const Eigen::Vector2d& p : points)
  {
    const double len = (p - prev).norm();
    if (acc + len >= s && len > 1e-12)
    {
      return prev + std::max(0.0, s - acc) / len * (p - prev);
    }
    acc += len;
    prev = p;
  }
  return prev;
}

// Largest v >= 0 with v dt + v^2 / (2 a) <= room.
double stoppingSpeed(double room, double dt, double a)
{
  if (!(room > 0.0))
  {
    return 0.0;
  }
  return a * (-dt + std::sqrt(dt * dt + 2.0 * room / a));
}

// The first blocked sample at or after `from` (skipping a blocked run that `from` stands in):
// its index, or -1.
int firstBlockAhead(const std::vector<int>& blocked, int from)
{
  const int n = static_cast<int>(blocked.size());
  int i = std::max(0, from);
  while (i < n && blocked[i] >= 0)
  {
    ++i;
  }
  while (i < n && blocked[i] < 0)
  {
    ++i;
  }
  return i < n ? i : -1;
}
}  // namespace

void SpeedLimitConfig::validate() const
{
  const auto positive = [](double v, const char* name)
  {
    if (!(v > 0.0) || !std::isfinite(v))
    {
      throw Error("", std::string("speed_limit/") + name, "must be a finite number > 0");
    }
  };
  const auto non_negative = [](double v, const char* name)
  {
    if (!(v >= 0.0) || !std::isfinite(v))
    {
      throw Error("", std::string("speed_limit/") + name, "must be a finite number >= 0");
    }
  };
  non_negative(time_gap, "time_gap");
  non_negative(standstill_gap, "standstill_gap");
  positive(max_acceleration, "max_acceleration");
  positive(max_deceleration, "max_deceleration");
  positive(comfort_deceleration, "comfort_deceleration");
  positive(lead_deceleration, "lead_deceleration");
  positive(path_step, "path_step");
}

SpeedLimitResult limitSpeedAlongPath(const std::vector<Eigen::Vector2d>& w, double dt, double ego_speed,
                                     const std::vector<Obstacle>& obstacles, const SafetyConfig& safety,
                                     const SpeedLimitConfig& c)
{
  SpeedLimitResult r;
  r.waypoints = w;
  const int n = static_cast<int>(w.size());
  if (n == 0 || !(dt > 0.0))
  {
    return r;
  }
  for (const Eigen::Vector2d& p : w)
  {
    if (!p.allFinite())
    {
      return r;
    }
  }
  std::vector<double> v_model(n);
  for (int k = 0; k < n; ++k)
  {
    v_model[k] = (w[k] - (k == 0 ? Eigen::Vector2d::Zero() : w[k - 1])).norm() / dt;
  }
  // Beyond the plan's end the ego still needs room to keep its gap and to stop.
  const double v_end = v_model.back();
  const double extension = c.standstill_gap + c.time_gap * v_end + v_end * v_end / (2.0 * c.comfort_deceleration);
  const std::vector<PathSample> path = samplePath(w, c.path_step, extension);
  const int m = static_cast<int>(path.size());

  // The path-time graph: blocked[k][i] = the obstacle whose box at t_k overlaps the ego's
  // rectangle at sample i, or -1.
  const double ego_len = safety.ego_length + 2 * safety.margin;
  const double ego_wid = safety.ego_width + 2 * safety.margin;
  const double ego_radius = 0.5 * std::hypot(ego_len, ego_wid);
  std::vector<int> leads;
  for (std::size_t o = 0; o < obstacles.size(); ++o)
  {
    if (obstacles[o].center.x() > 0.0 && obstacles[o].center.allFinite() && obstacles[o].velocity.allFinite())
    {
      leads.push_back(static_cast<int>(o));
    }
  }
  std::vector<std::vector<int>> blocked(n, std::vector<int>(m, -1));
  for (int k = 0; k < n; ++k)
  {
    const double t = (k + 1) * dt;
    for (int o : leads)
    {
      const Obstacle& ob = obstacles[o];
      dataset::OrientedRect box;
      box.center = ob.center + ob.velocity * t;
      box.yaw = ob.yaw;
      box.length = ob.length;
      box.width = ob.width;
      const double reach = ego_radius + 0.5 * std::hypot(ob.length, ob.width);
      for (int i = 0; i < m; ++i)
      {
        if (blocked[k][i] >= 0 || (path[i].p - box.center).norm() > reach)
        {
          continue;
        }
        dataset::OrientedRect ego;
        ego.center = path[i].p;
        ego.yaw = path[i].heading;
        ego.length = ego_len;
        ego.width = ego_wid;
        if (dataset::overlaps(ego, box, kTouchTolerance))
        {
          blocked[k][i] = o;
        }
      }
    }
  }

  std::vector<double> s(n);
  double s_prev = 0.0;
  double v_prev = std::isfinite(ego_speed) ? std::max(0.0, ego_speed) : 0.0;
  for (int k = 0; k < n; ++k)
  {
    double v = std::min(v_model[k], v_prev + c.max_acceleration * (k == 0 ? 0.5 * dt : dt));
    const int from = static_cast<int>(std::floor(s_prev / c.path_step + 1e-9));
    int binding = -1;
    double binding_room = 0.0;
    for (int j = k; j < n; ++j)
    {
      const int i = firstBlockAhead(blocked[j], from);
      if (i < 0)
      {
        continue;
      }
      // The true first contact lies up to one sample before the first blocked one.
      const double b = std::max(0.0, (i - 1) * c.path_step);
      const Obstacle& ob = obstacles[blocked[j][i]];
      const Eigen::Vector2d tangent(std::cos(path[i].heading), std::sin(path[i].heading));
      const double u = std::max(0.0, ob.velocity.dot(tangent));
      double bound = stoppingSpeed(b - c.standstill_gap + u * u / (2.0 * c.lead_deceleration) - s_prev, dt,
                                   c.comfort_deceleration);
      if (j == k)
      {
        bound = std::min(bound, std::max(0.0, (b - c.standstill_gap - s_prev) / (dt + c.time_gap)));
      }
      if (bound < v)
      {
        v = bound;
        binding = blocked[j][i];
        binding_room = b - s_prev;
      }
    }
    // The gap is kept as far as braking at max_deceleration allows (the collision check decides
    // on the rest); a model braking harder than that keeps its own speed.
    const double floor = std::max(0.0, v_prev - c.max_deceleration * (k == 0 ? 0.5 * dt : dt));
    v = std::min(v_model[k], std::max(v, floor));
    if (binding >= 0 && r.lead < 0 && v < v_model[k] - 1e-9)
    {
      r.lead = binding;
      r.lead_step = k;
      r.lead_distance = binding_room;
    }
    s_prev += v * dt;
    s[k] = s_prev;
    v_prev = v;
  }
  double moved = 0.0;
  for (int k = 0; k < n; ++k)
  {
    r.waypoints[k] = pointAt(w, s[k]);
    moved = std::max(moved, (r.waypoints[k] - w[k]).norm());
  }
  r.limited = moved > kLimitedTolerance;
  if (!r.limited)
  {
    r.waypoints = w;
    r.lead = -1;
    r.lead_step = -1;
    r.lead_distance = -1.0;
  }
  return r;
}

const char* planKindName(PlanKind kind)
{
  switch (kind)
  {
    case PlanKind::Model:
      return "model";
    case PlanKind::SpeedLimited:
      return "speed_limited";
    case PlanKind::BrakingFallback:
      return "braking_fallback";
  }
  return "unknown";
}

PlanDecision planTrajectory(const std::vector<Eigen::Vector2d>& w, double dt, double ego_speed,
                            const std::vector<Obstacle>& obstacles, const SafetyConfig& safety,
                            const SpeedLimitConfig& config)
{
  PlanDecision d;
  d.model_check = checkTrajectory(w, dt, ego_speed, obstacles, safety);
  if (config.enabled && d.model_check.issue != SafetyIssue::NonFinite)
  {
    d.limit = limitSpeedAlongPath(w, dt, ego_speed, obstacles, safety, config);
    if (d.limit.limited)
    {
      d.limited_computed = true;
      d.limited_check = checkTrajectory(d.limit.waypoints, dt, ego_speed, obstacles, safety);
      if (d.limited_check.ok())
      {
        d.kind = PlanKind::SpeedLimited;
        d.driven = d.limit.waypoints;
        return d;
      }
    }
  }
  if (d.model_check.ok())
  {
    d.kind = PlanKind::Model;
    d.driven = w;
    return d;
  }
  d.kind = PlanKind::BrakingFallback;
  d.driven = brakingTrajectory(ego_speed, static_cast<int>(w.size()), dt, safety.brake_deceleration);
  d.fallback_safe = checkTrajectory(d.driven, dt, ego_speed, obstacles, safety).ok();
  return d;
}

}  // namespace cooperative
}  // namespace dh_vlm
