// Temporal aggregator G (eq. 4) against a hand computation with 1..k entries and gaps, and
// the run-state window (eviction by count and age, resets).
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/model/temporal_aggregator.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
struct Fixture
{
  HeadWeights weights;
  TemporalAggregator g;
  explicit Fixture(int64_t hidden) : g(TemporalConfig{hidden, 5, 10}, weights)
  {
    model_test::fillNormal(weights.at("temporal.content_query"), 21, 1.0);
    model_test::fillNormal(weights.at("temporal.age_bias"), 22, 1.0);
  }
};

// s = g.z / sqrt(H) + c[age]; softmax over the entries; weighted sum. Double precision.
std::vector<double> reference(const torch::Tensor& entries, const std::vector<int64_t>& ages, const torch::Tensor& g,
                              const torch::Tensor& c, int64_t m)
{
  const int64_t K = entries.size(0), H = entries.size(2);
  std::vector<double> s(static_cast<size_t>(K));
  double mx = -1e300;
  for (int64_t k = 0; k < K; ++k)
  {
    double dot = 0;
    for (int64_t h = 0; h < H; ++h)
      dot += g[h].item<double>() * entries[k][m][h].item<double>();
    s[k] = dot / std::sqrt(double(H)) + c[ages[k]].item<double>();
    mx = std::max(mx, s[k]);
  }
  double denom = 0;
  for (auto& v : s)
    denom += (v = std::exp(v - mx));
  std::vector<double> z(static_cast<size_t>(H), 0.0);
  for (int64_t k = 0; k < K; ++k)
    for (int64_t h = 0; h < H; ++h)
      z[h] += s[k] / denom * entries[k][m][h].item<double>();
  return z;
}
}  // namespace

TEST(ModelTemporal, OneToKEntriesMatchHandComputation)
{
  Fixture f(6);
  const torch::Tensor all = model_test::randn({5, 2, 6}, 3);  // 5 frames, M = 2
  for (int64_t k = 1; k <= 5; ++k)
  {
    const torch::Tensor entries = all.slice(0, 5 - k);  // the newest k, oldest first
    std::vector<int64_t> ages;
    for (int64_t i = 0; i < k; ++i)
      ages.push_back(k - 1 - i);
    torch::Tensor gamma;
    const torch::Tensor z = f.g.forward(entries.unsqueeze(0), torch::tensor(ages).view({1, k}), {}, &gamma);
    ASSERT_EQ(z.sizes(), (std::vector<int64_t>{1, 2, 6}));
    EXPECT_TRUE(torch::allclose(gamma.sum(1), torch::ones({1, 2})));
    for (int64_t m = 0; m < 2; ++m)
    {
      const auto ref =
          reference(entries, ages, f.weights.at("temporal.content_query"), f.weights.at("temporal.age_bias"), m);
      for (int64_t h = 0; h < 6; ++h)
        EXPECT_NEAR(z[0][m][h].item<float>(), ref[h], 1e-5) << "k " << k;
    }
    if (k == 1)  // a single entry (the start of a sequence) comes back unchanged
    {
      EXPECT_TRUE(torch::allclose(z[0], entries[0], 0, 1e-7));
    }
  }
}

TEST(ModelTemporal, GapsUseTheRealAges)
{
  Fixture f(4);
  const torch::Tensor entries = model_test::randn({3, 1, 4}, 8);
  const std::vector<int64_t> gap_ages{7, 3, 0};  // frames t-7, t-3, t
  const torch::Tensor z = f.g.forward(entries.unsqueeze(0), torch::tensor(gap_ages).view({1, 3}), {});
  const auto ref =
      reference(entries, gap_ages, f.weights.at("temporal.content_query"), f.weights.at("temporal.age_bias"), 0);
  for (int64_t h = 0; h < 4; ++h)
    EXPECT_NEAR(z[0][0][h].item<float>(), ref[h], 1e-5);
  // The same entries as if consecutive give another result: the age, not the slot, counts.
  const torch::Tensor z_consecutive = f.g.forward(entries.unsqueeze(0), torch::tensor({2, 1, 0}).view({1, 3}), {});
  EXPECT_FALSE(torch::allclose(z, z_consecutive));
}

TEST(ModelTemporal, MaskedEntriesIgnoredAndBatchRowsIndependent)
{
  Fixture f(4);
  torch::Tensor entries = model_test::randn({2, 5, 1, 4}, 4);
  const torch::Tensor ages = torch::tensor({4, 3, 2, 1, 0, -1, -1, 5, 2, 0}).view({2, 5});
  torch::Tensor valid = torch::tensor({1, 1, 1, 1, 1, 0, 0, 1, 1, 1}).to(torch::kBool).view({2, 5});
  entries.index_put_({1, 0}, std::numeric_limits<float>::quiet_NaN());  // masked: must not leak
  const torch::Tensor z = f.g.forward(entries, ages, valid);
  const torch::Tensor row1 =
      f.g.forward(entries[1].slice(0, 2).unsqueeze(0), torch::tensor({5, 2, 0}).view({1, 3}), {});
  EXPECT_TRUE(torch::allclose(z[1], row1[0], 1e-6, 1e-6));
  const torch::Tensor row0 = f.g.forward(entries[0].unsqueeze(0), ages[0].unsqueeze(0), {});
  EXPECT_TRUE(torch::allclose(z[0], row0[0], 1e-6, 1e-6));
}

TEST(ModelTemporal, DefaultInitIsThePlainMeanAndStaysInRange)
{
  HeadWeights w;
  TemporalAggregator g(TemporalConfig{3, 5, 10}, w);
  const torch::Tensor entries = model_test::randn({1, 4, 1, 3}, 6);
  const torch::Tensor z = g.forward(entries, torch::tensor({9, 5, 1, 0}).view({1, 4}), {});
  EXPECT_TRUE(torch::allclose(z[0], entries[0].mean(0), 1e-6, 1e-6));
}

TEST(ModelTemporal, GradientReachesBothWeights)
{
  Fixture f(4);
  f.weights.setTrainable(".*", true);
  const torch::Tensor z = f.g.forward(model_test::randn({1, 3, 1, 4}, 7), torch::tensor({4, 2, 0}).view({1, 3}), {});
  (z * model_test::randn({1, 1, 4}, 8)).sum().backward();
  EXPECT_GT(f.weights.at("temporal.content_query").grad().abs().sum().item<float>(), 0.0f);
  const torch::Tensor gc = f.weights.at("temporal.age_bias").grad();
  EXPECT_GT(gc[4].abs().item<float>(), 0.0f);
  EXPECT_EQ(gc[1].item<float>(), 0.0f);  // age 1 not present
}

TEST(ModelTemporal, RejectsBadInputs)
{
  Fixture f(4);
  EXPECT_NE(errorOf(
                [&] {
                  f.g.forward(model_test::randn({1, 6, 1, 4}, 1), torch::zeros({1, 6}, torch::kLong), {});
                })
                .find("expected 1..5"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.g.forward(model_test::randn({1, 2, 1, 4}, 1), torch::tensor({11, 0}).view({1, 2}), {});
                })
                .find("0..10"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&]
                {
                  f.g.forward(model_test::randn({1, 2, 1, 4}, 1), torch::tensor({1, 0}).view({1, 2}),
                              torch::zeros({1, 2}, torch::kBool));
                })
                .find("no valid entry"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.g.forward(model_test::randn({1, 2, 1, 4}, 1), torch::tensor({1, 0}).view({2, 1}), {});
                })
                .find("temporal: ages"),
            std::string::npos);
  HeadWeights w;
  EXPECT_NE(errorOf(
                [&] {
                  TemporalAggregator(TemporalConfig{4, 5, 3}, w);
                })
                .find("temporal.max_age"),
            std::string::npos);
}

TEST(ModelTemporalWindow, KeepsLastKAndDropsOldEntries)
{
  TemporalWindow win(TemporalConfig{2, 3, 4});
  for (int64_t frame : {0, 1, 2, 3})
    EXPECT_FALSE(win.push(frame, torch::full({1, 2}, float(frame))));
  EXPECT_EQ(win.size(), 3u);
  TemporalBatch b = win.gather(3);
  EXPECT_TRUE(torch::equal(b.ages, torch::tensor({2, 1, 0}).view({1, 3})));
  EXPECT_EQ(b.entries.sizes(), (std::vector<int64_t>{1, 3, 1, 2}));
  EXPECT_EQ(b.entries[0][0][0][0].item<float>(), 1.0f);
  // A gap: frames 4 and 5 missing, frame 6 arrives.
  win.push(6, torch::full({1, 2}, 6.0f));
  b = win.gather(6);
  EXPECT_TRUE(torch::equal(b.ages, torch::tensor({4, 3, 0}).view({1, 3})));
  // Later, only what is within max_age = 4 frames is gathered.
  b = win.gather(8);
  EXPECT_TRUE(torch::equal(b.ages, torch::tensor({2}).view({1, 1})));
  EXPECT_FALSE(win.empty(10));
  EXPECT_TRUE(win.empty(11));
  EXPECT_NE(errorOf([&] { win.gather(11); }).find("max_age"), std::string::npos);
  EXPECT_NE(errorOf([&] { win.gather(5); }).find("before the newest"), std::string::npos);
  // Time going back (bag loop) restarts the sequence.
  EXPECT_TRUE(win.push(2, torch::full({1, 2}, 2.0f)));
  EXPECT_EQ(win.size(), 1u);
  EXPECT_NE(errorOf([&] { win.push(3, torch::zeros({2, 2})); }).find("differs"), std::string::npos);
}

TEST(ModelTemporalWindow, FeedsTheAggregator)
{
  Fixture f(4);
  TemporalWindow win(f.g.config());
  const torch::Tensor all = model_test::randn({3, 1, 4}, 30);
  win.push(10, all[0]);
  win.push(12, all[1]);
  win.push(13, all[2]);
  const TemporalBatch b = win.gather(13);
  const torch::Tensor z = f.g.forward(b.entries, b.ages, b.valid);
  const auto ref =
      reference(all, {3, 1, 0}, f.weights.at("temporal.content_query"), f.weights.at("temporal.age_bias"), 0);
  for (int64_t h = 0; h < 4; ++h)
    EXPECT_NEAR(z[0][0][h].item<float>(), ref[h], 1e-5);
}
