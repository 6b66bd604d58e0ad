// Stage losses, the learning-rate schedule and the stage config against hand-computed values.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/training/losses.h"
#include "dh_vlm/training/train_config.h"

namespace dh_vlm
{
namespace training
{
namespace
{
TEST(LearningRate, WarmupThenCosineToTheFloor)
{
  StageConfig c;
  c.learning_rate = 1.0;
  c.min_lr_ratio = 0.1;
  c.warmup_steps = 4;
  c.steps = 14;
  EXPECT_DOUBLE_EQ(learningRateAt(c, 0), 0.25);
  EXPECT_DOUBLE_EQ(learningRateAt(c, 3), 1.0);
  EXPECT_DOUBLE_EQ(learningRateAt(c, 4), 1.0);                // cosine at progress 0
  EXPECT_NEAR(learningRateAt(c, 9), 0.1 + 0.9 * 0.5, 1e-12);  // progress 1/2
  EXPECT_NEAR(learningRateAt(c, 14), 0.1, 1e-12);             // the floor
  EXPECT_NEAR(learningRateAt(c, 100), 0.1, 1e-12);            // stays there
}

TEST(StageConfigFile, ReadsABlockOverTheDefaultsAndRefusesUnknownKeys)
{
  const auto dir = std::filesystem::temp_directory_path() / ("dh_vlm_train_cfg_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "t.yaml").string();
  std::ofstream(path) << "stage2: {learning_rate: 0.002, steps: 30, warmup_steps: 3}\n";
  const StageConfig c = loadStageConfig(path, 2);
  EXPECT_DOUBLE_EQ(c.learning_rate, 0.002);
  EXPECT_EQ(c.steps, 30);
  EXPECT_DOUBLE_EQ(c.weight_decay, 0.03);          // the paper's default
  const StageConfig d = loadStageConfig(path, 1);  // absent block: defaults
  EXPECT_EQ(d.steps, StageConfig().steps);
  std::ofstream(path) << "stage1: {learnin_rate: 0.1}\n";
  try
  {
    loadStageConfig(path, 1);
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("stage1.learnin_rate"), std::string::npos) << e.what();
  }
  std::ofstream(path) << "stage3: {warmup_steps: 50, steps: 10}\n";
  EXPECT_THROW(loadStageConfig(path, 3), Error);
  // Stage 1's per-type repetition: a mapping of counts >= 1, and only in stage 1.
  std::ofstream(path) << "stage1: {qa_repeat: {recommendation: 10, counting: 2}}\n"
                         "stage2: {qa_repeat: {recommendation: 2}}\n";
  const StageConfig r = loadStageConfig(path, 1);
  EXPECT_EQ(r.qa_repeat, (std::map<std::string, int64_t>{{"counting", 2}, {"recommendation", 10}}));
  EXPECT_THROW(loadStageConfig(path, 2), Error);
  std::ofstream(path) << "stage1: {qa_repeat: {recommendation: 0}}\n";
  try
  {
    loadStageConfig(path, 1);
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("stage1.qa_repeat.recommendation"), std::string::npos) << e.what();
  }
  std::ofstream(path) << "stage1: {qa_repeat: 3}\n";
  EXPECT_THROW(loadStageConfig(path, 1), Error);
  // The relevance weighting is stage 3's; the ego body any planning stage's.
  std::ofstream(path) << "stage3: {relevance_weight: 4, relevance_radius_m: 2.5, collision_ego_length_m: 4.084}\n"
                         "stage2: {relevance_weight: 4}\n";
  const StageConfig w = loadStageConfig(path, 3);
  EXPECT_DOUBLE_EQ(w.relevance_weight, 4.0);
  EXPECT_DOUBLE_EQ(w.relevance_radius_m, 2.5);
  EXPECT_DOUBLE_EQ(w.collision_ego_length_m, 4.084);
  EXPECT_THROW(loadStageConfig(path, 2), Error);
  std::ofstream(path) << "stage3: {relevance_radius_m: 0}\n";
  EXPECT_THROW(loadStageConfig(path, 3), Error);
  std::filesystem::remove_all(dir);
}

TEST(BoxSignedDistance, HandCases)
{
  // Box at the origin, 4 m long (x), 2 m wide (y).
  const torch::Tensor box = torch::tensor({0.0f, 0.0f, 4.0f, 2.0f, 0.0f});
  auto sdf = [&](float x, float y, const torch::Tensor& b) {
    return boxSignedDistance(torch::tensor({x, y}), b).item<double>();
  };
  EXPECT_NEAR(sdf(0, 0, box), -1.0, 1e-6);            // centre: 1 m to the long edge
  EXPECT_NEAR(sdf(3, 0, box), 1.0, 1e-6);             // 1 m past the front
  EXPECT_NEAR(sdf(3, 2, box), std::sqrt(2.0), 1e-6);  // off the corner (2, 1)
  EXPECT_NEAR(sdf(1.5, 0.2, box), -0.5, 1e-6);        // 0.5 m inside the front
  // The same box turned by 90 degrees and moved to (10, 5): its length now runs along y.
  const torch::Tensor turned = torch::tensor({10.0f, 5.0f, 4.0f, 2.0f, static_cast<float>(M_PI / 2)});
  EXPECT_NEAR(sdf(10, 8, turned), 1.0, 1e-5);
  EXPECT_NEAR(sdf(12, 5, turned), 1.0, 1e-5);
}

PlanningTargets oneSampleTargets()
{
  PlanningTargets t;
  t.xy = torch::zeros({1, 10, 2});
  t.valid = torch::ones({1, 10});
  for (int k = 0; k < 10; ++k)
    t.xy[0][k][0] = static_cast<float>(k + 1);  // 1 m per step along x
  t.agent_boxes = torch::zeros({1, 10, 1, 5});
  t.agent_mask = torch::zeros({1, 10, 1});
  t.occupancy = torch::zeros({1, 2, 2});
  t.roadside_only = torch::zeros({1, 2, 2});
  t.yaw = torch::zeros({1, 10});
  t.roadside_on_path = torch::zeros({1});
  return t;
}

TEST(PlanningLosses, WaypointL1IsMaskedMean)
{
  PlanningTargets t = oneSampleTargets();
  torch::Tensor planned = t.xy.clone();
  planned[0][0][0] += 2.0;  // step 1: 2 m off in x
  planned[0][9][1] += 4.0;  // step 10: 4 m off in y, but masked out below
  t.valid[0][9] = 0.0f;
  // 9 valid steps x 2 axes = 18 entries, total error 2.
  EXPECT_NEAR(waypointLoss(planned, t).item<double>(), 2.0 / 18.0, 1e-7);
}

TEST(PlanningLosses, CollisionHingeOnlyNearAgents)
{
  PlanningTargets t = oneSampleTargets();
  // A 2 x 2 box centred 1.5 m beside waypoint 3 (at (3, 0)): the waypoint is 0.5 m from it;
  // with ego half width 0.925 and margin 0.5 the hinge is 0.5 + 0.925 - 0.5 = 0.925 at that
  // step, the box far from every other waypoint (masked at other steps anyway).
  t.agent_boxes[0][2][0] = torch::tensor({3.0f, 1.5f, 2.0f, 2.0f, 0.0f});
  t.agent_mask[0][2][0] = 1.0f;
  const double loss = collisionLoss(t.xy, t, 0.925, 0.5).item<double>();
  EXPECT_NEAR(loss, 0.925 / 10.0, 1e-6);  // summed hinge over the 10 valid steps
  t.agent_boxes[0][2][0][1] = 5.0f;       // moved 4 m away: no penalty
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5).item<double>(), 0.0, 1e-9);
}

TEST(PlanningLosses, SampleWeightsMakeAWeightedMean)
{
  // Two samples: the first 1 m off in x at every step, the second 3 m; weights 1 and 3.
  PlanningTargets t = oneSampleTargets();
  t.xy = torch::cat({t.xy, t.xy}, 0);
  t.valid = torch::ones({2, 10});
  torch::Tensor planned = t.xy.clone();
  planned.select(0, 0).select(1, 0) += 1.0;
  planned.select(0, 1).select(1, 0) += 3.0;
  // Unweighted: (10 x 1 + 10 x 3) / 40 entries = 1; weighted: (10 + 3 x 30) / (2 x (10 + 30)).
  EXPECT_NEAR(waypointLoss(planned, t).item<double>(), 1.0, 1e-6);
  EXPECT_NEAR(waypointLoss(planned, t, torch::tensor({1.0f, 3.0f})).item<double>(), 100.0 / 80.0, 1e-6);
  // All-one weights are the unweighted loss.
  EXPECT_NEAR(waypointLoss(planned, t, torch::ones({2})).item<double>(), 1.0, 1e-6);
  // relevanceWeights: 1 + w on the flagged samples.
  t.roadside_on_path = torch::tensor({0.0f, 1.0f});
  EXPECT_TRUE(torch::equal(relevanceWeights(t, 4.0), torch::tensor({1.0f, 5.0f})));
}

TEST(PlanningLosses, CollisionWithTheEgoBodyReachesWhatThePointEgoMisses)
{
  PlanningTargets t = oneSampleTargets();
  // A 2 x 2 box 2.5 m ahead of waypoint 3 (at (3, 0)): 1.5 m from the waypoint, beyond the
  // point ego's reach (0.925 + 0.5 m), so no hinge.
  t.agent_boxes[0][2][0] = torch::tensor({5.5f, 0.0f, 2.0f, 2.0f, 0.0f});
  t.agent_mask[0][2][0] = 1.0f;
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5).item<double>(), 0.0, 1e-9);
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5, 1.85).item<double>(), 0.0, 1e-9);  // not longer than wide
  // A 4.084 m ego: ceil(4.084 / 1.85) = 3 discs at 0 and +-(2.042 - 0.925) = 1.117 m along the
  // heading (0 here); the front one is 1.5 - 1.117 = 0.383 m from the box, hinge
  // 0.5 + 0.925 - 0.383 = 1.042, over 10 valid steps.
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5, 4.084).item<double>(), (1.425 - 0.383) / 10.0, 1e-5);
  // Turned across (true heading 90 degrees at that step) the body reaches sideways instead: the
  // box ahead is clear again, a box beside it is hit by the same depth.
  t.yaw[0][2] = static_cast<float>(M_PI / 2);
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5, 4.084).item<double>(), 0.0, 1e-6);
  t.agent_boxes[0][2][0] = torch::tensor({3.0f, 2.5f, 2.0f, 2.0f, 0.0f});
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5, 4.084).item<double>(), (1.425 - 0.383) / 10.0, 1e-5);
  // A sample weight scales the sample's steps in sum and count alike: one sample, no change.
  EXPECT_NEAR(collisionLoss(t.xy, t, 0.925, 0.5, 4.084, torch::tensor({3.0f})).item<double>(), (1.425 - 0.383) / 10.0,
              1e-5);
}

TEST(PlanningLosses, RoadsideOnPathFindsHiddenAgentsWhereTheEgoWouldBe)
{
  // The ego drives at 2 m/s along x; its true path stops at (2, 0) from step 4 on.
  dataset::Sample s;
  s.ego.velocity = Eigen::Vector2d(2.0, 0.0);
  s.future.xy.clear();
  s.future.yaw.clear();
  s.future.valid.clear();
  for (int k = 0; k < 10; ++k)
  {
    s.future.xy.emplace_back(std::min(k + 1.0, 2.0), 0.0);
    s.future.yaw.push_back(0.0);
    s.future.valid.push_back(1);
  }
  dataset::GtAgent a;
  a.track_id = "7";
  a.seen_by = dataset::kSeenByInfrastructure;
  a.box.center = Eigen::Vector3d(6.0, 4.0, 0.0);
  a.box.l = 1.0;
  a.box.w = 1.0;
  s.agents.push_back(a);
  // Labelled now only: nothing known of where it goes.
  EXPECT_FALSE(roadsideOnPath(s, 10.0));
  // At step index 4 (2.5 s) it stands at (5, 0.5); at constant velocity the ego would be at (5, 0)
  // then, 0.5 m away; the true waypoint (2, 0) is 3.04 m away. The reach adds the half diagonal 0.707.
  dataset::GtAgent later = a;
  later.box.center = Eigen::Vector3d(5.0, 0.5, 0.0);
  s.future_agents[4].agents.push_back(later);
  EXPECT_FALSE(roadsideOnPath(s, 3.0));  // that step's labels are not valid
  s.future_agents[4].valid = 1;
  EXPECT_TRUE(roadsideOnPath(s, 0.1));
  EXPECT_FALSE(roadsideOnPath(s, 0.0));
  // Standing still, the ego would stay at the origin: only the true waypoint (2, 0) is near.
  s.ego.velocity = Eigen::Vector2d::Zero();
  EXPECT_FALSE(roadsideOnPath(s, 2.2));
  EXPECT_TRUE(roadsideOnPath(s, 2.4));
  s.future.valid[4] = 0;  // and not where the true waypoint is not valid
  EXPECT_FALSE(roadsideOnPath(s, 2.4));
  s.ego.velocity = Eigen::Vector2d(2.0, 0.0);
  // Seen by the vehicle too: the vehicle knows it, no flag; another track there does not count.
  s.agents[0].seen_by = dataset::kSeenByVehicle | dataset::kSeenByInfrastructure;
  EXPECT_FALSE(roadsideOnPath(s, 3.0));
  s.agents[0].seen_by = dataset::kSeenByInfrastructure;
  s.future_agents[4].agents[0].track_id = "8";
  EXPECT_FALSE(roadsideOnPath(s, 3.0));
}

TEST(PlanningLosses, ActivationBceWeightsOccupiedCells)
{
  PlanningTargets t = oneSampleTargets();
  t.occupancy[0][0][0] = 1.0f;
  const torch::Tensor logits = torch::zeros({1, 2, 2});
  // Every logit 0: each cell costs log 2; the occupied one pos_weight times that.
  EXPECT_NEAR(activationLoss(logits, t, 3.0).item<double>(), (3.0 + 3.0) * std::log(2.0) / 4.0, 1e-6);
  // The occupied cell is a roadside-only agent's: with roadside weight 2 it costs 3 x more.
  t.roadside_only[0][0][0] = 1.0f;
  EXPECT_NEAR(activationLoss(logits, t, 3.0).item<double>(), (3.0 + 3.0) * std::log(2.0) / 4.0, 1e-6);
  EXPECT_NEAR(activationLoss(logits, t, 3.0, 2.0).item<double>(), (3.0 * 3.0 + 3.0) * std::log(2.0) / 4.0, 1e-6);
}

TEST(LmLoss, CrossEntropyOfTheAnswerTokensOnly)
{
  // Batch 1, 4 positions, vocabulary 3; the answer (tokens 2, 1) starts at position 2, so the
  // logits at positions 1 and 2 predict it; positions 0 and 3 do not count.
  torch::Tensor logits = torch::zeros({1, 4, 3});
  logits[0][1] = torch::tensor({0.0f, 0.0f, 2.0f});
  logits[0][2] = torch::tensor({1.0f, 0.0f, 0.0f});
  logits[0][0] = torch::tensor({9.0f, -9.0f, 0.0f});
  int64_t tokens = 0, correct = 0;
  const double got = lmLoss(logits, {2}, {{2, 1}}, &tokens, &correct).item<double>();
  const double p1 = std::exp(2.0) / (2.0 + std::exp(2.0));  // token 2 at position 1
  const double p2 = 1.0 / (std::exp(1.0) + 2.0);            // token 1 at position 2
  EXPECT_NEAR(got, -(std::log(p1) + std::log(p2)) / 2.0, 1e-6);
  EXPECT_EQ(tokens, 2);
  EXPECT_EQ(correct, 1);                               // position 1's argmax is 2; position 2's is 0, not 1
  EXPECT_THROW(lmLoss(logits, {4}, {{2, 1}}), Error);  // runs past the logits
}

}  // namespace
}  // namespace training
}  // namespace dh_vlm
