// The planning layer between the trajectory head and the safety check (dh_vlm/Planner): it keeps
// the model's path and re-times the motion along it so that the ego keeps a time gap to the lead
// object on that path (a path-velocity decomposition, Kant & Zucker 1986), then decides which
// trajectory is driven: the model's plan, the speed-limited one, or the braking fallback.
//
// Path: the polyline origin -> w_0 -> ... -> w_{N-1} of the model's waypoints (vehicle_lidar at
// the plan's stamp, ego at the origin heading +x), sampled every path_step metres of arc length
// s. Blocking (the path-time graph): at each waypoint time t_k = (k + 1) dt, a path sample is
// blocked when the ego rectangle of the safety check (ego_length x ego_width plus margin on every
// side), centred there and turned to the path's heading, overlaps an obstacle moved to t_k at its
// constant over-ground velocity. Only obstacles whose centre lies ahead of the ego at the plan's
// stamp (x > 0) can be leads; an object that reaches the ego's own position (the sample it stands
// on is blocked) is no lead either: slowing down cannot avoid it, the safety check decides.
//
// Speed profile, step by step (v_k the speed of segment k, s_k = s_{k-1} + v_k dt, s_{-1} = 0,
// v_{-1} = the measured ego speed): v_k is the largest speed that satisfies all of
//   - never faster than the model: v_k <= |w_k - w_{k-1}| / dt;
//   - acceleration: v_0 <= ego_speed + max_acceleration dt / 2 (the safety check's first step),
//     v_k <= v_{k-1} + max_acceleration dt;
//   - time gap to the lead at t_k: s_k + time_gap v_k <= b_k - standstill_gap, where b_k is the
//     first blocked arc length ahead of s_{k-1} at t_k;
//   - able to stop for every later block: for each j >= k,
//     s_k + v_k^2 / (2 comfort_deceleration) <= b_j - standstill_gap + u_j^2 / (2 lead_deceleration),
//     u_j the blocking object's speed along the path (>= 0): it can brake too;
//   - v_k >= 0;
// then v_k is raised to v_{k-1} - max_deceleration dt (dt / 2 at k = 0) where the gap or the
// stop demand harder braking (the gap is kept as far as braking allows; whether the ego then
// still clears the lead is the safety check's collision test), but never above the model's own
// speed (a model that brakes harder than that keeps its profile and the check judges it). The
// limited waypoints are the path points at s_k.
//
// Decision (planTrajectory), with the safety check of safety_check.h:
//   1. the model's waypoints are checked (Trajectory.safety reports this check);
//   2. with the layer enabled and finite waypoints, the speed-limited trajectory is computed; when
//      it moves some waypoint by more than kLimitedTolerance it is the candidate, checked in turn;
//   3. driven: the speed-limited trajectory when it is the candidate and passes; else the model's
//      when it passes; else the braking fallback (brakingTrajectory, checked too).
#pragma once

#include "dh_vlm/cooperative/safety_check.h"

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace cooperative
{
struct SpeedLimitConfig
{
  bool enabled = true;
  double time_gap = 1.0;              // s, kept to the lead at the ego's own speed
  double standstill_gap = 2.0;        // m between the footprints (with margin) when stopped behind the lead
  double max_acceleration = 2.0;      // m/s^2, <= the safety check's
  double max_deceleration = 7.5;      // m/s^2, the hardest braking the layer plans (< the safety check's)
  double comfort_deceleration = 3.0;  // m/s^2, to stop for a later block
  double lead_deceleration = 6.0;     // m/s^2, the lead's own braking assumed
  double path_step = 0.25;            // m, path sampling
  void validate() const;              // throws dh_vlm::Error("", "speed_limit/<field>", ...)
};

// Waypoints moved by less than this (m) count as unchanged by the layer.
constexpr double kLimitedTolerance = 0.01;

struct SpeedLimitResult
{
  std::vector<Eigen::Vector2d> waypoints;  // the re-timed waypoints (the model's when nothing limits)
  bool limited = false;                    // some waypoint moved by more than kLimitedTolerance
  int lead = -1;                           // index into the obstacles of the first binding block (-1: none)
  int lead_step = -1;                      // the step where a block first bound the speed
  double lead_distance = -1.0;             // arc length from the ego to that block at the plan's stamp (m; -1 none)
};

// See above. `waypoints` finite (else the result is the input, not limited); dt > 0.
SpeedLimitResult limitSpeedAlongPath(const std::vector<Eigen::Vector2d>& waypoints, double dt, double ego_speed,
                                     const std::vector<Obstacle>& obstacles, const SafetyConfig& safety,
                                     const SpeedLimitConfig& config);

enum class PlanKind
{
  Model = 0,            // the model's waypoints are driven
  SpeedLimited = 1,     // the model's path, re-timed by the layer
  BrakingFallback = 2,  // neither passed the safety check
};
const char* planKindName(PlanKind kind);  // "model", "speed_limited", "braking_fallback"

struct PlanDecision
{
  PlanKind kind = PlanKind::Model;
  std::vector<Eigen::Vector2d> driven;
  SafetyResult model_check;    // of the model's waypoints
  SafetyResult limited_check;  // of the speed-limited ones (issue None when not computed)
  bool limited_computed = false;
  bool fallback_safe = true;  // the braking fallback passes its own check (true when not needed)
  SpeedLimitResult limit;     // the layer's output (empty when disabled or not finite)
};

PlanDecision planTrajectory(const std::vector<Eigen::Vector2d>& waypoints, double dt, double ego_speed,
                            const std::vector<Obstacle>& obstacles, const SafetyConfig& safety,
                            const SpeedLimitConfig& config);

}  // namespace cooperative
}  // namespace dh_vlm
