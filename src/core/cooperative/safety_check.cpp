// Kinematic and collision check of a planned trajectory, and the braking fallback
// (see include/dh_vlm/cooperative/safety_check.h).
#include "dh_vlm/cooperative/safety_check.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/geometry.h"
#include "dh_vlm/dataset/planning_metrics.h"

#include <cmath>
#include <cstdio>

namespace dh_vlm
{
namespace cooperative
{
namespace
{
double wrapAngle(double a)
{
  return std::atan2(std::sin(a), std::cos(a));
}

std::string format(const char* fmt, double a, double b, int step)
{
  char buf[200];
  std::snprintf(buf, sizeof(buf), fmt, step, a, b);
  return buf;
}
}  // namespace

void SafetyConfig::validate() const
{
  const auto positive = [](double v, const char* name)
  {
    if (!(v > 0.0) || !std::isfinite(v))
    {
      throw Error("", std::string("safety/") + name, "must be a finite number > 0");
    }
  };
  positive(max_speed, "max_speed");
  positive(max_acceleration, "max_acceleration");
  positive(max_deceleration, "max_deceleration");
  positive(max_curvature, "max_curvature");
  positive(ego_length, "ego_length");
  positive(ego_width, "ego_width");
  positive(brake_deceleration, "brake_deceleration");
  if (!(curvature_min_speed >= 0.0) || !(margin >= 0.0))
  {
    throw Error("", curvature_min_speed >= 0.0 ? "safety/margin" : "safety/curvature_min_speed", "must be >= 0");
  }
}

const char* safetyIssueName(SafetyIssue issue)
{
  switch (issue)
  {
    case SafetyIssue::None:
      return "none";
    case SafetyIssue::NonFinite:
      return "non_finite";
    case SafetyIssue::Speed:
      return "speed";
    case SafetyIssue::Acceleration:
      return "acceleration";
    case SafetyIssue::Curvature:
      return "curvature";
    case SafetyIssue::Collision:
      return "collision";
  }
  return "unknown";
}

SafetyResult checkTrajectory(const std::vector<Eigen::Vector2d>& w, double dt, double ego_speed,
                             const std::vector<Obstacle>& obstacles, const SafetyConfig& c)
{
  SafetyResult r;
  const int n = static_cast<int>(w.size());
  for (int k = 0; k < n; ++k)
  {
    if (!w[k].allFinite())
    {
      r.issue = SafetyIssue::NonFinite;
      r.step = k;
      r.reason = "waypoint " + std::to_string(k) + " is not finite";
      return r;
    }
  }
  std::vector<double> v(n), heading(n);
  for (int k = 0; k < n; ++k)
  {
    const Eigen::Vector2d d = w[k] - (k == 0 ? Eigen::Vector2d::Zero() : w[k - 1]);
    v[k] = d.norm() / dt;
    heading[k] = std::atan2(d.y(), d.x());
    if (v[k] > c.max_speed)
    {
      r.issue = SafetyIssue::Speed;
      r.step = k;
      r.reason = format("segment %d: speed %.2f m/s > %.2f m/s", v[k], c.max_speed, k);
      return r;
    }
  }
  for (int k = 0; k < n; ++k)
  {
    const double a = k == 0 ? (v[0] - ego_speed) / (0.5 * dt) : (v[k] - v[k - 1]) / dt;
    if (a > c.max_acceleration || a < -c.max_deceleration)
    {
      r.issue = SafetyIssue::Acceleration;
      r.step = k;
      r.reason = format("segment %d: acceleration %.2f m/s2 outside the limit %.2f m/s2", a,
                        a > 0 ? c.max_acceleration : -c.max_deceleration, k);
      return r;
    }
  }
  for (int k = 0; k + 1 < n; ++k)
  {
    if (v[k] <= c.curvature_min_speed || v[k + 1] <= c.curvature_min_speed)
    {
      continue;
    }
    const double turn = std::abs(wrapAngle(heading[k + 1] - heading[k]));
    const double len = 0.5 * (v[k] + v[k + 1]) * dt;
    const double kappa = turn / len;
    if (kappa > c.max_curvature)
    {
      r.issue = SafetyIssue::Curvature;
      r.step = k;
      r.reason = format("waypoint %d: curvature %.3f 1/m > %.3f 1/m", kappa, c.max_curvature, k);
      return r;
    }
  }
  const std::vector<double> yaw = dataset::trajectoryHeadings(w);
  for (int k = 0; k < n; ++k)
  {
    const double t = (k + 1) * dt;
    dataset::OrientedRect ego;
    ego.center = w[k];
    ego.yaw = yaw[k];
    ego.length = c.ego_length + 2 * c.margin;
    ego.width = c.ego_width + 2 * c.margin;
    for (std::size_t i = 0; i < obstacles.size(); ++i)
    {
      const Obstacle& o = obstacles[i];
      dataset::OrientedRect box;
      box.center = o.center + o.velocity * t;
      box.yaw = o.yaw;
      box.length = o.length;
      box.width = o.width;
      if (dataset::overlaps(ego, box))
      {
        r.issue = SafetyIssue::Collision;
        r.step = k;
        r.obstacle = static_cast<int>(i);
        char buf[200];
        std::snprintf(buf, sizeof(buf), "waypoint %d (t = %.1f s): footprint overlaps agent #%d at (%.1f, %.1f) m", k,
                      t, o.id, box.center.x(), box.center.y());
        r.reason = buf;
        return r;
      }
    }
  }
  return r;
}

std::vector<Eigen::Vector2d> brakingTrajectory(double ego_speed, int n, double dt, double deceleration)
{
  const double v = std::max(0.0, std::isfinite(ego_speed) ? ego_speed : 0.0);
  const double t_stop = v / deceleration;
  std::vector<Eigen::Vector2d> out;
  out.reserve(n);
  for (int k = 0; k < n; ++k)
  {
    const double t = std::min((k + 1) * dt, t_stop);
    out.emplace_back(v * t - 0.5 * deceleration * t * t, 0.0);
  }
  return out;
}

}  // namespace cooperative
}  // namespace dh_vlm
