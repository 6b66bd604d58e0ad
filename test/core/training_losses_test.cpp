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
