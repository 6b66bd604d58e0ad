// Query projector, planner head (offset accumulation by hand) and activation head (shape,
// grid, padding, gradient).
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/model/activation_head.h"
#include "dh_vlm/model/planner_head.h"
#include "dh_vlm/model/query_projector.h"
#include "model_test_util.h"
#include <torch/nn/functional.h>

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
double gelu(double x)
{
  return 0.5 * x * (1.0 + std::erf(x / std::sqrt(2.0)));
}
void randomise(HeadWeights& w, uint64_t seed, double std)
{
  for (const auto& spec : w.specs())
    model_test::fillNormal(w.at(spec.name), seed++, std);
}
}  // namespace

TEST(ModelProjector, MatchesHandComputation)
{
  HeadWeights w;
  QueryProjector proj(QueryProjectorConfig{5, 7, 3}, w, "agent_projector");
  ASSERT_TRUE(w.contains("agent_projector.fc2.bias"));
  EXPECT_EQ(w.at("agent_projector.fc1.weight").sizes(), (std::vector<int64_t>{7, 5}));
  randomise(w, 40, 0.5);
  const torch::Tensor x = model_test::randn({2, 4, 5}, 41);  // any leading dims
  const torch::Tensor y = proj.forward(x);
  ASSERT_EQ(y.sizes(), (std::vector<int64_t>{2, 4, 3}));
  const auto& g = w.at("agent_projector.norm.weight");
  const auto& w1 = w.at("agent_projector.fc1.weight");
  const auto& b1 = w.at("agent_projector.fc1.bias");
  const auto& w2 = w.at("agent_projector.fc2.weight");
  const auto& b2 = w.at("agent_projector.fc2.bias");
  for (int64_t i = 0; i < 2; ++i)
    for (int64_t j = 0; j < 4; ++j)
    {
      double ms = 0;
      for (int64_t k = 0; k < 5; ++k)
        ms += std::pow(x[i][j][k].item<double>(), 2);
      const double inv = 1.0 / std::sqrt(ms / 5 + 1e-6);
      std::vector<double> h(7);
      for (int64_t o = 0; o < 7; ++o)
      {
        double s = b1[o].item<double>();
        for (int64_t k = 0; k < 5; ++k)
          s += w1[o][k].item<double>() * x[i][j][k].item<double>() * inv * g[k].item<double>();
        h[o] = gelu(s);
      }
      for (int64_t o = 0; o < 3; ++o)
      {
        double s = b2[o].item<double>();
        for (int64_t k = 0; k < 7; ++k)
          s += w2[o][k].item<double>() * h[k];
        EXPECT_NEAR(y[i][j][o].item<float>(), s, 1e-5);
      }
    }
  EXPECT_NE(errorOf([&] { proj.forward(torch::zeros({2, 4})); }).find("agent_projector: input"), std::string::npos);
  HeadWeights w2reg;
  EXPECT_NE(errorOf(
                [&] {
                  QueryProjector(QueryProjectorConfig{0, 0, 3}, w2reg, "lane_projector");
                })
                .find("lane_projector.in_dim"),
            std::string::npos);
}

TEST(ModelPlanner, WaypointsAccumulateTheRegressedOffsets)
{
  HeadWeights w;
  PlannerHead planner(PlannerConfig{6, 0, 10}, w);
  randomise(w, 50, 0.5);
  const torch::Tensor state = model_test::randn({3, 6}, 51);
  const PlannerOutput out = planner.forward(state);
  ASSERT_EQ(out.waypoints.sizes(), (std::vector<int64_t>{3, 10, 2}));
  // The offsets are the second Linear's output read as (x, y) per step...
  const torch::Tensor h = torch::gelu(torch::nn::functional::linear(
      state * torch::rsqrt(state.pow(2).mean(-1, true) + 1e-6) * w.at("planner.norm.weight"),
      w.at("planner.fc1.weight"), w.at("planner.fc1.bias")));
  const torch::Tensor raw = torch::nn::functional::linear(h, w.at("planner.fc2.weight"), w.at("planner.fc2.bias"));
  for (int64_t b = 0; b < 3; ++b)
  {
    double x = 0, y = 0;
    for (int64_t k = 0; k < 10; ++k)
    {
      EXPECT_NEAR(out.offsets[b][k][0].item<float>(), raw[b][2 * k].item<float>(), 1e-6);
      EXPECT_NEAR(out.offsets[b][k][1].item<float>(), raw[b][2 * k + 1].item<float>(), 1e-6);
      // ...and waypoint k is the running sum of the first k + 1 of them.
      x += raw[b][2 * k].item<double>();
      y += raw[b][2 * k + 1].item<double>();
      EXPECT_NEAR(out.waypoints[b][k][0].item<float>(), x, 1e-5);
      EXPECT_NEAR(out.waypoints[b][k][1].item<float>(), y, 1e-5);
    }
  }
  EXPECT_NE(errorOf([&] { planner.forward(torch::zeros({3, 5})); }).find("planner: state"), std::string::npos);
}

TEST(ModelActivation, GridShapeGradientAndPadding)
{
  ActivationConfig c;
  c.hidden = 8;  // 100 m x 100 m at 1 m, C = 8, 3 stages: coarse 13 x 13
  HeadWeights w;
  ActivationHead head(c, w);
  EXPECT_EQ(c.cellsX(), 100);
  EXPECT_EQ(c.coarseY(), 13);
  EXPECT_EQ(w.at("activation.fc.weight").sizes(), (std::vector<int64_t>{8 * 13 * 13, 8}));
  w.initRandom(3);
  w.setTrainable(".*", true);
  torch::Tensor latent = model_test::randn({2, 3, 8}, 60);
  torch::Tensor valid = torch::tensor({1, 1, 1, 1, 0, 0}).to(torch::kBool).view({2, 3});
  const torch::Tensor logits = head.forward(latent, valid);
  ASSERT_EQ(logits.sizes(), (std::vector<int64_t>{2, 100, 100}));
  EXPECT_TRUE(torch::isfinite(logits).all().item<bool>());
  EXPECT_GT(logits.std().item<float>(), 0.0f);  // not constant over the grid
  // Padding: row 1 is its first token alone.
  const torch::Tensor one = head.forward(latent[1].slice(0, 0, 1).unsqueeze(0), {});
  EXPECT_TRUE(torch::allclose(logits[1], one[0], 1e-5, 1e-5));
  // Trainable end to end: a BCE loss against a target grid reaches every weight.
  const torch::Tensor target = (model_test::randn({2, 100, 100}, 61) > 0).to(torch::kFloat32);
  torch::binary_cross_entropy_with_logits(logits, target).backward();
  for (const auto& spec : w.specs())
  {
    ASSERT_TRUE(w.at(spec.name).grad().defined()) << spec.name;
    EXPECT_GT(w.at(spec.name).grad().abs().sum().item<float>(), 0.0f) << spec.name;
  }
  // A grid not a multiple of 2^U (30 m x 20 m at 0.5 m) is cropped to exactly its cells.
  ActivationConfig small;
  small.hidden = 8;
  small.size_x_m = 30;
  small.size_y_m = 20;
  small.resolution_m = 0.5;
  small.channels = 4;
  HeadWeights w2;
  ActivationHead head2(small, w2);
  EXPECT_EQ(head2.forward(latent, {}).sizes(), (std::vector<int64_t>{2, 40, 60}));
  ActivationConfig bad = small;
  bad.resolution_m = 0.7;
  EXPECT_NE(errorOf([&] { bad.validate(); }).find("activation.size_x_m"), std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  head.forward(latent, torch::zeros({2, 3}, torch::kBool));
                })
                .find("no valid latent"),
            std::string::npos);
}
