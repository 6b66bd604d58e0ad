// V2X query fusion: hand-computed fused boxes under a known transform and a known time offset,
// the gate, the ego's own box, a stale or broken transform, NaN boxes, empty sides, lanes.
#include "dh_vlm/fusion/query_fusion.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace dh_vlm
{
namespace fusion
{
namespace
{
using perception::AgentQuery;
using perception::QuerySource;
namespace af = perception::agent_feature;
namespace ff = fused_feature;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

AgentQuery agent(int id, QuerySource source, const std::string& category, Eigen::Vector3d center, double l, double w,
                 double h, double yaw, Eigen::Vector3d velocity, double score)
{
  AgentQuery q;
  q.track_id = id;
  q.source = source;
  q.category = category;
  q.center = center;
  q.length = static_cast<float>(l);
  q.width = static_cast<float>(w);
  q.height = static_cast<float>(h);
  q.yaw = static_cast<float>(yaw);
  q.velocity = velocity;
  q.score = static_cast<float>(score);
  // Only the slots the fusion must keep are set; the frame-dependent ones hold a marker that
  // the fusion has to overwrite.
  q.feature.assign(perception::kAgentFeatureDim, 0.0f);
  q.feature[af::kCenter] = 99.0f;
  q.feature[af::kScore] = static_cast<float>(score);
  q.feature[af::kSource + static_cast<int>(source)] = 1.0f;
  return q;
}

AgentQuery car(int id, QuerySource source, Eigen::Vector3d center, Eigen::Vector3d velocity, double score)
{
  return agent(id, source, "Car", center, 4.5, 1.8, 1.5, 0.0, velocity, score);
}

// Infrastructure -> vehicle: a quarter turn (infrastructure x is vehicle y) and a shift, so
// p_v = (30 - y_i, -10 + x_i, z_i).
Eigen::Isometry3d knownTransform()
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(30, -10, 0);
  return t;
}

FusionInput baseInput()
{
  FusionInput in;
  in.vehicle.stamp = 9.9;
  in.infrastructure.stamp = 9.95;
  in.fusion_time = 10.0;
  in.transform_stamp = 9.9;
  in.infrastructure_to_vehicle = knownTransform();
  return in;
}

TEST(QueryFusion, KnownTransformAndOffsetGiveHandComputedBoxes)
{
  FusionInput in = baseInput();
  // Vehicle car 1 at 9.9 s: (19.5, 2, -1) at 5 m/s along x -> (20, 2, -1) at 10.0 s.
  in.vehicle.agents.push_back(car(7, QuerySource::kVehicle, {19.5, 2, -1}, {5, 0, 0}, 0.6));
  // Vehicle car 2, seen only by the vehicle: (5, 20, -1) at 2 m/s along y -> (5, 20.2, -1).
  in.vehicle.agents.push_back(car(8, QuerySource::kVehicle, {5, 20, -1}, {0, 2, 0}, 0.9));
  // The same car 1 from the roadside at 9.95 s, 0.4 m further along and 0.2 m to the left of
  // the vehicle's estimate: in its frame (12.2, 9.85, -1) moving (0, -5) m/s, i.e. (12.2, 9.6)
  // at 10.0 s, which is vehicle (20.4, 2.2, -1) moving (5, 0); yaw 0.1 rad in vehicle_lidar.
  AgentQuery infra_car =
      agent(3, QuerySource::kInfrastructure, "Car", {12.2, 9.85, -1}, 4.7, 1.9, 1.6, 0.1 - M_PI / 2, {0, -5, 0}, 0.4);
  in.infrastructure.agents.push_back(infra_car);
  // A pedestrian only the roadside sees, standing at its origin: vehicle (30, -10, -1).
  in.infrastructure.agents.push_back(
      agent(4, QuerySource::kInfrastructure, "Pedestrian", {0, 0, -1}, 0.6, 0.6, 1.7, 0.0, {0, 0, 0}, 0.8));

  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  EXPECT_DOUBLE_EQ(out.frame_stamp, 9.9);
  EXPECT_DOUBLE_EQ(out.time, 10.0);
  ASSERT_EQ(out.agents.size(), 3u);
  EXPECT_EQ(out.counters.fused, 1);
  EXPECT_EQ(out.counters.vehicle_only, 1);
  EXPECT_EQ(out.counters.complemented, 1);

  // Weights 0.6 / 0.4 (scores; float in the query, hence the 1e-6 tolerances).
  const AgentQuery& f = out.agents[0];
  EXPECT_EQ(f.source, QuerySource::kFused);
  EXPECT_EQ(f.track_id, 7);
  EXPECT_EQ(f.category, "Car");
  EXPECT_NEAR((f.center - Eigen::Vector3d(20.16, 2.08, -1.0)).norm(), 0.0, 1e-6);
  EXPECT_NEAR(f.length, 4.58, 1e-5);
  EXPECT_NEAR(f.width, 1.84, 1e-5);
  EXPECT_NEAR(f.height, 1.54, 1e-5);
  EXPECT_NEAR(f.yaw, 0.04, 1e-6);
  EXPECT_NEAR((f.velocity - Eigen::Vector3d(5, 0, 0)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(f.score, 1.0 - 0.4 * 0.6, 1e-6);
  ASSERT_EQ(f.feature.size(), static_cast<size_t>(kFusedFeatureDim));
  EXPECT_NEAR(f.feature[ff::kVehicle + af::kCenter], 0.20, 1e-6);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kCenter + 0], 0.204, 1e-6);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kCenter + 1], 0.022, 1e-6);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kYawSinCos + 0], std::sin(0.1), 1e-6);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kVelocity + 0], 0.5, 1e-6);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kLogSize + 0], std::log(4.7), 1e-6);
  EXPECT_EQ(f.feature[ff::kVehicle + af::kSource + 0], 1.0f);
  EXPECT_EQ(f.feature[ff::kInfrastructure + af::kSource + 1], 1.0f);
  EXPECT_NEAR(f.feature[ff::kInfrastructure + af::kScore], 0.4, 1e-6);
  EXPECT_EQ(f.feature[ff::kHasVehicle], 1.0f);
  EXPECT_EQ(f.feature[ff::kHasInfrastructure], 1.0f);
  EXPECT_NEAR(f.feature[ff::kMatchDistance], std::hypot(0.4, 0.2) / 10.0, 1e-6);
  EXPECT_NEAR(f.feature[ff::kCompensation], 0.1, 1e-6);

  const AgentQuery& v = out.agents[1];
  EXPECT_EQ(v.source, QuerySource::kVehicle);
  EXPECT_EQ(v.track_id, 8);
  EXPECT_NEAR((v.center - Eigen::Vector3d(5, 20.2, -1)).norm(), 0.0, 1e-9);
  EXPECT_EQ(v.feature[ff::kHasInfrastructure], 0.0f);
  EXPECT_EQ(v.feature[ff::kInfrastructure + af::kScore], 0.0f);

  const AgentQuery& c = out.agents[2];
  EXPECT_EQ(c.source, QuerySource::kInfrastructure);
  EXPECT_EQ(c.track_id, 4 + FusionConfig().infrastructure_id_offset);
  EXPECT_NEAR((c.center - Eigen::Vector3d(30, -10, -1)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(c.yaw, M_PI / 2, 1e-6);
  EXPECT_EQ(c.feature[ff::kHasVehicle], 0.0f);
  EXPECT_NEAR(c.feature[ff::kInfrastructure + af::kRange], std::hypot(30.0, 10.0) / 100.0, 1e-6);
  EXPECT_NEAR(c.feature[ff::kCompensation], 0.05, 1e-6);
}

TEST(QueryFusion, YawAmbiguityAndStrongerSideLeads)
{
  FusionInput in = baseInput();
  in.infrastructure_to_vehicle = Eigen::Isometry3d::Identity();
  in.vehicle.stamp = in.infrastructure.stamp = in.transform_stamp = in.fusion_time = 1.0;
  in.vehicle.agents.push_back(agent(1, QuerySource::kVehicle, "Car", {10, 0, -1}, 4, 2, 1.5, 3.0, {0, 0, 0}, 0.2));
  // The roadside's rectangle points the other way (pi off) and is more confident: the fused
  // box keeps its heading, turned by the vehicle's share of the (pi-reduced) difference.
  in.infrastructure.agents.push_back(
      agent(2, QuerySource::kInfrastructure, "Van", {10, 0, -1}, 4, 2, 1.5, -0.1, {0, 0, 0}, 0.8));
  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  ASSERT_EQ(out.agents.size(), 1u);
  // Vehicle yaw 3.0 reduced by pi to 3.0 - pi = -0.1416; diff to -0.1 is -0.0416; weight 0.2.
  EXPECT_NEAR(out.agents[0].yaw, -0.1 + 0.2 * (3.0 - M_PI + 0.1), 1e-6);
  EXPECT_EQ(out.agents[0].category, "Van");
  EXPECT_EQ(out.agents[0].track_id, 1);
}

TEST(QueryFusion, SizeNormalisedGatePerClass)
{
  FusionInput in = baseInput();
  in.infrastructure_to_vehicle = Eigen::Isometry3d::Identity();
  in.vehicle.stamp = in.infrastructure.stamp = in.transform_stamp = in.fusion_time = 1.0;
  // Pedestrians 0.6 m wide, 1 m apart sideways: gate max(1.5 x 0.6, 0.5) = 0.9 m, so no pair.
  in.vehicle.agents.push_back(
      agent(1, QuerySource::kVehicle, "Pedestrian", {10, 10, -1}, 0.6, 0.6, 1.7, 0, {0, 0, 0}, 0.5));
  in.infrastructure.agents.push_back(
      agent(2, QuerySource::kInfrastructure, "Pedestrian", {10, 11, -1}, 0.6, 0.6, 1.7, 0, {0, 0, 0}, 0.5));
  // Cars 2 m apart along their length (4.5 m): inside the gate.
  in.vehicle.agents.push_back(car(3, QuerySource::kVehicle, {30, 0, -1}, {0, 0, 0}, 0.5));
  in.infrastructure.agents.push_back(car(4, QuerySource::kInfrastructure, {32, 0, -1}, {0, 0, 0}, 0.5));
  // A truck on top of a car: different class groups never pair.
  in.vehicle.agents.push_back(car(5, QuerySource::kVehicle, {50, 0, -1}, {0, 0, 0}, 0.5));
  in.infrastructure.agents.push_back(
      agent(6, QuerySource::kInfrastructure, "Truck", {50, 0, -1}, 8, 2.5, 3, 0, {0, 0, 0}, 0.5));
  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  EXPECT_EQ(out.counters.fused, 1);
  EXPECT_EQ(out.counters.vehicle_only, 2);
  EXPECT_EQ(out.counters.complemented, 2);
  EXPECT_EQ(out.agents[1].source, QuerySource::kFused);
  EXPECT_NEAR(out.agents[1].center.x(), 31.0, 1e-9);
}

TEST(QueryFusion, EgoOwnBoxIsDropped)
{
  FusionInput in = baseInput();
  in.infrastructure_to_vehicle = Eigen::Isometry3d::Identity();
  in.vehicle.stamp = in.transform_stamp = 9.9;
  in.infrastructure.stamp = in.fusion_time = 10.0;
  // The ego drives at 10 m/s: at the fusion time it is 1 m ahead of the vehicle_lidar origin
  // of the vehicle stamp, so the roadside's box of it sits at x = 1.2.
  in.ego_velocity = Eigen::Vector3d(10, 0, 0);
  in.infrastructure.agents.push_back(car(1, QuerySource::kInfrastructure, {1.2, 0.1, -1}, {10, 0, 0}, 0.9));
  // Just beyond the footprint (1 + 4.084 / 2 + 0.5 = 3.54 m): another car, kept.
  in.infrastructure.agents.push_back(car(2, QuerySource::kInfrastructure, {6.0, 0, -1}, {10, 0, 0}, 0.9));
  // A parked car seen from the moving ego: -10 m/s relative, still over ground.
  in.vehicle.agents.push_back(car(3, QuerySource::kVehicle, {20, 4, -1}, {-10, 0, 0}, 0.9));
  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kEgoDropped], 1);
  ASSERT_EQ(out.agents.size(), 2u);
  EXPECT_EQ(out.agents[0].track_id, 3);
  EXPECT_NEAR((out.agents[0].center - Eigen::Vector3d(20, 4, -1)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(out.agents[0].velocity.norm(), 0.0, 1e-9);
  EXPECT_NEAR(out.agents[1].center.x(), 6.0, 1e-9);

  // Without the ego's motion the box at 1.2 m is still within the footprint at the origin.
  in.ego_velocity.setZero();
  EXPECT_EQ(fusion.fuse(in).counters[FusionReason::kEgoDropped], 1);
  EXPECT_EQ(fusion.counters()[FusionReason::kEgoDropped], 2);
}

TEST(QueryFusion, StaleOrBrokenTransformSkipsTheInfrastructure)
{
  FusionInput in = baseInput();
  in.vehicle.agents.push_back(car(1, QuerySource::kVehicle, {19.5, 2, -1}, {5, 0, 0}, 0.6));
  in.infrastructure.agents.push_back(car(2, QuerySource::kInfrastructure, {0, 0, -1}, {0, 0, 0}, 0.6));
  perception::LaneQuery lane;
  lane.lane_id = "infra_only";
  lane.centerline.assign(perception::kLanePoints, Eigen::Vector3d::Zero());
  in.infrastructure.lanes.push_back(lane);
  // 0.3 s older than the vehicle sweep (limit 0.1 s).
  in.transform_stamp = in.vehicle.stamp - 0.3;
  QueryFusion fusion;
  FusedQueries out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kStaleTransform], 1);
  ASSERT_EQ(out.agents.size(), 1u);
  EXPECT_EQ(out.agents[0].source, QuerySource::kVehicle);
  EXPECT_NEAR(out.agents[0].center.x(), 20.0, 1e-9);
  EXPECT_TRUE(out.lanes.empty());

  in.transform_stamp = kNaN;
  EXPECT_EQ(fusion.fuse(in).counters[FusionReason::kStaleTransform], 1);

  in.transform_stamp = in.vehicle.stamp;
  in.infrastructure_to_vehicle.translation().x() = kNaN;
  out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kBadTransform], 1);
  EXPECT_EQ(out.agents.size(), 1u);

  // A scaled matrix is no rigid transform.
  in.infrastructure_to_vehicle = knownTransform();
  in.infrastructure_to_vehicle.linear() *= 1.1;
  EXPECT_EQ(fusion.fuse(in).counters[FusionReason::kBadTransform], 1);
  // Nor is a reflection.
  in.infrastructure_to_vehicle = knownTransform();
  in.infrastructure_to_vehicle.linear().col(2) *= -1.0;
  EXPECT_EQ(fusion.fuse(in).counters[FusionReason::kBadTransform], 1);

  // Within the limit the same input fuses the roadside in.
  in.infrastructure_to_vehicle = knownTransform();
  in.transform_stamp = in.vehicle.stamp + 0.05;
  out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kStaleTransform], 0);
  EXPECT_EQ(out.agents.size(), 2u);
  EXPECT_EQ(out.lanes.size(), 1u);
  EXPECT_EQ(fusion.counters()[FusionReason::kStaleTransform], 2);
  EXPECT_EQ(fusion.counters().calls, 6);
}

TEST(QueryFusion, NonFiniteBoxesAreSkippedAndCounted)
{
  FusionInput in = baseInput();
  in.vehicle.agents.push_back(car(1, QuerySource::kVehicle, {kNaN, 2, -1}, {5, 0, 0}, 0.6));
  in.vehicle.agents.push_back(car(2, QuerySource::kVehicle, {10, 2, -1}, {0, 0, 0}, 0.6));
  AgentQuery nan_yaw = car(3, QuerySource::kInfrastructure, {0, 0, -1}, {0, 0, 0}, 0.6);
  nan_yaw.yaw = std::numeric_limits<float>::quiet_NaN();
  in.infrastructure.agents.push_back(nan_yaw);
  AgentQuery nan_velocity = car(4, QuerySource::kInfrastructure, {5, 5, -1}, {kNaN, 0, 0}, 0.6);
  in.infrastructure.agents.push_back(nan_velocity);
  AgentQuery zero_size = car(5, QuerySource::kInfrastructure, {9, 9, -1}, {0, 0, 0}, 0.6);
  zero_size.width = 0.0f;
  in.infrastructure.agents.push_back(zero_size);
  // Finite, but 1e308 m/s over 0.05 s pushes a centre near the largest double past it.
  in.infrastructure.agents.push_back(car(7, QuerySource::kInfrastructure, {1.79e308, 0, -1}, {1e308, 0, 0}, 0.6));
  AgentQuery short_feature = car(6, QuerySource::kInfrastructure, {20, 20, -1}, {0, 0, 0}, 0.6);
  short_feature.feature.resize(3);
  in.infrastructure.agents.push_back(short_feature);
  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kInvalidVehicleAgent], 1);
  EXPECT_EQ(out.counters[FusionReason::kInvalidInfrastructureAgent], 4);
  EXPECT_EQ(out.counters[FusionReason::kBadFeatureLength], 1);
  ASSERT_EQ(out.agents.size(), 2u);
  for (const AgentQuery& q : out.agents)
  {
    EXPECT_TRUE(q.center.allFinite());
    for (float x : q.feature)
    {
      EXPECT_TRUE(std::isfinite(x));
    }
  }
  // The short feature's stand-in: zeros except the rewritten geometry.
  EXPECT_EQ(out.agents[1].feature[ff::kInfrastructure + af::kScore], 0.0f);
  EXPECT_NE(out.agents[1].feature[ff::kInfrastructure + af::kRange], 0.0f);
}

TEST(QueryFusion, EmptySidesAndBadStamps)
{
  QueryFusion fusion;
  FusionInput in = baseInput();
  FusedQueries out = fusion.fuse(in);
  EXPECT_TRUE(out.agents.empty());
  EXPECT_EQ(out.counters[FusionReason::kEmptyVehicle], 1);
  EXPECT_EQ(out.counters[FusionReason::kEmptyInfrastructure], 1);

  // Only the roadside: everything is complemented.
  in.infrastructure.agents.push_back(car(1, QuerySource::kInfrastructure, {0, 0, -1}, {0, 0, 0}, 0.6));
  out = fusion.fuse(in);
  ASSERT_EQ(out.agents.size(), 1u);
  EXPECT_EQ(out.agents[0].source, QuerySource::kInfrastructure);

  // Only the vehicle: its agents pass through.
  FusionInput vehicle_only = baseInput();
  vehicle_only.vehicle.agents.push_back(car(2, QuerySource::kVehicle, {10, 0, -1}, {0, 0, 0}, 0.6));
  out = fusion.fuse(vehicle_only);
  ASSERT_EQ(out.agents.size(), 1u);
  EXPECT_EQ(out.agents[0].source, QuerySource::kVehicle);
  EXPECT_EQ(out.counters[FusionReason::kEmptyInfrastructure], 1);

  in.vehicle.agents = vehicle_only.vehicle.agents;
  in.fusion_time = kNaN;
  out = fusion.fuse(in);
  EXPECT_TRUE(out.agents.empty());
  EXPECT_EQ(out.counters[FusionReason::kBadFusionTime], 1);

  in.fusion_time = 10.0;
  in.infrastructure.stamp = kNaN;
  out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kBadInfrastructureStamp], 1);
  ASSERT_EQ(out.agents.size(), 1u);
  EXPECT_EQ(out.agents[0].source, QuerySource::kVehicle);

  // The vehicle's queries 2 s late over V2X: not extrapolated that far (limit 1 s).
  in.infrastructure.stamp = 9.95;
  in.vehicle.stamp = in.transform_stamp = 8.0;
  out = fusion.fuse(in);
  EXPECT_EQ(out.counters[FusionReason::kVehicleTooOld], 1);
  ASSERT_EQ(out.agents.size(), 1u);
  EXPECT_EQ(out.agents[0].source, QuerySource::kInfrastructure);
  EXPECT_STREQ(fusionReasonName(FusionReason::kVehicleTooOld), "vehicle_too_old");
}

TEST(QueryFusion, LanesUnionDeduplicatedById)
{
  FusionInput in = baseInput();
  perception::LaneQuery a;
  a.lane_id = "a";
  a.centerline.assign(perception::kLanePoints, Eigen::Vector3d(1, 2, -1.5));
  in.vehicle.lanes.push_back(a);
  perception::LaneQuery a_infra = a;
  a_infra.centerline.assign(perception::kLanePoints, Eigen::Vector3d(100, 100, -5));
  perception::LaneQuery b;
  b.lane_id = "b";
  b.centerline.assign(perception::kLanePoints, Eigen::Vector3d(2, 3, -5));
  in.infrastructure.lanes = {a_infra, b};
  QueryFusion fusion;
  const FusedQueries out = fusion.fuse(in);
  ASSERT_EQ(out.lanes.size(), 2u);
  EXPECT_EQ(out.lanes[0].lane_id, "a");
  EXPECT_NEAR((out.lanes[0].centerline[0] - Eigen::Vector3d(1, 2, -1.5)).norm(), 0.0, 1e-12);
  EXPECT_EQ(out.lanes[1].lane_id, "b");
  // Infrastructure (2, 3, -5) -> vehicle (30 - 3, -10 + 2, -5).
  EXPECT_NEAR((out.lanes[1].centerline[0] - Eigen::Vector3d(27, -8, -5)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(out.lanes[1].feature[perception::lane_feature::kPoints], 0.27, 1e-6);
}

TEST(QueryFusion, RandomBadInputNeverThrowsAndOutputStaysFinite)
{
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_int_distribution<int> pick(0, 19);
  const double bad[] = {kNaN, std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  // One value in twenty is non-finite.
  auto value = [&](double scale) { return pick(rng) == 0 ? bad[pick(rng) % 3] : scale * u(rng); };
  const char* classes[] = {"Car", "Truck", "Pedestrian", "Cyclist", "Trafficcone", "bogus"};
  auto randomAgents = [&](QuerySource source)
  {
    std::vector<AgentQuery> agents(pick(rng));
    for (size_t k = 0; k < agents.size(); ++k)
    {
      agents[k] = agent(static_cast<int>(k), source, classes[pick(rng) % 6], {value(40), value(40), value(2)},
                        1 + std::abs(value(4)), 0.5 + std::abs(value(2)), 1 + std::abs(value(1)), value(M_PI),
                        {value(10), value(10), 0}, 0.5 + 0.5 * value(1));
      if (pick(rng) == 0)
      {
        agents[k].feature.resize(pick(rng));
      }
    }
    return agents;
  };
  QueryFusion fusion;
  for (int trial = 0; trial < 300; ++trial)
  {
    FusionInput in;
    in.vehicle.stamp = 10 + value(0.1);
    in.infrastructure.stamp = 10 + value(0.1);
    in.fusion_time = 10 + value(0.1);
    in.transform_stamp = 10 + value(0.1);
    in.ego_velocity = Eigen::Vector3d(value(10), value(1), 0);
    in.infrastructure_to_vehicle.linear() =
        Eigen::AngleAxisd(M_PI * u(rng), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    in.infrastructure_to_vehicle.translation() = Eigen::Vector3d(value(30), value(30), value(1));
    in.vehicle.agents = randomAgents(QuerySource::kVehicle);
    in.infrastructure.agents = randomAgents(QuerySource::kInfrastructure);
    FusedQueries out;
    ASSERT_NO_THROW(out = fusion.fuse(in)) << trial;
    EXPECT_EQ(static_cast<long>(out.agents.size()),
              out.counters.fused + out.counters.vehicle_only + out.counters.complemented);
    for (const AgentQuery& q : out.agents)
    {
      ASSERT_TRUE(q.center.allFinite() && q.velocity.allFinite() && std::isfinite(q.yaw) && std::isfinite(q.score))
          << trial;
      ASSERT_EQ(q.feature.size(), static_cast<size_t>(kFusedFeatureDim));
      for (float x : q.feature)
      {
        ASSERT_TRUE(std::isfinite(x)) << trial;
      }
    }
  }
  EXPECT_EQ(fusion.counters().calls, 300);
  EXPECT_GT(fusion.counters().fused + fusion.counters().complemented, 0);
}

}  // namespace
}  // namespace fusion
}  // namespace dh_vlm
