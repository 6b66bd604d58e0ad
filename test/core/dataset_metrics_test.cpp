// Planning metrics against hand-computed cases: L2 at each horizon (value at t, masked steps),
// both collision protocols (the axis-aligned raster vs the oriented box, pedestrians, the
// 0.5 m forward shift), a sample whose ground-truth future collides (excluded, but counted in
// the denominator), per-family rows and the transmission cost.
#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/planning_metrics.h"

#include <gtest/gtest.h>

#include <cmath>

namespace dh_vlm
{
namespace dataset
{
namespace
{
GtAgent agentAt(double x, double y, double l, double w, double yaw, data::ObjectClass cls = data::ObjectClass::kCar)
{
  GtAgent a;
  a.track_id = "7";
  a.type = cls;
  a.box.center = {x, y, -1.0};
  a.box.l = l;
  a.box.w = w;
  a.box.h = 1.5;
  a.box.yaw = yaw;
  return a;
}

// Straight at 4 m/s along x: waypoint k at (2 (k + 1), 0), heading 0, all valid.
data::EgoFuture straightTruth()
{
  data::EgoFuture f;
  for (int k = 0; k < kFutureSteps; ++k)
  {
    f.xy.emplace_back(2.0 * (k + 1), 0.0);
    f.yaw.push_back(0.0);
    f.valid.push_back(1);
  }
  return f;
}

std::array<FutureAgents, kFutureSteps> emptyFuture()
{
  std::array<FutureAgents, kFutureSteps> f;
  for (auto& s : f)
    s.valid = 1;
  return f;
}

TEST(PlanningMetrics, L2IsTheValueAtEachHorizonOverValidSamples)
{
  PlanningMetrics m;
  const data::EgoFuture truth = straightTruth();
  // Plan 1: lateral error growing by 0.1 m per step -> at t s (step index 2t - 1): 0.2 t m.
  std::vector<Eigen::Vector2d> plan;
  for (int k = 0; k < kFutureSteps; ++k)
    plan.emplace_back(2.0 * (k + 1), 0.1 * (k + 1));
  m.add("a", truth, emptyFuture(), plan);
  // Plan 2: 3-4-5 error (5 m) everywhere, but its truth is invalid from step 7 on (index 6):
  // it counts at 1, 2, 3 s (indices 1, 3, 5) only.
  data::EgoFuture short_truth = truth;
  for (int k = 6; k < kFutureSteps; ++k)
    short_truth.valid[k] = 0;
  std::vector<Eigen::Vector2d> plan2;
  for (int k = 0; k < kFutureSteps; ++k)
    plan2.emplace_back(2.0 * (k + 1) + 3.0, 4.0);
  m.add("b", short_truth, emptyFuture(), plan2);
  const MetricsRow r = m.overall();
  EXPECT_EQ(r.samples, 2u);
  const double want[kHorizons] = {(0.2 + 5) / 2, (0.4 + 5) / 2, (0.6 + 5) / 2, 0.8, 1.0};
  for (int h = 0; h < kHorizons; ++h)
    EXPECT_NEAR(r.l2[h], want[h], 1e-12) << h;
  EXPECT_NEAR(r.l2_avg, (want[0] + want[1] + want[2] + want[3] + want[4]) / 5, 1e-12);
  EXPECT_EQ(r.counted[2], 2u);
  EXPECT_EQ(r.counted[3], 1u);
  const auto fam = m.perFamily();
  ASSERT_EQ(fam.size(), 2u);
  EXPECT_NEAR(fam.at("a").l2[4], 1.0, 1e-12);
  EXPECT_NEAR(fam.at("b").l2[0], 5.0, 1e-12);
  EXPECT_EQ(fam.at("b").counted[4], 0u);
  EXPECT_EQ(fam.at("b").l2[4], 0.0);
}

TEST(Collision, OrientedBoxTurnsWithTheHeadingTheRasterDoesNot)
{
  // A car at (10, 2), 4 x 1.8 along x: y in [1.1, 2.9], x in [8, 12].
  const std::vector<GtAgent> agents = {agentAt(10, 2, 4, 1.8, 0)};
  // Ego at (10, 0) heading +y: the oriented box spans y in [-2.04, 2.04] and hits; the raster
  // keeps the ego along x (y in [-0.925, 0.925]) and misses.
  EXPECT_EQ(collidingAgent({10, 0}, M_PI / 2, agents, CollisionProtocol::kOriented), 0);
  EXPECT_EQ(collidingAgent({10, 0}, M_PI / 2, agents, CollisionProtocol::kUniV2X), -1);
  // Heading +x, ego at (10, 0): both miss (gap of 0.175 m).
  EXPECT_EQ(collidingAgent({10, 0}, 0.0, agents, CollisionProtocol::kOriented), -1);
  EXPECT_EQ(collidingAgent({10, 0}, 0.0, agents, CollisionProtocol::kUniV2X), -1);
  // 0.3 m closer laterally (ego y up to 1.225): the oriented box overlaps the car by 0.125 m,
  // the raster does not: its ego cells have centres up to y = 0.75 and the car's start at 1.25.
  EXPECT_EQ(collidingAgent({10, 0.3}, 0.0, agents, CollisionProtocol::kOriented), 0);
  EXPECT_EQ(collidingAgent({10, 0.3}, 0.0, agents, CollisionProtocol::kUniV2X), -1);
  // 0.6 m (ego y up to 1.525, cell centre 1.25 inside both): both hit.
  EXPECT_EQ(collidingAgent({10, 0.6}, 0.0, agents, CollisionProtocol::kOriented), 0);
  EXPECT_EQ(collidingAgent({10, 0.6}, 0.0, agents, CollisionProtocol::kUniV2X), 0);
}

TEST(Collision, RasterShiftsTheEgoHalfAMetreForwardAndSkipsPedestrians)
{
  // Ego at the origin. Oriented (no shift): front at 2.042. Raster: rectangle x in [-1.542,
  // 2.542]; its cells have centres up to 2.25 (the cell [2.0, 2.5]).
  // A car whose rear is at 2.2: it covers the cell centre 2.25 -> raster hit, oriented miss.
  const std::vector<GtAgent> near = {agentAt(4.2, 0, 4, 1.8, 0)};
  EXPECT_EQ(collidingAgent({0, 0}, 0.0, near, CollisionProtocol::kUniV2X), 0);
  EXPECT_EQ(collidingAgent({0, 0}, 0.0, near, CollisionProtocol::kOriented), -1);
  // Rear at 2.3: the next cell centre (2.75) is beyond the ego's cells -> both miss.
  const std::vector<GtAgent> far = {agentAt(4.3, 0, 4, 1.8, 0)};
  EXPECT_EQ(collidingAgent({0, 0}, 0.0, far, CollisionProtocol::kUniV2X), -1);
  // A pedestrian on the ego: the raster (vehicles and riders only) misses it.
  const std::vector<GtAgent> ped = {agentAt(1, 0, 0.6, 0.6, 0, data::ObjectClass::kPedestrian)};
  EXPECT_EQ(collidingAgent({0, 0}, 0.0, ped, CollisionProtocol::kUniV2X), -1);
  EXPECT_EQ(collidingAgent({0, 0}, 0.0, ped, CollisionProtocol::kOriented), 0);
  // Outside the +-50 m grid the raster sees nothing.
  const std::vector<GtAgent> out = {agentAt(60, 0, 4, 1.8, 0)};
  EXPECT_EQ(collidingAgent({60, 0}, 0.0, out, CollisionProtocol::kUniV2X), -1);
  EXPECT_EQ(collidingAgent({60, 0}, 0.0, out, CollisionProtocol::kOriented), 0);
}

TEST(Collision, HeadingsFollowTheWaypoints)
{
  const std::vector<Eigen::Vector2d> xy = {{1, 0}, {2, 1}, {2, 2}, {2, 2.05}, {2, 2.05}};
  const auto h = trajectoryHeadings(xy);
  EXPECT_NEAR(h[0], std::atan2(1, 2), 1e-12);  // (0,0) -> (2,1)
  EXPECT_NEAR(h[1], std::atan2(2, 1), 1e-12);  // (1,0) -> (2,2)
  EXPECT_NEAR(h[2], M_PI / 2, 1e-12);          // (2,1) -> (2,2.05)
  EXPECT_NEAR(h[3], M_PI / 2, 1e-12);          // (2,2) -> (2,2.05) is too short: kept
  EXPECT_NEAR(h[4], M_PI / 2, 1e-12);
  EXPECT_EQ(trajectoryHeadings({{0, 0}, {0, 0}}), (std::vector<double>{0.0, 0.0}));
}

TEST(PlanningMetrics, CollisionRatesExcludeStepsWhereTheTruthCollides)
{
  PlanningMetrics m;
  const int o = static_cast<int>(CollisionProtocol::kOriented);
  const data::EgoFuture truth = straightTruth();
  // Sample 1: a car parked at (7, 3), x in [5, 9], y in [2.1, 3.9]. The plan runs 1.5 m left
  // of the truth: from index 1 on its heading is 0 and the ego spans y in [0.575, 2.425] and
  // x in [x - 2.042, x + 2.042] with x = 2 (k + 1): it overlaps the car at k = 1..4
  // (x = 4 .. 10) and not at k = 5 (x = 12 starts at 9.958). Index 0 is turned by the start
  // from (0, 0) and reaches x = 4.24 < 5. The truth (y = 0) misses the car.
  auto future = emptyFuture();
  for (int k = 0; k < kFutureSteps; ++k)
    future[k].agents.push_back(agentAt(7, 3, 4, 1.8, 0));
  std::vector<Eigen::Vector2d> plan;
  for (int k = 0; k < kFutureSteps; ++k)
    plan.emplace_back(2.0 * (k + 1), 1.5);
  const auto hits = trajectoryCollisions(plan, {}, future, CollisionProtocol::kOriented);
  const std::array<int, kFutureSteps> want = {-1, 0, 0, 0, 0, -1, -1, -1, -1, -1};
  EXPECT_EQ(hits, want);
  m.add("stalled_vehicle", truth, future, plan);
  // Sample 2: a car on the truth at (8, 0), x in [6, 10]: the truth overlaps it at k = 1..5
  // (x = 4 .. 12, 0.042 m at both ends). The plan equals the truth: every hit is excluded.
  auto future2 = emptyFuture();
  for (int k = 0; k < kFutureSteps; ++k)
    future2[k].agents.push_back(agentAt(8, 0, 4, 1.8, 0));
  m.add("stalled_vehicle", truth, future2, truth.xy);
  // Sample 3: nothing around.
  m.add("dense", truth, emptyFuture(), truth.xy);
  // Sample 4: the step's agents are not valid (no labelled frame): no collision counted.
  auto future4 = future;
  for (auto& step : future4)
    step.valid = 0;
  m.add("dense", truth, future4, plan);

  const MetricsRow r = m.overall();
  EXPECT_EQ(r.samples, 4u);
  // Denominator: samples 1-3 (sample 4 has no valid agents), sample 2 included.
  EXPECT_EQ(r.collision_counted[0], 3u);
  EXPECT_EQ(r.counted[0], 4u);
  EXPECT_NEAR(r.collision[o][0], 1.0 / 3, 1e-12);  // 1 s (index 1): sample 1
  EXPECT_NEAR(r.collision[o][1], 1.0 / 3, 1e-12);  // 2 s (index 3)
  EXPECT_NEAR(r.collision[o][2], 0.0, 1e-12);      // 3 s (index 5)
  EXPECT_NEAR(r.collision_avg[o], (2.0 / 3) / 5, 1e-12);
  for (int h = 0; h < 3; ++h)
    EXPECT_EQ(r.excluded[o][h], 1u) << h;  // sample 2 at 1, 2, 3 s
  EXPECT_EQ(r.excluded[o][3], 0u);
  const auto fam = m.perFamily();
  EXPECT_NEAR(fam.at("stalled_vehicle").collision[o][0], 0.5, 1e-12);
  EXPECT_NEAR(fam.at("dense").collision[o][0], 0.0, 1e-12);
  EXPECT_THROW(m.add("x", truth, future, std::vector<Eigen::Vector2d>(3)), Error);
  std::vector<Eigen::Vector2d> nan_plan = truth.xy;
  nan_plan[4].x() = NAN;
  EXPECT_THROW(m.add("x", truth, future, nan_plan), Error);
}

TEST(Bandwidth, PaperFiguresAreBytesPerSecond)
{
  BandwidthMeter bev;
  bev.addMessage(200 * 200 * 256 * 4);  // float32 BEV
  EXPECT_NEAR(bev.bytesPerSecond(2.0), 8.192e7, 1.0);
  BandwidthMeter img;
  img.addMessage(1080 * 1920 * 3);
  img.addMessage(1080 * 1920 * 3);
  EXPECT_NEAR(img.bytesPerSecond(2.0), 1.24416e7, 1.0);
  EXPECT_NEAR(img.bitsPerSecond(2.0), 8 * 1.24416e7, 8.0);
  BandwidthMeter g;
  g.addMessage(100);
  g.addMessage(300);
  EXPECT_EQ(g.meanBytes(), 200.0);
  EXPECT_EQ(g.bytesPerSecond(guidanceRate(10.0, 5)), 400.0);
  EXPECT_THROW(guidanceRate(10.0, 0), Error);
}

}  // namespace
}  // namespace dataset
}  // namespace dh_vlm
