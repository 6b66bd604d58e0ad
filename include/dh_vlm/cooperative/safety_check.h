// The planner's safety check and its fallback (issue 14, dh_vlm/Planner).
//
// A planned trajectory (N waypoints w_k at t_k = (k + 1) dt, vehicle_lidar at the plan's
// stamp, ego at the origin heading +x) passes when, in this order:
//   1. every coordinate is finite;
//   2. speed: every segment speed v_k = |w_k - w_{k-1}| / dt (w_{-1} = origin) is <= max_speed;
//   3. longitudinal acceleration: a_k = (v_k - v_{k-1}) / dt between segment midpoints, and
//      a_0 = (v_0 - ego_speed) / (dt / 2) from the measured speed at t = 0, lies in
//      [-max_deceleration, max_acceleration];
//   4. curvature: at each interior waypoint, |heading change| / mean length of its two
//      segments is <= max_curvature, checked only where both segments are faster than
//      curvature_min_speed (a standing plan has no meaningful heading);
//   5. collision: the ego rectangle (ego_length x ego_width grown by margin on every side,
//      centred on w_k, turned to the trajectory heading, dataset::trajectoryHeadings) does not
//      overlap any perceived box moved to t_k at its constant over-ground velocity.
// The first failure is reported (issue, step, obstacle, human-readable reason).
//
// Fallback: a straight braking trajectory along the current heading, from ego_speed at
// brake_deceleration to standstill (x(t) = v t - a t^2 / 2 until v = 0). It is checked too
// and its own outcome reported (it can still collide with something that drives into it).
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace dh_vlm
{
namespace cooperative
{
struct SafetyConfig
{
  double max_speed = 25.0;           // m/s
  double max_acceleration = 4.0;     // m/s^2
  double max_deceleration = 8.0;     // m/s^2 (a positive number)
  double max_curvature = 0.25;       // 1/m (turn radius 4 m)
  double curvature_min_speed = 1.0;  // m/s
  double ego_length = 4.084;         // m
  double ego_width = 1.85;           // m
  double margin = 0.3;               // m, added on every side of the ego rectangle
  double brake_deceleration = 4.0;   // m/s^2, of the fallback
  void validate() const;             // throws dh_vlm::Error("", "safety/<field>", ...)
};

// A perceived agent at the plan's stamp: BEV box and over-ground velocity (vehicle_lidar).
struct Obstacle
{
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  double length = 0.0;
  double width = 0.0;
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  // m/s over ground
  int id = -1;                                         // track id (reports)
};

enum class SafetyIssue
{
  None = 0,
  NonFinite = 1,
  Speed = 2,
  Acceleration = 3,
  Curvature = 4,
  Collision = 5,
};
const char* safetyIssueName(SafetyIssue issue);  // "none", "non_finite", "speed", ...

struct SafetyResult
{
  SafetyIssue issue = SafetyIssue::None;
  int step = -1;       // waypoint index of the failure
  int obstacle = -1;   // index into the obstacles (Collision)
  std::string reason;  // empty when ok
  bool ok() const
  {
    return issue == SafetyIssue::None;
  }
};

SafetyResult checkTrajectory(const std::vector<Eigen::Vector2d>& waypoints, double dt, double ego_speed,
                             const std::vector<Obstacle>& obstacles, const SafetyConfig& config);

// The fallback (see above): n waypoints at dt.
std::vector<Eigen::Vector2d> brakingTrajectory(double ego_speed, int n, double dt, double deceleration);

}  // namespace cooperative
}  // namespace dh_vlm
