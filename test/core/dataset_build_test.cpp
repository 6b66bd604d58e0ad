// Sample building on a small generated SPD set: one sample per cooperative pair, each side's
// label queries against its own labels, the infrastructure sweep (latest at or before the
// vehicle's) and the 5:1 schedule, the planning label and agent masks, ground-truth future
// boxes against an independent transform of the labels, the occupancy of every agent, the
// scenario family, determinism, the perception front end and errors.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/geometry.h"
#include "dh_vlm/sim/synthesize.h"

#include <gtest/gtest.h>

#include <unistd.h>
#include <filesystem>
#include <fstream>

namespace dh_vlm
{
namespace dataset
{
namespace
{
std::string tmp(const std::string& name)
{
  return (std::filesystem::temp_directory_path() / ("dh_vlm_build_" + name + "_" + std::to_string(::getpid())))
      .string();
}

constexpr int kFrames = 40;

std::vector<char> fileBytes(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

class BuildTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    root_ = tmp("spd");
    std::filesystem::remove_all(root_);
    sim::SynthesisOptions so;
    so.out_dir = root_;
    so.sequences = 2;  // occluded_pedestrian, unprotected_left
    so.frames = kFrames;
    so.seed = 11;
    so.threads = false;
    sim::synthesizeSpd(so);
    out_ = tmp("samples");
    std::filesystem::remove_all(out_);
    BuildOptions o;
    o.root = root_;
    o.out_dir = out_;
    o.queries = QueryMode::kLabels;
    summary_ = buildDataset(o);
  }
  static void TearDownTestSuite()
  {
    std::filesystem::remove_all(root_);
    std::filesystem::remove_all(out_);
  }
  static std::string root_;
  static std::string out_;
  static BuildSummary summary_;
};
std::string BuildTest::root_;
std::string BuildTest::out_;
BuildSummary BuildTest::summary_;

TEST_F(BuildTest, OneSamplePerCooperativePairWithTheFamily)
{
  const data::SpdDataset ds(root_);
  const SampleSet set(out_);
  EXPECT_EQ(set.header().num_samples, ds.cooperativePairs().size());
  EXPECT_EQ(summary_.samples, ds.cooperativePairs().size());
  EXPECT_EQ(set.header().queries, "labels");
  ASSERT_EQ(set.header().sequences.size(), 2u);
  EXPECT_EQ(set.header().sequences[0].scenario, "occluded_pedestrian");
  EXPECT_EQ(set.header().sequences[1].scenario, "unprotected_left");
  EXPECT_EQ(set.header().sequences[0].control, "signal");
  for (std::size_t i = 0; i < 2; ++i)
  {
    const auto samples = set.readSequence(i);
    EXPECT_EQ(samples.size(), static_cast<std::size_t>(kFrames));
    for (std::size_t k = 0; k < samples.size(); ++k)
    {
      EXPECT_EQ(samples[k].vehicle_frame_index, static_cast<int>(k));
      EXPECT_EQ(samples[k].scenario, set.header().sequences[i].scenario);
    }
  }
  EXPECT_TRUE(std::filesystem::exists(out_ + "/maps/synthetic_crossing_0000.json"));
}

TEST_F(BuildTest, InfrastructureSweepIsTheLatestAtOrBeforeAndTheScheduleIsFiveToOne)
{
  const data::SpdDataset ds(root_);
  const SampleSet set(out_);
  int with_infra = 0;
  for (std::size_t i = 0; i < set.header().sequences.size(); ++i)
  {
    const SequenceInfo& info = set.header().sequences[i];
    const data::SpdSequence& seq = ds.sequence(info.sequence_id);
    ASSERT_EQ(info.infrastructure_frames.size(), seq.infrastructure_frames.size());
    for (const Sample& s : set.readSequence(i))
    {
      // Independent search over the reader's frames.
      int want = -1;
      for (std::size_t j = 0; j < seq.infrastructure_frames.size(); ++j)
      {
        const auto& f = ds.infrastructureFrames()[seq.infrastructure_frames[j]];
        if (f.pointcloud_timestamp_us * 1e-6 <= s.vehicle_stamp + 1e-9)
          want = static_cast<int>(j);
      }
      ASSERT_EQ(s.infrastructure_frame_index, want) << s.vehicle_frame;
      if (want < 0)
      {
        EXPECT_TRUE(s.infrastructure.agents.empty());
        continue;
      }
      ++with_infra;
      EXPECT_EQ(s.infrastructure_frame, info.infrastructure_frames[want].frame_id);
      EXPECT_LE(s.infrastructure_stamp, s.vehicle_stamp);
      EXPECT_LT(s.vehicle_stamp - s.infrastructure_stamp, 0.11);
      const GuidanceSlot g = scheduledGuidance(s, info, 5);
      EXPECT_EQ(g.infrastructure_frame_index % 5, 0);
      EXPECT_LE(g.infrastructure_frame_index, want);
      EXPECT_GT(g.infrastructure_frame_index, want - 5);
      EXPECT_GE(g.age_s, 0.0);
      EXPECT_LT(g.age_s, 0.5 + 0.02);
    }
  }
  EXPECT_GT(with_infra, kFrames);
}

TEST_F(BuildTest, LabelQueriesHoldEachSidesOwnLabels)
{
  const data::SpdDataset ds(root_);
  const SampleSet set(out_);
  const auto samples = set.readSequence(0);
  namespace af = perception::agent_feature;
  int checked = 0;
  int queries = 0;
  int with_points = 0;
  for (const Sample& s : samples)
  {
    const auto veh_labels = ds.loadVehicleLidarLabels(ds.vehicleFrame(s.vehicle_frame));
    ASSERT_EQ(s.vehicle.agents.size(), veh_labels.size());
    for (std::size_t i = 0; i < veh_labels.size(); ++i)
    {
      const auto& q = s.vehicle.agents[i];
      EXPECT_EQ(q.category, data::objectClassName(veh_labels[i].type));
      EXPECT_EQ(q.center, veh_labels[i].box.center);
      EXPECT_EQ(q.source, perception::QuerySource::kVehicle);
      ASSERT_EQ(q.feature.size(), static_cast<std::size_t>(perception::kAgentFeatureDim));
      EXPECT_FLOAT_EQ(q.feature[af::kCenter], static_cast<float>(veh_labels[i].box.center.x() / 100.0));
      EXPECT_EQ(q.feature[af::kClassProbs + perception::classIndex(veh_labels[i].type)], 1.0f);
      EXPECT_EQ(q.feature[af::kSource + 0], 1.0f);
      with_points += q.feature[af::kLogPoints] > 0.0f ? 1 : 0;
      ++queries;
    }
    if (s.infrastructure_frame_index >= 0)
    {
      const auto inf_labels = ds.loadInfrastructureLidarLabels(ds.infrastructureFrame(s.infrastructure_frame));
      ASSERT_EQ(s.infrastructure.agents.size(), inf_labels.size());
      for (std::size_t i = 0; i < inf_labels.size(); ++i)
        EXPECT_EQ(s.infrastructure.agents[i].center, inf_labels[i].box.center);
    }
    // Ground truth: the cooperative labels, hidden ones marked as the roadside's only.
    const auto coop = ds.loadCooperativeLabels(*ds.pairOfVehicleFrame(s.vehicle_frame));
    ASSERT_EQ(s.agents.size(), coop.size());
    for (std::size_t i = 0; i < coop.size(); ++i)
    {
      EXPECT_EQ(s.agents[i].track_id, coop[i].track_id);
      const std::uint8_t want = coop[i].cooperative.from_side == "inf"   ? kSeenByInfrastructure
                                : coop[i].cooperative.from_side == "veh" ? kSeenByVehicle
                                                                         : (kSeenByVehicle | kSeenByInfrastructure);
      EXPECT_EQ(s.agents[i].seen_by, want);
    }
    // Fused queries: every vehicle agent stays (fused or vehicle only); the ego is not among them.
    EXPECT_GE(s.fused.agents.size(), s.vehicle.agents.size());
    for (const auto& a : s.fused.agents)
      EXPECT_FALSE(std::abs(a.center.x()) < 1.0 && std::abs(a.center.y()) < 0.5) << "the ego's own box";
    EXPECT_FALSE(s.vehicle.lanes.empty());
    ++checked;
  }
  EXPECT_EQ(checked, kFrames);
  // A label needs 3 returns on the object; the surface points of most lie inside its box.
  EXPECT_GT(with_points, queries * 9 / 10);
  EXPECT_GT(summary_.hidden_agents, 0.0);  // the family hides someone from the ego
}

TEST_F(BuildTest, PlanningLabelMasksAndFutureAgentsMatchAnIndependentTransform)
{
  const data::SpdDataset ds(root_);
  const SampleSet set(out_);
  const std::string id = set.header().sequences[1].sequence_id;
  const auto samples = set.readSequence(1);
  const auto poses = ds.vehiclePoses(id);
  const auto futures = ds.egoFutures(id);
  const auto& seq = ds.sequence(id);
  for (std::size_t k = 0; k < samples.size(); ++k)
  {
    const Sample& s = samples[k];
    EXPECT_EQ(s.future.xy, futures[k].xy);
    EXPECT_EQ(s.future.valid, futures[k].valid);
    EXPECT_EQ(s.future.command, futures[k].command);
    for (int step = 1; step <= kFutureSteps; ++step)
    {
      // Every frame is labelled, so agents and waypoints share one mask; at 10 Hz step j lies
      // 5 j frames ahead (frame kFrames - 1 is the last; near it the 0.1 s tolerance may take it).
      EXPECT_EQ(s.future_agents[step - 1].valid, s.future.valid[step - 1]) << k << " step " << step;
      const std::size_t ahead = k + 5 * static_cast<std::size_t>(step);
      if (ahead + 2 <= kFrames)
      {
        EXPECT_TRUE(s.future.valid[step - 1]) << k << " step " << step;
      }
      if (ahead >= kFrames + 1)
      {
        EXPECT_FALSE(s.future.valid[step - 1]) << k << " step " << step;
      }
    }
  }
  // Frame 10, step 2 is frame 20's labels moved into frame 10: check every box.
  const Sample& s = samples[10];
  const auto& fa = s.future_agents[1];
  ASSERT_TRUE(fa.valid);
  const auto& vf20 = ds.vehicleFrames()[seq.vehicle_frames[20]];
  const auto labels20 = ds.loadCooperativeLabels(*ds.pairOfVehicleFrame(vf20.frame_id));
  ASSERT_EQ(fa.agents.size(), labels20.size());
  const Eigen::Isometry3d t = poses[10].lidar_to_world.inverse() * poses[20].lidar_to_world;
  for (std::size_t i = 0; i < labels20.size(); ++i)
  {
    const Eigen::Vector3d want = t * labels20[i].box.center;
    EXPECT_NEAR((fa.agents[i].box.center - want).norm(), 0.0, 1e-9);
    EXPECT_EQ(fa.agents[i].track_id, labels20[i].track_id);
  }
  // Ego state: speed against the backward pose difference into frame 10 (nothing after it).
  const double dt = (poses[10].timestamp_us - poses[9].timestamp_us) * 1e-6;
  const double v =
      (poses[10].lidar_to_world.translation() - poses[9].lidar_to_world.translation()).head<2>().norm() / dt;
  EXPECT_NEAR(s.ego.speed, v, 1e-9);
}

TEST_F(BuildTest, EveryAgentOccupiesItsCellsAndNothingElseIsOccupied)
{
  const SampleSet set(out_);
  const auto samples = set.readSequence(0);
  const BevGridConfig& g = set.header().occupancy;
  EXPECT_EQ(g.width, 100);
  EXPECT_EQ(g.resolution, 1.0);
  int agents_inside = 0;
  for (const Sample& s : {samples[0], samples[kFrames / 2], samples[kFrames - 1]})
  {
    ASSERT_EQ(s.occupancy.cells.size(), 10000u);
    for (const GtAgent& a : s.agents)
    {
      const int ix = static_cast<int>(std::floor((a.box.center.x() - g.x_min) / g.resolution));
      const int iy = static_cast<int>(std::floor((a.box.center.y() - g.y_min) / g.resolution));
      if (ix >= 0 && ix < g.width && iy >= 0 && iy < g.height)
      {
        EXPECT_TRUE(s.occupancy.at(ix, iy)) << a.track_id;
        ++agents_inside;
      }
    }
    // Every occupied cell is within half a cell diagonal plus the box of some agent.
    for (int iy = 0; iy < g.height; ++iy)
      for (int ix = 0; ix < g.width; ++ix)
      {
        if (!s.occupancy.at(ix, iy))
          continue;
        const Eigen::Vector2d c(g.x_min + (ix + 0.5) * g.resolution, g.y_min + (iy + 0.5) * g.resolution);
        bool near = false;
        for (const GtAgent& a : s.agents)
          near = near || (c - a.box.center.head<2>()).norm() <= 0.5 * std::hypot(a.box.l, a.box.w) + 0.71;
        EXPECT_TRUE(near) << ix << " " << iy;
      }
  }
  EXPECT_GT(agents_inside, 5);
}

TEST_F(BuildTest, EqualInputGivesEqualBytes)
{
  const std::string again = tmp("again");
  std::filesystem::remove_all(again);
  // One sequence again (the split's val part), compared byte for byte.
  const data::SpdDataset ds(root_);
  const std::string id = ds.loadSplit()->cooperative_split.val.at(0);
  BuildOptions o;
  o.root = root_;
  o.out_dir = again;
  o.queries = QueryMode::kLabels;
  o.split = "val";
  buildDataset(o);
  const std::string f = "/samples/" + id + ".bin";
  EXPECT_EQ(fileBytes(out_ + f), fileBytes(again + f)) << f;
  EXPECT_FALSE(fileBytes(again + f).empty());
  std::filesystem::remove_all(again);
}

TEST_F(BuildTest, SplitAndPerceptionMode)
{
  const data::SpdDataset ds(root_);
  const auto split = ds.loadSplit();
  ASSERT_TRUE(split);
  const std::string dir = tmp("perception");
  std::filesystem::remove_all(dir);
  BuildOptions o;
  o.root = root_;
  o.out_dir = dir;
  o.split = split->cooperative_split.train.empty() ? "val" : "train";
  o.queries = QueryMode::kPerception;
  o.max_samples_per_sequence = 8;
  const BuildSummary sum = buildDataset(o);
  const SampleSet set(dir);
  const auto& ids = o.split == "train" ? split->cooperative_split.train : split->cooperative_split.val;
  ASSERT_EQ(set.header().sequences.size(), ids.size());
  EXPECT_EQ(set.header().queries, "perception");
  EXPECT_EQ(sum.samples, 8 * ids.size());
  // The tracker confirms after 3 hits: by the 8th frame the vehicle side reports tracks,
  // whose features have the detector's (non-one-hot) class scores and point counts.
  const auto samples = set.readSequence(0);
  std::size_t agents = 0;
  for (const auto& s : samples)
  {
    agents += s.vehicle.agents.size() + s.infrastructure.agents.size();
    for (const auto& a : s.vehicle.agents)
      EXPECT_EQ(a.source, perception::QuerySource::kVehicle);
  }
  EXPECT_GT(agents, 0u);
  std::filesystem::remove_all(dir);
}

TEST(BuildErrors, BadRootSplitAndMode)
{
  BuildOptions o;
  o.root = "/nonexistent/spd";
  o.out_dir = tmp("bad");
  EXPECT_THROW(buildDataset(o), Error);
  EXPECT_THROW(parseQueryMode("lidar"), Error);
  EXPECT_EQ(parseQueryMode("perception"), QueryMode::kPerception);
}

TEST(EgoState, BackwardDifferencesOfConstantAccelerationAndTurnRate)
{
  // x = 0.5 a t^2 + v0 t along a heading turning at w: a = 2, v0 = 5, w = 0.1, 10 Hz.
  std::vector<data::TimedPose> poses;
  const double dt = 0.1;
  for (int i = 0; i <= 4; ++i)
  {
    const double t = i * dt;
    data::TimedPose tp;
    tp.timestamp_us = static_cast<std::int64_t>(std::llround(t * 1e6));
    // Straight line for the speed, heading turning for the yaw rate (the two are independent here).
    tp.lidar_to_world =
        Eigen::Translation3d(5 * t + t * t, 0, 0) * Eigen::AngleAxisd(0.1 * t, Eigen::Vector3d::UnitZ());
    poses.push_back(tp);
  }
  // Backward differences only (nothing after pose k may be read), computed by hand from
  // x(t) = 5 t + t^2 (steps of 0.1 s):
  //   speed at t = 0.2 over [0.1, 0.2]: (x(0.2) - x(0.1)) / 0.1 = (1.04 - 0.51) / 0.1 = 5.3
  //   speed at t = 0.1 over [0, 0.1]: 0.51 / 0.1 = 5.1, so acceleration (5.3 - 5.1) / 0.1 = 2
  //   yaw rate (0.02 - 0.01) / 0.1 = 0.1.
  const EgoState e = egoStateAt(poses, 2);
  EXPECT_NEAR(e.velocity.x() * std::cos(0.02) - e.velocity.y() * std::sin(0.02), 5.3, 1e-9);
  EXPECT_NEAR(e.speed, 5.3, 1e-9);
  EXPECT_NEAR(e.acceleration, 2.0, 1e-9);
  EXPECT_NEAR(e.yaw_rate, 0.1, 1e-9);
  // Moving pose k + 1 changes nothing at k: the state does not look ahead.
  std::vector<data::TimedPose> moved = poses;
  moved[3].lidar_to_world = Eigen::Translation3d(100, -7, 0) * Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitZ());
  const EgoState m = egoStateAt(moved, 2);
  EXPECT_EQ(m.speed, e.speed);
  EXPECT_EQ(m.acceleration, e.acceleration);
  EXPECT_EQ(m.yaw_rate, e.yaw_rate);
  // First pose: nothing known yet; second: speed and yaw rate, no acceleration.
  EXPECT_EQ(egoStateAt(poses, 0).speed, 0.0);
  EXPECT_NEAR(egoStateAt(poses, 1).speed, 5.1, 1e-9);
  EXPECT_EQ(egoStateAt(poses, 1).acceleration, 0.0);
  EXPECT_EQ(egoStateAt({poses[0]}, 0).speed, 0.0);
}

TEST(LabelQueries, VelocityAgeAndHitsFollowTheTrack)
{
  LabelQuerySource src(perception::QuerySource::kInfrastructure);
  data::Label l;
  l.track_id = "5";
  l.type = data::ObjectClass::kPedestrian;
  l.box.center = {10, 2, -1};
  l.box.l = l.box.w = 0.6;
  l.box.h = 1.7;
  auto q = src.update(1.0, {l}, nullptr);
  ASSERT_EQ(q.size(), 1u);
  EXPECT_EQ(q[0].velocity, Eigen::Vector3d::Zero());
  l.box.center = {10, 2.3, -1};
  q = src.update(1.2, {l}, nullptr);
  ASSERT_EQ(q.size(), 1u);
  EXPECT_NEAR(q[0].velocity.y(), 1.5, 1e-9);
  namespace af = perception::agent_feature;
  EXPECT_FLOAT_EQ(q[0].feature[af::kHits], 2.0f / 20.0f);
  EXPECT_FLOAT_EQ(q[0].feature[af::kAge], 0.02f);
  EXPECT_EQ(q[0].feature[af::kSource + 1], 1.0f);
  // A gap (the label missing in one sweep) restarts the history: no velocity, one hit.
  src.update(1.3, {}, nullptr);
  q = src.update(1.4, {l}, nullptr);
  EXPECT_EQ(q[0].velocity, Eigen::Vector3d::Zero());
  EXPECT_FLOAT_EQ(q[0].feature[af::kHits], 1.0f / 20.0f);
  // Point statistics: 4 points in the box, two in one 0.3 m voxel.
  data::PointCloud cloud;
  // Box z in [-1.85, -0.15]; (10, 2.3, 0) is above it, (20, 0, 0) far away.
  cloud.points = {{10, 2.3f, -1.5f}, {10.01f, 2.31f, -1.49f}, {10.2f, 2.1f, -0.5f},
                  {10, 2.3f, -0.2f}, {10, 2.3f, 0.0f},        {20, 0, 0}};
  cloud.intensity.assign(cloud.points.size(), 0.0f);
  const BoxPointStats st = boxPointStats(cloud, l.box, 0.3);
  EXPECT_EQ(st.num_points, 3);
  // Heights above the bottom (-1.85): 0.35, 1.35, 1.65.
  const double mean = (0.35 + 1.35 + 1.65) / 3;
  EXPECT_NEAR(st.height_mean, mean, 1e-5);
  const double var =
      ((0.35 - mean) * (0.35 - mean) + (1.35 - mean) * (1.35 - mean) + (1.65 - mean) * (1.65 - mean)) / 3;
  EXPECT_NEAR(st.height_std, std::sqrt(var), 1e-5);
  EXPECT_EQ(boxPointStats(cloud, l.box, 0.0).num_points, 4);  // no voxel grid: the duplicate counts
}

}  // namespace
}  // namespace dataset
}  // namespace dh_vlm
