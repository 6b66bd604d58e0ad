// The planner's speed-limiting layer (cooperative/speed_profile.h) on hand-computed cases: the
// time gap to a standing lead (closed form of the recurrence), the stopping constraint, the
// acceleration ramp from the measured speed, leads behind, beside and off a curved path, and the
// decision between the model's plan, the speed-limited one and the braking fallback.
#include "dh_vlm/common/error.h"
#include "dh_vlm/cooperative/speed_profile.h"

#include <gtest/gtest.h>

#include <cmath>

namespace dh_vlm
{
namespace cooperative
{
namespace
{
constexpr double kDt = 0.5;

std::vector<Eigen::Vector2d> straight(double speed, int n = 10)
{
  std::vector<Eigen::Vector2d> w;
  for (int k = 1; k <= n; ++k)
  {
    w.emplace_back(speed * kDt * k, 0.0);
  }
  return w;
}

Obstacle car(double x, double y, double vx = 0.0, int id = 7)
{
  Obstacle o;
  o.center = {x, y};
  o.length = 4.0;
  o.width = 2.0;
  o.velocity = {vx, 0.0};
  o.id = id;
  return o;
}

// Square numbers: a 4 x 2 m ego, no margin.
SafetyConfig simpleSafety()
{
  SafetyConfig s;
  s.ego_length = 4.0;
  s.ego_width = 2.0;
  s.margin = 0.0;
  return s;
}
}  // namespace

TEST(SpeedProfile, NoObstacleLeavesTheModelPlan)
{
  const auto w = straight(10.0);
  const SpeedLimitResult r = limitSpeedAlongPath(w, kDt, 10.0, {}, simpleSafety(), SpeedLimitConfig{});
  EXPECT_FALSE(r.limited);
  EXPECT_EQ(r.lead, -1);
  ASSERT_EQ(r.waypoints.size(), w.size());
  for (std::size_t k = 0; k < w.size(); ++k)
  {
    EXPECT_EQ(r.waypoints[k], w[k]);
  }
}

TEST(SpeedProfile, KeepsTheTimeGapToAStandingLead)
{
  // Lead 4 m long centred at x = 30: its rear at 28, the ego's front at x + 2, so the footprints
  // first touch at s = 26 (a sample: the first blocked one is 26.25, contact one sample before).
  // Standstill gap 2 m: the bound is B = 24. Only the time gap binds (stopping at 1e6 m/s^2):
  // v_k <= (B - s_{k-1}) / (dt + T) with T = 1. Steps 0, 1 at the model's 10 m/s (24 / 1.5 = 16,
  // 19 / 1.5 = 12.7), then each step covers 1/3 of what is left: s_k = 24 - 14 (2/3)^(k-1), k >= 2.
  SpeedLimitConfig c;
  c.time_gap = 1.0;
  c.standstill_gap = 2.0;
  c.comfort_deceleration = 1e6;
  const SpeedLimitResult r = limitSpeedAlongPath(straight(10.0), kDt, 10.0, {car(30.0, 0.0)}, simpleSafety(), c);
  ASSERT_TRUE(r.limited);
  EXPECT_NEAR(r.waypoints[0].x(), 5.0, 1e-9);
  EXPECT_NEAR(r.waypoints[1].x(), 10.0, 1e-9);
  for (int k = 2; k < 10; ++k)
  {
    EXPECT_NEAR(r.waypoints[k].x(), 24.0 - 14.0 * std::pow(2.0 / 3.0, k - 1), 1e-6) << "step " << k;
    EXPECT_NEAR(r.waypoints[k].y(), 0.0, 1e-12);
  }
  EXPECT_EQ(r.lead, 0);
  EXPECT_EQ(r.lead_step, 2);
  EXPECT_NEAR(r.lead_distance, 26.0 - 10.0, 1e-9);
  // The model's plan drives into the lead (x = 26 at t = 2.6 s); the limited one passes the check.
  EXPECT_EQ(checkTrajectory(straight(10.0), kDt, 10.0, {car(30.0, 0.0)}, simpleSafety()).issue, SafetyIssue::Collision);
  EXPECT_TRUE(checkTrajectory(r.waypoints, kDt, 10.0, {car(30.0, 0.0)}, simpleSafety()).ok());
}

TEST(SpeedProfile, StopsInTimeAtTheComfortDeceleration)
{
  // Lead centred at x = 24: contact at s = 20, standstill gap 0, no time gap, a_c = 2 m/s^2.
  // Step 0: v0 dt + v0^2 / (2 a_c) <= 20 -> v0 = 2 (-0.5 + sqrt(0.25 + 20)) = 2 (4.5 - 0.5) = 8 m/s
  // (below the model's 10 and the ramp's 9 + 2 * 0.25).
  SpeedLimitConfig c;
  c.time_gap = 0.0;
  c.standstill_gap = 0.0;
  c.comfort_deceleration = 2.0;
  const SpeedLimitResult r = limitSpeedAlongPath(straight(10.0), kDt, 9.0, {car(24.0, 0.0)}, simpleSafety(), c);
  ASSERT_TRUE(r.limited);
  EXPECT_NEAR(r.waypoints[0].x(), 8.0 * kDt, 1e-9);
  EXPECT_EQ(r.lead_step, 0);
  // Never past the contact, monotone, each step able to stop in the room left:
  // v_k dt + v_k^2 / 4 <= 20 - s_{k-1}, and at rest within 1 m of it after 5 s.
  double prev = 0.0;
  for (int k = 0; k < 10; ++k)
  {
    const double x = r.waypoints[k].x();
    const double v = (x - prev) / kDt;
    EXPECT_GE(x, prev - 1e-12);
    EXPECT_LE(x, 20.0 + 1e-9);
    EXPECT_LE(v * kDt + v * v / 4.0, 20.0 - prev + 1e-9) << "step " << k;
    prev = x;
  }
  EXPECT_GT(r.waypoints[9].x(), 19.0);
  EXPECT_TRUE(checkTrajectory(r.waypoints, kDt, 9.0, {car(24.0, 0.0)}, simpleSafety()).ok());
}

TEST(SpeedProfile, RampsUpFromTheMeasuredSpeed)
{
  // Ego at rest, the model plans 6 m/s at once (a_0 = 24 m/s^2 fails the check). With 2 m/s^2:
  // v_0 = 0.5, v_k = v_{k-1} + 1 (0.5 + k m/s) up to the model's 6: s_k = 0.25 (k + 1)^2 for
  // k <= 5 (v_5 = 5.5), then v_6.. = 6: s_6 = 9 + 3 = 12, s_9 = 21.
  const auto w = straight(6.0);
  const SpeedLimitResult r = limitSpeedAlongPath(w, kDt, 0.0, {}, simpleSafety(), SpeedLimitConfig{});
  ASSERT_TRUE(r.limited);
  EXPECT_EQ(r.lead, -1);
  for (int k = 0; k <= 5; ++k)
  {
    EXPECT_NEAR(r.waypoints[k].x(), 0.25 * (k + 1) * (k + 1), 1e-9) << "step " << k;
  }
  EXPECT_NEAR(r.waypoints[6].x(), 12.0, 1e-9);
  EXPECT_NEAR(r.waypoints[9].x(), 21.0, 1e-9);
  EXPECT_EQ(checkTrajectory(w, kDt, 0.0, {}, simpleSafety()).issue, SafetyIssue::Acceleration);
  EXPECT_TRUE(checkTrajectory(r.waypoints, kDt, 0.0, {}, simpleSafety()).ok());
}

TEST(SpeedProfile, IgnoresObjectsBehindAndBesideThePath)
{
  SpeedLimitConfig c;
  // A faster car 10 m behind in the ego's lane, a standing one in the next lane (3.5 m: the
  // footprints' half widths sum to 2 m).
  const std::vector<Obstacle> obstacles = {car(-10.0, 0.0, 15.0), car(20.0, 3.5)};
  const SpeedLimitResult r = limitSpeedAlongPath(straight(10.0), kDt, 10.0, obstacles, simpleSafety(), c);
  EXPECT_FALSE(r.limited);
  // A car whose centre is ahead and which moves away faster than the ego never binds.
  const SpeedLimitResult away =
      limitSpeedAlongPath(straight(10.0), kDt, 10.0, {car(60.0, 0.0, 14.0)}, simpleSafety(), c);
  EXPECT_FALSE(away.limited);
}

TEST(SpeedProfile, FollowsTheModelsCurvedPath)
{
  // The model turns left on a circle of radius 50 m (centre (0, 50)) at 10 m/s: arc 5 k m.
  std::vector<Eigen::Vector2d> arc;
  for (int k = 1; k <= 10; ++k)
  {
    const double phi = 5.0 * k / 50.0;
    arc.emplace_back(50.0 * std::sin(phi), 50.0 - 50.0 * std::cos(phi));
  }
  SafetyConfig safety = simpleSafety();
  SpeedLimitConfig c;
  // Straight ahead at x = 35 the path is 14.3 m to the left: no lead.
  EXPECT_FALSE(limitSpeedAlongPath(arc, kDt, 10.0, {car(35.0, 0.0)}, safety, c).limited);
  // A car standing on the arc at 40 m of arc length, along it: the ego stops behind it on the arc.
  const double phi = 40.0 / 50.0;
  Obstacle on = car(50.0 * std::sin(phi), 50.0 - 50.0 * std::cos(phi));
  on.yaw = phi;
  const SpeedLimitResult r = limitSpeedAlongPath(arc, kDt, 10.0, {on}, safety, c);
  ASSERT_TRUE(r.limited);
  for (const Eigen::Vector2d& p : r.waypoints)
  {
    // On the model's polyline: within its sagitta (5^2 / (8 * 50) = 0.0625 m) inside the circle.
    const double radius = (p - Eigen::Vector2d(0.0, 50.0)).norm();
    EXPECT_LE(radius, 50.0 + 1e-9);
    EXPECT_GE(radius, 50.0 - 0.063);
  }
  // Stopped short of the car: its rear at 38 m of arc, the ego's front 2 m ahead of its centre,
  // 2 m standstill gap: the last waypoint's arc is at most 34 m (chord ~ arc at this radius).
  const double last_arc = 50.0 * std::atan2(r.waypoints[9].x(), 50.0 - r.waypoints[9].y());
  EXPECT_LE(last_arc, 34.0 + 0.3);
  EXPECT_GT(last_arc, 30.0);
  EXPECT_TRUE(checkTrajectory(r.waypoints, kDt, 10.0, {on}, safety).ok());
}

TEST(PlanTrajectory, ChoosesModelSpeedLimitedOrBrakingFallback)
{
  const SafetyConfig safety = simpleSafety();
  SpeedLimitConfig c;
  // Free road: the model's plan.
  PlanDecision d = planTrajectory(straight(10.0), kDt, 10.0, {}, safety, c);
  EXPECT_EQ(d.kind, PlanKind::Model);
  EXPECT_TRUE(d.model_check.ok());
  EXPECT_FALSE(d.limited_computed);
  EXPECT_EQ(d.driven, straight(10.0));
  // A standing lead 30 m ahead: the model's plan collides, the speed-limited one is driven.
  d = planTrajectory(straight(10.0), kDt, 10.0, {car(30.0, 0.0)}, safety, c);
  EXPECT_EQ(d.kind, PlanKind::SpeedLimited);
  EXPECT_EQ(d.model_check.issue, SafetyIssue::Collision);
  EXPECT_TRUE(d.limited_check.ok());
  EXPECT_EQ(d.driven, d.limit.waypoints);
  EXPECT_STREQ(planKindName(d.kind), "speed_limited");
  // The same with the layer off: the braking fallback (4 m/s^2 from 10 m/s: 4.5 m at 0.5 s).
  SpeedLimitConfig off = c;
  off.enabled = false;
  d = planTrajectory(straight(10.0), kDt, 10.0, {car(30.0, 0.0)}, safety, off);
  EXPECT_EQ(d.kind, PlanKind::BrakingFallback);
  EXPECT_NEAR(d.driven[0].x(), 10.0 * 0.5 - 2.0 * 0.25, 1e-12);
  EXPECT_TRUE(d.fallback_safe);
  // A lead only 8 m ahead at 10 m/s (contact at s = 8): the gap asks for more than the layer's
  // 7.5 m/s^2, so it brakes at 7.5: v = 8.125, 4.375, 0.625, 0 m/s, s = 4.0625, 6.25, 6.5625 m,
  // short of the contact: driven (the 4 m/s^2 fallback would need 12.5 m and collide).
  d = planTrajectory(straight(10.0), kDt, 10.0, {car(8.0 + 4.0, 0.0)}, safety, c);
  EXPECT_EQ(d.kind, PlanKind::SpeedLimited);
  ASSERT_EQ(d.driven.size(), 10u);
  EXPECT_NEAR(d.driven[0].x(), 4.0625, 1e-9);
  EXPECT_NEAR(d.driven[1].x(), 6.25, 1e-9);
  for (int k = 2; k < 10; ++k)
  {
    EXPECT_NEAR(d.driven[k].x(), 6.5625, 1e-9) << "step " << k;
  }
  // Contact at s = 2: even 7.5 m/s^2 runs into it (4.06 m in the first step): the limited plan
  // fails the collision check and the braking fallback, unsafe itself, is driven.
  d = planTrajectory(straight(10.0), kDt, 10.0, {car(2.0 + 4.0, 0.0)}, safety, c);
  EXPECT_EQ(d.kind, PlanKind::BrakingFallback);
  EXPECT_TRUE(d.limited_computed);
  EXPECT_EQ(d.limited_check.issue, SafetyIssue::Collision);
  EXPECT_FALSE(d.fallback_safe);
  // Non-finite model output: straight to the fallback, the layer is not run.
  std::vector<Eigen::Vector2d> bad = straight(10.0);
  bad[3].x() = NAN;
  d = planTrajectory(bad, kDt, 10.0, {}, safety, c);
  EXPECT_EQ(d.kind, PlanKind::BrakingFallback);
  EXPECT_FALSE(d.limited_computed);
}

TEST(SpeedProfile, ConfigErrorsNameTheField)
{
  SpeedLimitConfig c;
  c.time_gap = -1.0;
  try
  {
    c.validate();
    FAIL() << "negative time gap accepted";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "speed_limit/time_gap");
  }
  c = SpeedLimitConfig{};
  c.path_step = 0.0;
  EXPECT_THROW(c.validate(), Error);
  c = SpeedLimitConfig{};
  c.max_deceleration = 0.0;
  EXPECT_THROW(c.validate(), Error);
  c = SpeedLimitConfig{};
  c.comfort_deceleration = NAN;
  EXPECT_THROW(c.validate(), Error);
  EXPECT_NO_THROW(SpeedLimitConfig{}.validate());
}

}  // namespace cooperative
}  // namespace dh_vlm
