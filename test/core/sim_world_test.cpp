// Tests of the intersection world, its HD map export, the LiDAR simulator and the traffic
// rules, each against hand-computed geometry or directly measured outcomes; the sensors' frame
// and intensity conventions and the class sizes.
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/traffic.h"
#include "dh_vlm/sim/world.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

using namespace dh_vlm::sim;

namespace
{
Intersection makeWorld(int lanes, bool signalised, std::uint64_t seed = 1)
{
  IntersectionConfig c;
  c.lanes = lanes;
  c.signalised = signalised;
  Rng rng(seed);
  return Intersection(c, rng);
}
}  // namespace

TEST(SimWorld, LanePointsAndRoutesByHand)
{
  const Intersection w = makeWorld(2, true);
  // Arm 0 (+x): incoming lanes lie at +y (right-hand traffic, driving towards -x).
  EXPECT_NEAR(w.incomingPoint(0, 0, 50.0).x(), 50.0, 1e-12);
  EXPECT_NEAR(w.incomingPoint(0, 0, 50.0).y(), 1.75, 1e-12);
  EXPECT_NEAR(w.incomingPoint(0, 1, 50.0).y(), 5.25, 1e-12);
  EXPECT_NEAR(w.outgoingPoint(0, 1, 50.0).y(), -5.25, 1e-12);
  // From the south arm (3) a left turn ends on the west arm heading -x, a right turn on the east arm.
  const Route left = w.route(3, 0, Maneuver::kLeft);
  EXPECT_EQ(left.arm_to, 2);
  EXPECT_NEAR(left.path.headingAt(1.0), M_PI / 2.0, 1e-9);
  EXPECT_NEAR(std::fabs(left.path.headingAt(left.path.length() - 1.0)), M_PI, 1e-9);
  const Eigen::Vector2d stop = left.path.pointAt(left.stop_s);
  EXPECT_NEAR(stop.x(), 1.75, 1e-9);
  EXPECT_NEAR(stop.y(), -w.stopDistance(), 1e-9);
  const Route right = w.route(3, 1, Maneuver::kRight);
  EXPECT_EQ(right.arm_to, 0);
  EXPECT_NEAR(right.path.headingAt(right.path.length() - 1.0), 0.0, 1e-9);
  // A left turn is only allowed from the inner lane.
  EXPECT_EQ(w.route(3, 1, Maneuver::kLeft).lane_from, 0);
}

TEST(SimWorld, ConflictTable)
{
  const Intersection w = makeWorld(2, true);
  const Route south_straight = w.route(3, 0, Maneuver::kStraight);
  EXPECT_TRUE(w.conflict(south_straight, w.route(0, 0, Maneuver::kStraight)));                  // crossing
  EXPECT_FALSE(w.conflict(south_straight, w.route(1, 0, Maneuver::kStraight)));                 // opposite direction
  EXPECT_FALSE(w.conflict(south_straight, w.route(3, 1, Maneuver::kStraight)));                 // parallel lane
  EXPECT_TRUE(w.conflict(w.route(3, 0, Maneuver::kLeft), w.route(1, 1, Maneuver::kStraight)));  // unprotected left
  EXPECT_FALSE(w.conflict(w.route(3, 1, Maneuver::kRight), w.route(1, 0, Maneuver::kStraight)));
  EXPECT_FALSE(w.conflict(w.route(3, 0, Maneuver::kLeft), w.route(1, 0, Maneuver::kLeft)));  // opposing lefts
  // Turning into adjacent exit lanes of the same arm conflicts (long vehicles swing out).
  EXPECT_TRUE(w.conflict(w.route(3, 1, Maneuver::kRight), w.route(1, 0, Maneuver::kLeft)));
  // The table is symmetric.
  EXPECT_EQ(w.conflict(w.route(0, 0, Maneuver::kLeft), south_straight),
            w.conflict(south_straight, w.route(0, 0, Maneuver::kLeft)));
}

TEST(SimWorld, HdMapRoundTripInWorldCoordinates)
{
  const Intersection w = makeWorld(2, true);
  Eigen::Isometry2d t = Eigen::Isometry2d::Identity();
  t.translate(Eigen::Vector2d(100.0, -50.0));
  t.rotate(M_PI / 2.0);
  const auto map = w.toHdMap("unit_crossing", t);
  const std::string dir = (std::filesystem::temp_directory_path() / "dh_vlm_sim_map_test").string();
  std::filesystem::remove_all(dir);
  const std::string path = dir + "/unit_crossing.json";
  dh_vlm::data::writeHdMap(path, map);
  const auto back = dh_vlm::data::readHdMap(path);
  // 4 arms x 2 lanes x (in + out) + connectors (left 1 + straight 2 + right 1 per arm).
  EXPECT_EQ(back.lanes.size(), 4u * 2u * 2u + 4u * 4u);
  EXPECT_EQ(back.crosswalks.size(), 4u);
  EXPECT_EQ(back.junctions.size(), 1u);
  EXPECT_EQ(back.stop_lines.size(), 4u);
  const auto* lane = back.findLane("arm0_in_0");
  ASSERT_NE(lane, nullptr);
  // Local (95, 1.75) rotated by 90 degrees and shifted: (100 - 1.75, -50 + 95).
  EXPECT_NEAR(lane->centerline.front().x(), 98.25, 1e-3);
  EXPECT_NEAR(lane->centerline.front().y(), 45.0, 1e-3);
  EXPECT_EQ(lane->successors.size(), 2u);  // straight and left from the inner lane
  const auto* conn = back.findLane("conn_3_0_left");
  ASSERT_NE(conn, nullptr);
  EXPECT_TRUE(conn->is_intersection);
  EXPECT_EQ(conn->turn_direction, "LEFT");
  ASSERT_EQ(conn->predecessors.size(), 1u);
  EXPECT_EQ(conn->predecessors.front(), "arm3_in_0");
  // Lane boundaries are 3.5 m apart.
  EXPECT_NEAR((lane->left_boundary.front() - lane->right_boundary.front()).norm(), 3.5, 1e-3);
  std::filesystem::remove_all(dir);
}

TEST(SimLidar, OcclusionAndSurfaces)
{
  const LidarSimulator lidar(vehicleLidarConfig());
  std::vector<RayBox> boxes(2);
  // A bus 8 m ahead hides a pedestrian 15 m ahead on the same bearing.
  boxes[0].box.center = Eigen::Vector3d(8.0, 0.0, 1.6);
  boxes[0].box.l = 2.5;
  boxes[0].box.w = 11.0;
  boxes[0].box.h = 3.2;
  boxes[1].box.center = Eigen::Vector3d(15.0, 0.0, 0.85);
  boxes[1].box.l = 0.6;
  boxes[1].box.w = 0.6;
  boxes[1].box.h = 1.7;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(0.0, 0.0, 1.95);
  Rng rng(5);
  const ScanResult r = lidar.scan(pose, boxes, rng, true, 100.0);
  EXPECT_EQ(r.rays, 40 * 1800);
  EXPECT_GT(r.returns[0], 100);
  EXPECT_EQ(r.returns[1], 0);
  EXPECT_EQ(r.visible_rays[1], 0);
  EXPECT_GT(r.potential_rays[1], 5);
  ASSERT_EQ(r.cloud.timestamp.size(), r.cloud.size());
  int ground = 0;
  for (std::size_t i = 0; i < r.cloud.size(); ++i)
  {
    const Eigen::Vector3d p = pose * r.cloud.points[i].cast<double>();
    EXPECT_GE(r.cloud.timestamp[i], 100.0 - 0.05);
    EXPECT_LE(r.cloud.timestamp[i], 100.0 + 0.05);
    // Every point lies on the ground or on the bus front face (x = 6.75), within the noise.
    const bool on_ground = std::fabs(p.z()) < 0.12;
    const bool on_bus = std::fabs(p.x() - 6.75) < 0.12 && std::fabs(p.y()) <= 5.6 && p.z() <= 3.3;
    EXPECT_TRUE(on_ground || on_bus) << p.transpose();
    ground += on_ground ? 1 : 0;
  }
  EXPECT_GT(ground, 1000);
}

TEST(SimLidar, InfrastructureFieldOfViewAndFrame)
{
  const LidarSimulator lidar(infrastructureLidarConfig());
  // The level virtual-LiDAR frame 1.7 m above the road, the scanner 4.3 m above that.
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(0.0, 0.0, 1.7);
  Rng rng(9);
  const ScanResult r = lidar.scan(pose, {}, rng, false, 0.0, 4.3);
  ASSERT_GT(r.cloud.size(), 10000u);
  EXPECT_TRUE(r.cloud.timestamp.empty());
  std::vector<double> ranges;
  for (std::size_t i = 0; i < r.cloud.size(); ++i)
  {
    const Eigen::Vector3d p = r.cloud.points[i].cast<double>();
    // A flat road appears at z = -1.7 in the virtual frame ...
    EXPECT_NEAR(p.z(), -1.7, 0.12);
    // ... ahead, inside the +-47.5 degree field of view, out to 300 m.
    EXPECT_LE(std::fabs(std::atan2(p.y(), p.x())), 47.5 * M_PI / 180.0 + 1e-3);
    EXPECT_GT(p.x(), 0.0);
    ranges.push_back(p.head<2>().norm());
    // Intensity: float in [0, 1], not a byte scale.
    EXPECT_GE(r.cloud.intensity[i], 0.0f);
    EXPECT_LE(r.cloud.intensity[i], 1.0f);
  }
  std::sort(ranges.begin(), ranges.end());
  // Long range: the nearest road ~15 m away (steepest beam from 6 m), the median far beyond the
  // junction, returns past 200 m.
  EXPECT_GT(ranges[ranges.size() / 20], 13.0);
  EXPECT_GT(ranges[ranges.size() / 2], 40.0);
  EXPECT_GT(ranges.back(), 200.0);
  EXPECT_GE(lidar.config().elevations.size(), 100u);
}

TEST(SimLidar, VehicleSensorBeamsAndByteIntensity)
{
  const LidarConfig c = vehicleLidarConfig();
  ASSERT_EQ(c.elevations.size(), 40u);
  const auto [lo, hi] = std::minmax_element(c.elevations.begin(), c.elevations.end());
  EXPECT_NEAR(*lo * 180.0 / M_PI, -25.0, 1e-9);
  EXPECT_NEAR(*hi * 180.0 / M_PI, 15.0, 1e-9);
  const LidarSimulator lidar(c);
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = Eigen::Vector3d(0.0, 0.0, 1.95);
  std::vector<RayBox> boxes(1);
  boxes[0].box.center = Eigen::Vector3d(12.0, 0.0, 0.3);
  boxes[0].box.l = boxes[0].box.w = 0.3;
  boxes[0].box.h = 0.4;
  boxes[0].reflectivity = 0.8f;
  Rng rng(3);
  const ScanResult r = lidar.scan(pose, boxes, rng, true, 0.0);
  ASSERT_GT(r.cloud.size(), 20000u);
  std::vector<float> ground;
  for (std::size_t i = 0; i < r.cloud.size(); ++i)
  {
    // uint8 convention: whole numbers 0..255.
    const float v = r.cloud.intensity[i];
    EXPECT_EQ(v, std::round(v));
    EXPECT_GE(v, 0.0f);
    EXPECT_LE(v, 255.0f);
    const Eigen::Vector3f& p = r.cloud.points[i];
    if ((p.head<2>() - Eigen::Vector2f(12.0f, 0.0f)).norm() < 0.5f)
    {
      continue;  // the cone
    }
    // The road 1.95 m below the sensor.
    EXPECT_NEAR(p.z(), -1.95, 0.12);
    ground.push_back(v);
  }
  std::nth_element(ground.begin(), ground.begin() + ground.size() / 2, ground.end());
  // Asphalt returns well below the byte scale's top, a cone's reflective bands brighter.
  EXPECT_GT(ground[ground.size() / 2], 20.0f);
  EXPECT_LT(ground[ground.size() / 2], 90.0f);
  EXPECT_GT(r.returns[0], 0);
}

TEST(SimTraffic, LabelSizesFollowTheClassMeans)
{
  struct Expect
  {
    AgentKind kind;
    const char* name;
    double l, w, h, tol;
  };
  // Means the generator aims at (Motorcyclist and Trafficcone from the real release, issue 16).
  const Expect table[] = {{AgentKind::kCar, "Car", 4.55, 1.85, 1.52, 0.25},
                          {AgentKind::kMotorcyclist, "Motorcyclist", 1.8, 0.8, 1.6, 0.12},
                          {AgentKind::kTricyclist, "Tricyclist", 2.65, 1.22, 1.65, 0.15},
                          {AgentKind::kBarrowlist, "Barrowlist", 1.6, 0.8, 1.25, 0.15},
                          {AgentKind::kTrafficCone, "Trafficcone", 0.31, 0.31, 0.42, 0.06},
                          {AgentKind::kPedestrian, "Pedestrian", 0.58, 0.58, 1.68, 0.12}};
  Rng rng(17);
  for (const auto& e : table)
  {
    double l = 0.0;
    double w = 0.0;
    double h = 0.0;
    const int n = 400;
    for (int i = 0; i < n; ++i)
    {
      Agent a;
      sampleSize(e.kind, rng, a);
      l += a.l / n;
      w += a.w / n;
      h += a.h / n;
      EXPECT_GE(a.reflectivity, 0.0f);
      EXPECT_LE(a.reflectivity, 1.0f);
    }
    EXPECT_NEAR(l, e.l, e.tol) << e.name;
    EXPECT_NEAR(w, e.w, e.tol) << e.name;
    EXPECT_NEAR(h, e.h, e.tol) << e.name;
    EXPECT_STREQ(agentKindName(e.kind), e.name);
    EXPECT_EQ(dh_vlm::data::parseObjectClass(e.name), objectClassOf(e.kind)) << e.name;
  }
  Agent cone;
  cone.kind = AgentKind::kTrafficCone;
  EXPECT_FALSE(cone.isVehicle());
}

namespace
{
Agent carOn(const Intersection& w, int arm, int lane, Maneuver m, double dist_to_stop, double v)
{
  Agent a;
  a.route = w.route(arm, lane, m);
  a.path = a.route.path;
  a.s = a.route.stop_s - dist_to_stop - a.l / 2.0;
  a.v = v;
  return a;
}
}  // namespace

TEST(SimTraffic, FollowerStopsBehindStalledCarWithoutTouching)
{
  const Intersection w = makeWorld(1, false);
  TrafficConfig tc;
  tc.signalised = false;
  TrafficSim sim(w, tc);
  Agent stalled = carOn(w, 3, 0, Maneuver::kStraight, 40.0, 0.0);
  stalled.stalled = true;
  ASSERT_EQ(sim.addAgent(stalled), 0);
  ASSERT_EQ(sim.addAgent(carOn(w, 3, 0, Maneuver::kStraight, 80.0, 12.0)), 1);
  for (int i = 0; i < 400; ++i)
  {
    sim.step();
  }
  const Agent& a = sim.agents()[1];
  const Agent& b = sim.agents()[0];
  const double gap = (b.s - b.l / 2.0) - a.front();
  EXPECT_LT(a.v, 0.05);
  EXPECT_GT(gap, 1.0);
  EXPECT_LT(gap, 4.0);
  EXPECT_EQ(sim.guardStops(), 0);
}

TEST(SimTraffic, RedLightHoldsAtTheStopLine)
{
  const Intersection w = makeWorld(2, true);
  TrafficConfig tc;
  tc.signalised = true;
  tc.offset = 21.0;  // arms 1 and 3 start red
  TrafficSim sim(w, tc);
  ASSERT_EQ(sim.signal(3, 0.0), SignalState::kRed);
  ASSERT_EQ(sim.signal(0, 0.0), SignalState::kGreen);
  sim.addAgent(carOn(w, 3, 0, Maneuver::kStraight, 45.0, 10.0));
  double min_margin = 1e9;
  for (int i = 0; i < 200; ++i)  // 10 s, still red for arm 3
  {
    sim.step();
    const Agent& a = sim.agents()[0];
    min_margin = std::min(min_margin, a.route.stop_s - a.front());
  }
  EXPECT_GE(min_margin, 0.0);
  EXPECT_LT(min_margin, 3.0);
  EXPECT_LT(sim.agents()[0].v, 0.05);
}

TEST(SimTraffic, AllWayStopKeepsConflictingVehiclesApart)
{
  const Intersection w = makeWorld(1, false);
  TrafficConfig tc;
  tc.signalised = false;
  TrafficSim sim(w, tc);
  sim.addAgent(carOn(w, 3, 0, Maneuver::kStraight, 20.0, 8.0));
  sim.addAgent(carOn(w, 0, 0, Maneuver::kStraight, 21.0, 8.0));
  sim.addAgent(carOn(w, 2, 0, Maneuver::kLeft, 23.0, 8.0));
  ASSERT_EQ(sim.agents().size(), 3u);
  bool passed[3] = {false, false, false};
  for (int i = 0; i < 1200; ++i)
  {
    sim.step();
    for (int a = 0; a < 3; ++a)
    {
      const Agent& x = sim.agents()[a];
      passed[a] = passed[a] || !x.active || x.s > x.route.exit_s;
      for (int b = a + 1; b < 3; ++b)
      {
        const Agent& y = sim.agents()[b];
        if (x.active && y.active)
        {
          EXPECT_FALSE(rectsOverlap(sim.footprint(x), sim.footprint(y), 0.2)) << "step " << i;
        }
      }
    }
  }
  for (bool p : passed)
  {
    EXPECT_TRUE(p);
  }
  EXPECT_EQ(sim.guardStops(), 0);
}

TEST(SimTraffic, VehicleYieldsToCrossingPedestrian)
{
  const Intersection w = makeWorld(2, true);
  TrafficConfig tc;
  TrafficSim sim(w, tc);
  Agent ped;
  ped.kind = AgentKind::kPedestrian;
  ped.l = 0.6;
  ped.w = 0.6;
  ped.v_desired = 1.4;
  ped.path = w.crosswalks()[3].walk[1];
  ped.kerb_s = w.crosswalks()[3].kerb_s;
  ped.s = 0.3;
  sim.addAgent(ped);
  Agent ego = carOn(w, 3, 0, Maneuver::kStraight, 35.0, 8.0);
  ego.is_ego = true;
  sim.addAgent(ego);
  double min_dist = 1e9;
  bool crossed = false;
  for (int i = 0; i < 600; ++i)
  {
    sim.step();
    const Agent& p = sim.agents()[0];
    const Agent& e = sim.agents()[1];
    const auto corners = rectCorners(sim.footprint(p));
    for (const auto& c : corners)
    {
      min_dist = std::min(min_dist, pointRectDistance(c, sim.footprint(e)));
    }
    crossed = crossed || p.path.pointAt(p.s).x() < 0.0;
  }
  EXPECT_TRUE(crossed);
  EXPECT_GT(min_dist, 0.5);
  EXPECT_GT(sim.agents()[1].s, sim.agents()[1].route.exit_s);  // and went on afterwards
  EXPECT_EQ(sim.guardStops(), 0);
}
