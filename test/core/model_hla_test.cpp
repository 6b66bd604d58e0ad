// HLA (paper eq. 2-3) against a plain loop over layers and tokens; alpha; padding; taps; errors.
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/model/hla.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
struct Fixture
{
  HeadWeights weights;
  Hla hla;
  Fixture(int64_t hidden, std::vector<int64_t> layers, int64_t m)
      : hla(HlaConfig{LatentKind::kHla, 0, hidden, std::move(layers), m}, weights)
  {
    model_test::fillNormal(weights.at("hla.queries"), 11, 0.5);
    model_test::fillNormal(weights.at("hla.layer_logits"), 12, 1.0);
  }
};

// Eq. 2-3 written out element by element in double precision.
std::vector<double> reference(const torch::Tensor& states, const torch::Tensor& valid, const torch::Tensor& q,
                              const torch::Tensor& w, int64_t b, int64_t m)
{
  const int64_t S = states.size(1), T = states.size(2), H = states.size(3);
  auto x = states.accessor<float, 4>();
  auto qa = q.accessor<float, 2>();
  auto wa = w.accessor<float, 1>();
  auto va = valid.accessor<bool, 2>();
  double wsum = 0;
  for (int64_t s = 0; s < S; ++s)
    wsum += std::exp(double(wa[s]));
  std::vector<double> z(static_cast<size_t>(H), 0.0);
  for (int64_t s = 0; s < S; ++s)
  {
    const double alpha = std::exp(double(wa[s])) / wsum;
    std::vector<double> score(static_cast<size_t>(T));
    double denom = 0;
    for (int64_t t = 0; t < T; ++t)
    {
      if (!va[b][t])
        continue;
      double dot = 0;
      for (int64_t h = 0; h < H; ++h)
        dot += double(qa[m][h]) * double(x[b][s][t][h]);
      score[t] = std::exp(dot);
      denom += score[t];
    }
    for (int64_t t = 0; t < T; ++t)
    {
      if (!va[b][t])
        continue;
      for (int64_t h = 0; h < H; ++h)
        z[h] += alpha * score[t] / denom * double(x[b][s][t][h]);
    }
  }
  return z;
}
}  // namespace

TEST(ModelHla, MatchesPlainLoopWithPadding)
{
  Fixture f(16, {1, 3, 4}, 2);
  const torch::Tensor states = model_test::randn({3, 3, 7, 16}, 5);
  torch::Tensor valid = torch::ones({3, 7}, torch::kBool);
  valid[0].slice(0, 4).fill_(false);  // row 0: 4 tokens
  valid[2][0] = false;                // row 2: a hole at the start
  valid[2][5] = false;
  const HlaOutput out = f.hla.forward(states, valid);
  ASSERT_EQ(out.z.sizes(), (std::vector<int64_t>{3, 2, 16}));
  ASSERT_EQ(out.beta.sizes(), (std::vector<int64_t>{3, 3, 2, 7}));
  for (int64_t b = 0; b < 3; ++b)
    for (int64_t m = 0; m < 2; ++m)
    {
      const auto ref = reference(states, valid, f.weights.at("hla.queries"), f.weights.at("hla.layer_logits"), b, m);
      for (int64_t h = 0; h < 16; ++h)
        EXPECT_NEAR(out.z[b][m][h].item<float>(), ref[h], 1e-5) << "b " << b << " m " << m << " h " << h;
    }
}

TEST(ModelHla, AlphaIsSoftmaxOfLayerLogitsAndSumsToOne)
{
  Fixture f(8, {0, 2, 5, 6}, 1);
  const torch::Tensor alpha = f.hla.alpha();
  EXPECT_NEAR(alpha.sum().item<float>(), 1.0, 1e-6);
  const torch::Tensor w = f.weights.at("hla.layer_logits");
  double denom = 0;
  for (int64_t s = 0; s < 4; ++s)
    denom += std::exp(w[s].item<double>());
  for (int64_t s = 0; s < 4; ++s)
  {
    EXPECT_NEAR(alpha[s].item<float>(), std::exp(w[s].item<double>()) / denom, 1e-6);
    EXPECT_GT(alpha[s].item<float>(), 0.0f);
  }
  // beta sums to one over the valid tokens, per layer and latent.
  const HlaOutput out =
      f.hla.forward(model_test::randn({2, 4, 5, 8}, 3),
                    torch::tensor({1, 1, 0, 1, 0}).to(torch::kBool).view({1, 5}).expand({2, 5}).contiguous());
  EXPECT_TRUE(torch::allclose(out.beta.sum(-1), torch::ones({2, 4, 1})));
}

TEST(ModelHla, PaddingIsNeverPooled)
{
  Fixture f(8, {0, 1}, 3);
  torch::Tensor states = model_test::randn({2, 2, 6, 8}, 9);
  torch::Tensor valid = torch::ones({2, 6}, torch::kBool);
  valid[0].slice(0, 3).fill_(false);
  valid[1][1] = false;
  const torch::Tensor z0 = f.hla.forward(states, valid).z;
  // Garbage (huge values, Inf, NaN) at the padded positions must change nothing, bit for bit.
  torch::Tensor dirty = states.clone();
  dirty.index_put_({0, torch::indexing::Slice(), torch::indexing::Slice(3, 6)}, 1e30);
  dirty.index_put_({1, 0, 1}, std::numeric_limits<float>::quiet_NaN());
  dirty.index_put_({1, 1, 1}, std::numeric_limits<float>::infinity());
  const HlaOutput out = f.hla.forward(dirty, valid);
  EXPECT_TRUE(torch::equal(out.z, z0));
  EXPECT_EQ(out.beta.index({0, torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(3, 6)})
                .abs()
                .sum()
                .item<float>(),
            0.0f);
  // Nor does it reach the gradient.
  torch::Tensor x = dirty.clone().requires_grad_(true);
  f.weights.setTrainable(".*", true);
  f.hla.forward(x, valid).z.sum().backward();
  EXPECT_TRUE(torch::isfinite(x.grad()).all().item<bool>());
  EXPECT_EQ(x.grad().index({0, torch::indexing::Slice(), torch::indexing::Slice(3, 6)}).abs().sum().item<float>(),
            0.0f);
  EXPECT_TRUE(torch::isfinite(f.weights.at("hla.queries").grad()).all().item<bool>());
  EXPECT_GT(f.weights.at("hla.layer_logits").grad().abs().sum().item<float>(), 0.0f);
}

TEST(ModelHla, DefaultInitIsMeanOfValidTokensAveragedOverLayers)
{
  HeadWeights weights;
  Hla hla(HlaConfig{LatentKind::kHla, 0, 4, {2, 7}, 1}, weights);  // q = 0, w = 0
  const torch::Tensor states = model_test::randn({1, 2, 5, 4}, 2);
  torch::Tensor valid = torch::tensor({1, 0, 1, 1, 0}).to(torch::kBool).view({1, 5});
  const torch::Tensor z = hla.forward(states, valid).z;
  const torch::Tensor keep = torch::tensor({0, 2, 3});
  const torch::Tensor expect = states.index_select(2, keep).mean(2).mean(1);  // [1, 4]
  EXPECT_TRUE(torch::allclose(z[0][0], expect[0], 1e-6, 1e-6));
}

// M > 1 equal queries would pool one vector and get one gradient forever; the default init
// must make them differ (and stay small: every latent starts near the mean).
TEST(ModelHla, DefaultInitOfSeveralLatentsBreaksTheSymmetry)
{
  HeadWeights weights;
  Hla hla(HlaConfig{LatentKind::kHla, 0, 16, {0, 1}, 3}, weights);
  const torch::Tensor q = hla.queries();  // [3, 16]
  EXPECT_LT(q.abs().max().item<float>(), 0.2f);
  for (int64_t a = 0; a < 3; ++a)
    for (int64_t b = a + 1; b < 3; ++b)
      EXPECT_GT((q[a] - q[b]).abs().max().item<float>(), 1e-3f) << a << " " << b;

  const torch::Tensor states = model_test::randn({1, 2, 6, 16}, 3);
  const torch::Tensor z = hla.forward(states, torch::Tensor()).z;  // [1, 3, 16]
  const torch::Tensor mean = states.mean(2).mean(1);               // [1, 16]
  for (int64_t m = 0; m < 3; ++m)
    EXPECT_LT((z[0][m] - mean[0]).abs().max().item<float>(), 0.5f) << m;
  EXPECT_GT((z[0][0] - z[0][1]).abs().max().item<float>(), 1e-4f);
}

TEST(ModelHla, TapsOverloadPicksTheLayerSet)
{
  Fixture f(8, {1, 3}, 1);
  const torch::Tensor states = model_test::randn({1, 2, 4, 8}, 4);
  std::map<int64_t, torch::Tensor> taps{{0, model_test::randn({1, 4, 8}, 5)},
                                        {1, states.select(1, 0)},
                                        {3, states.select(1, 1)},
                                        {5, model_test::randn({1, 4, 8}, 6)}};
  EXPECT_TRUE(torch::allclose(f.hla.forward(taps, {}).z, f.hla.forward(states, {}).z));
  taps.erase(3);
  EXPECT_NE(errorOf([&] { f.hla.forward(taps, {}); }).find("layer 3"), std::string::npos);
}

TEST(ModelHla, AcceptsEngineStatesInBfloat16)
{
  Fixture f(8, {0, 1}, 1);
  const torch::Tensor states = model_test::randn({1, 2, 4, 8}, 4).to(torch::kBFloat16);
  const torch::Tensor z = f.hla.forward(states, {}).z;
  EXPECT_EQ(z.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(torch::equal(z, f.hla.forward(states.to(torch::kFloat32), {}).z));
  EXPECT_NE(errorOf([&] { f.hla.forward(states.to(torch::kLong), {}); }).find("float32, bfloat16 or float16"),
            std::string::npos);
}

TEST(ModelHla, RejectsBadConfigAndInputs)
{
  HeadWeights w;
  EXPECT_NE(errorOf([&] { Hla(HlaConfig{LatentKind::kHla, 0, 8, {}, 1}, w); }).find("hla.layers"), std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  Hla(HlaConfig{LatentKind::kHla, 0, 8, {3, 2}, 1}, w);
                })
                .find("strictly increasing"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  Hla(HlaConfig{LatentKind::kHla, 0, 8, {1}, 0}, w);
                })
                .find("hla.num_latents"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [] {
                  HlaConfig{LatentKind::kHla, 0, 8, {1, 12}, 1}.validate(12);
                })
                .find("outside 0..11"),
            std::string::npos);
  Fixture f(8, {1, 2}, 1);
  EXPECT_NE(errorOf(
                [&] {
                  f.hla.forward(model_test::randn({1, 3, 4, 8}, 1), {});
                })
                .find("hla: states"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.hla.forward(model_test::randn({1, 2, 4, 8}, 1), torch::zeros({1, 4}, torch::kBool));
                })
                .find("no valid token"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.hla.forward(model_test::randn({1, 2, 4, 8}, 1), torch::ones({1, 3}, torch::kBool));
                })
                .find("hla: valid"),
            std::string::npos);
}
