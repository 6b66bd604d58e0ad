// Decoder operations against hand-computed cases and plain loop references.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/ops.h"

using namespace dh_vlm::nn;

TEST(NnOps, RmsNormHandComputed)
{
  const torch::Tensor x = torch::tensor({1.0f, 2.0f, 3.0f, 4.0f}).view({1, 4});
  const torch::Tensor w = torch::tensor({1.0f, 1.0f, 2.0f, 0.5f});
  const torch::Tensor y = rmsNorm(x, w, 0.0);
  const double inv = 1.0 / std::sqrt(30.0 / 4.0);  // mean of squares = 7.5
  const double expect[4] = {1 * inv, 2 * inv, 6 * inv, 2 * inv};
  for (int i = 0; i < 4; ++i)
    EXPECT_NEAR(y[0][i].item<double>(), expect[i], 1e-6);
  // eps enters under the square root.
  const torch::Tensor z = rmsNorm(torch::zeros({1, 4}) + 1.0, torch::ones({4}), 3.0);
  EXPECT_NEAR(z[0][0].item<double>(), 1.0 / std::sqrt(1.0 + 3.0), 1e-6);
}

TEST(NnOps, RopeHandComputed)
{
  // head_dim 4, theta 10000: frequencies 1 and 0.01; pairs (0, 2) and (1, 3) rotate.
  const int64_t p = 3;
  const torch::Tensor pos = torch::tensor({p}, torch::kInt64).view({1, 1});
  const auto [c, s] = ropeTables(pos, 4, 10000.0);
  const torch::Tensor x = torch::tensor({0.5f, -1.0f, 2.0f, 0.25f}).view({1, 1, 1, 4});
  const torch::Tensor y = applyRope(x, c, s).view({4});
  const double a = p * 1.0, b = p * 0.01;
  EXPECT_NEAR(y[0].item<double>(), 0.5 * std::cos(a) - 2.0 * std::sin(a), 1e-6);
  EXPECT_NEAR(y[2].item<double>(), 2.0 * std::cos(a) + 0.5 * std::sin(a), 1e-6);
  EXPECT_NEAR(y[1].item<double>(), -1.0 * std::cos(b) - 0.25 * std::sin(b), 1e-6);
  EXPECT_NEAR(y[3].item<double>(), 0.25 * std::cos(b) + -1.0 * std::sin(b), 1e-6);
}

TEST(NnOps, RopeDotProductDependsOnRelativePositionOnly)
{
  torch::manual_seed(1);
  const torch::Tensor q = torch::randn({1, 1, 1, 16}), k = torch::randn({1, 1, 1, 16});
  auto rotated_dot = [&](int64_t m, int64_t n)
  {
    const auto [cm, sm] = ropeTables(torch::tensor({m}, torch::kInt64).view({1, 1}), 16, 1e6);
    const auto [cn, sn] = ropeTables(torch::tensor({n}, torch::kInt64).view({1, 1}), 16, 1e6);
    return (applyRope(q, cm, sm) * applyRope(k, cn, sn)).sum().item<double>();
  };
  EXPECT_NEAR(rotated_dot(10, 3), rotated_dot(1007, 1000), 1e-4);
  EXPECT_GT(std::abs(rotated_dot(10, 3) - rotated_dot(10, 9)), 1e-3);  // and it does depend on it
}

TEST(NnOps, MaskFromPositionsAndValidity)
{
  const torch::Tensor qp = torch::tensor({2, 3}, torch::kInt64).view({1, 2});
  const torch::Tensor kp = torch::tensor({0, 1, 2, 3}, torch::kInt64).view({1, 4});
  const torch::Tensor kv = torch::tensor({true, false, true, true}).view({1, 4});
  const torch::Tensor m = attentionMask(qp, kp, kv);
  const bool expect[2][4] = {{true, false, true, false}, {true, false, true, true}};
  for (int t = 0; t < 2; ++t)
    for (int s = 0; s < 4; ++s)
      EXPECT_EQ(m[0][t][s].item<bool>(), expect[t][s]) << t << "," << s;
}

namespace
{
// Loop reference: per batch, head and query, softmax over the allowed keys.
torch::Tensor referenceAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                 const torch::Tensor& allowed)
{
  const int64_t b = q.size(0), h = q.size(1), t = q.size(2), d = q.size(3), s = k.size(2);
  torch::Tensor out = torch::zeros_like(q);
  for (int64_t bi = 0; bi < b; ++bi)
    for (int64_t hi = 0; hi < h; ++hi)
      for (int64_t ti = 0; ti < t; ++ti)
      {
        std::vector<double> w(static_cast<size_t>(s), 0.0);
        double mx = -1e300, sum = 0.0;
        for (int64_t si = 0; si < s; ++si)
          if (allowed[bi][ti][si].item<bool>())
          {
            w[si] = (q[bi][hi][ti] * k[bi][hi][si]).sum().item<double>() / std::sqrt(static_cast<double>(d));
            mx = std::max(mx, w[si]);
          }
        for (int64_t si = 0; si < s; ++si)
          if (allowed[bi][ti][si].item<bool>())
          {
            w[si] = std::exp(w[si] - mx);
            sum += w[si];
          }
        for (int64_t si = 0; si < s; ++si)
          if (allowed[bi][ti][si].item<bool>())
            out[bi][hi][ti] += v[bi][hi][si] * static_cast<float>(w[si] / sum);
      }
  return out;
}
}  // namespace

TEST(NnOps, AttentionMatchesLoopReference)
{
  torch::manual_seed(2);
  const torch::Tensor q = torch::randn({2, 3, 4, 8}), k = torch::randn({2, 3, 6, 8}), v = torch::randn({2, 3, 6, 8});
  const torch::Tensor qp = torch::tensor({2, 3, 4, 5, 0, 1, 2, 3}, torch::kInt64).view({2, 4});
  const torch::Tensor kp = torch::arange(6, torch::kInt64).repeat({2, 1});
  const torch::Tensor kv = torch::tensor({1, 1, 1, 1, 1, 1, 1, 0, 1, 1, 1, 1}).to(torch::kBool).view({2, 6});
  const torch::Tensor allowed = attentionMask(qp, kp, kv);
  const double diff =
      (groupedAttention(q, k, v, allowed) - referenceAttention(q, k, v, allowed)).abs().max().item<double>();
  EXPECT_LT(diff, 1e-5);
}

TEST(NnOps, GqaEqualsMultiHeadWithRepeatedKv)
{
  torch::manual_seed(3);
  const int64_t h = 6, hkv = 2;
  const torch::Tensor q = torch::randn({1, h, 5, 8}), k = torch::randn({1, hkv, 5, 8}),
                      v = torch::randn({1, hkv, 5, 8});
  const torch::Tensor pos = torch::arange(5, torch::kInt64).view({1, 5});
  const torch::Tensor allowed = attentionMask(pos, pos, torch::Tensor());
  // Head h reads K/V head h / 3: repeat each K/V head 3 times along the head axis.
  const torch::Tensor kr = k.repeat_interleave(h / hkv, 1), vr = v.repeat_interleave(h / hkv, 1);
  const torch::Tensor gqa = groupedAttention(q, k, v, allowed);
  EXPECT_LT((gqa - groupedAttention(q, kr, vr, allowed)).abs().max().item<double>(), 1e-6);
  EXPECT_LT((gqa - referenceAttention(q, kr, vr, allowed)).abs().max().item<double>(), 1e-5);
}

TEST(NnOps, RowWithoutVisibleKeyStaysFinite)
{
  const torch::Tensor q = torch::randn({1, 1, 1, 4}), k = torch::randn({1, 1, 2, 4}), v = torch::randn({1, 1, 2, 4});
  const torch::Tensor allowed = torch::zeros({1, 1, 2}, torch::kBool);
  EXPECT_TRUE(torch::isfinite(groupedAttention(q, k, v, allowed)).all().item<bool>());
}

TEST(NnOps, SwigluDefinition)
{
  const torch::Tensor g = torch::tensor({-2.0f, 0.0f, 1.5f}), u = torch::tensor({3.0f, 4.0f, -1.0f});
  const torch::Tensor y = swiglu(g, u);
  for (int i = 0; i < 3; ++i)
  {
    const double gi = g[i].item<double>();
    EXPECT_NEAR(y[i].item<double>(), gi / (1.0 + std::exp(-gi)) * u[i].item<double>(), 1e-6);
  }
}

TEST(NnOps, FusedSwigluEqualsReference)
{
  // Both signs, large |g| (sigmoid saturating either way) and a row length that is not a
  // multiple of 16 (the masked tail), against the float64 definition.
  torch::manual_seed(4);
  const torch::Tensor g = torch::cat({torch::randn({3, 37}) * 4.0, torch::linspace(-90.0, 90.0, 37).view({1, 37})});
  const torch::Tensor u = torch::randn({4, 37});
  const torch::Tensor y = swigluFused(g, u);
  const torch::Tensor gd = g.to(torch::kFloat64);
  const torch::Tensor ref = gd * torch::sigmoid(gd) * u.to(torch::kFloat64);
  ASSERT_EQ(y.sizes(), g.sizes());
  EXPECT_LT(((y.to(torch::kFloat64) - ref).abs() / (ref.abs() + 1e-6)).max().item<double>(), 1e-5);
  EXPECT_LT((swigluFused(g, u) - swiglu(g, u)).abs().max().item<double>(), 1e-4);
  EXPECT_THROW(swigluFused(torch::ones({2, 4}), torch::ones({2, 5})), std::exception);
}

TEST(NnOps, FusedRmsNormEqualsReference)
{
  torch::manual_seed(3);
  for (int64_t rows : {1, 11, 40})
  {
    const torch::Tensor x = torch::randn({2, rows, 96}) * 3.0;
    const torch::Tensor w = torch::randn({96});
    const torch::Tensor ref = rmsNorm(x, w, 1e-6);
    const torch::Tensor y = rmsNormFused(x, w, 1e-6);
    ASSERT_EQ(y.sizes(), ref.sizes());
    EXPECT_LT((y - ref).abs().max().item<double>(), 1e-5 * ref.abs().max().item<double>()) << rows;
  }
  // Hand case of RmsNormHandComputed, through the fused form.
  const torch::Tensor y =
      rmsNormFused(torch::tensor({1.0f, 2.0f, 3.0f, 4.0f}).view({1, 4}), torch::tensor({1.0f, 1.0f, 2.0f, 0.5f}), 0.0);
  EXPECT_NEAR(y[0][2].item<double>(), 6.0 / std::sqrt(7.5), 1e-6);
  EXPECT_THROW(rmsNormFused(torch::ones({2, 4}), torch::ones({3}), 1e-6), std::exception);
}

TEST(NnOps, FusedRopeInPlaceEqualsReference)
{
  torch::manual_seed(4);
  const int64_t b = 2, t = 5, heads = 3, d = 8;
  const torch::Tensor pos = torch::randint(0, 4000, {b, t}, torch::kInt64);
  const auto [c, s] = ropeTables(pos, d, 1e6);
  // A slice of a wider projection output, as in the model: the last dim is contiguous, the
  // token stride is not heads * d.
  const torch::Tensor buffer = torch::randn({b, t, heads * d + 7});
  torch::Tensor x = buffer.narrow(2, 0, heads * d).view({b, t, heads, d});
  const torch::Tensor ref = applyRope(x.transpose(1, 2), c, s).transpose(1, 2);  // reference layout [B, H, T, D]
  const torch::Tensor untouched = buffer.narrow(2, heads * d, 7).clone();
  ropeInPlace(x, c, s);
  EXPECT_LT((x - ref).abs().max().item<double>(), 1e-5);
  EXPECT_TRUE(torch::equal(buffer.narrow(2, heads * d, 7), untouched));  // nothing outside the slice
  torch::Tensor wrong = torch::randn({b, t, heads, d}).to(torch::kFloat64);
  EXPECT_THROW(ropeInPlace(wrong, c, s), std::exception);
}

TEST(NnOps, FusedAttentionEqualsReference)
{
  torch::manual_seed(6);
  struct Shape
  {
    int64_t b, h, hkv, s, d, t;
  };
  // With >= 8 query rows per K/V head and d = 64, 16, 48 or 128 the AVX-512 group kernel
  // runs (one to four 16-lane value chunks; two 64-wide passes), with fewer rows (t = 1) the
  // row kernel, with d = 12 the portable one. s = 23, 16, 33: key counts around the 16-key
  // blocks. 14 heads on 2 K/V heads, 11 rows after 128: the 0.5B second pass (77 query rows
  // per K/V head: 8-row and 6-row block tails, 2 units); 150 rows of 2 heads: 3 units of
  // one (batch, K/V head).
  const Shape shapes[] = {{2, 6, 2, 23, 64, 1}, {2, 6, 2, 23, 64, 5},  {2, 6, 2, 23, 16, 5},    {2, 6, 2, 23, 12, 5},
                          {1, 4, 1, 16, 48, 3}, {1, 4, 2, 33, 128, 5}, {1, 14, 2, 139, 64, 11}, {1, 2, 1, 150, 64, 75}};
  for (const Shape& sh : shapes)
  {
    const int64_t b = sh.b, h = sh.h, hkv = sh.hkv, s = sh.s, d = sh.d, t = sh.t;
    // q as the model holds it ([B, T, H, D] slice of a wider buffer), k/v as cache views.
    const torch::Tensor buffer = torch::randn({b, t, h * d + 3});
    const torch::Tensor q = buffer.narrow(2, 0, h * d).view({b, t, h, d});
    const torch::Tensor k = torch::randn({b, hkv, s + 9, d}).narrow(2, 0, s);
    const torch::Tensor v = torch::randn({b, hkv, s + 9, d}).narrow(2, 0, s);
    torch::Tensor allowed = torch::rand({b, t, s}) > 0.3;
    allowed[b - 1][0] = torch::zeros({s}, torch::kBool);  // a row without any visible key
    const torch::Tensor ref = groupedAttention(q.transpose(1, 2), k, v, allowed).transpose(1, 2).reshape({b, t, h * d});
    const torch::Tensor y = attentionFused(q, k, v, allowed);
    ASSERT_EQ(y.sizes(), ref.sizes());
    EXPECT_LT((y - ref).abs().max().item<double>(), 1e-5) << "s " << s << " t " << t << " d " << d << " h " << h;
  }
  EXPECT_THROW(attentionFused(torch::zeros({1, 1, 3, 4}), torch::zeros({1, 2, 5, 4}), torch::zeros({1, 2, 5, 4}),
                              torch::ones({1, 1, 5}, torch::kBool)),
               std::exception);  // 3 heads do not share 2 K/V heads
}

TEST(NnOps, VectorisedExpEqualsStdExp)
{
  // The softmax's exp over its whole domain (scores minus their maximum: x <= 0), a ragged
  // tail (n not a multiple of 16), and the flush below -87.
  if (!dh_vlm::nn::cpuHasAvx512() && !dh_vlm::nn::cpuHasAvx2Fma())
    GTEST_SKIP() << "the vectorised exp needs AVX-512F or AVX2 + FMA, which this CPU lacks";
  std::vector<float> x;
  for (int i = 0; i <= 20000; ++i)
    x.push_back(-90.0f * static_cast<float>(i) / 20000.0f);
  x.push_back(-0.0f);
  x.push_back(-1e-30f);
  std::vector<float> y(x.size());
  dh_vlm::nn::expNonPositiveRow(x.data(), static_cast<int64_t>(x.size()), y.data());
  double worst = 0.0;
  for (size_t i = 0; i < x.size(); ++i)
  {
    const double ref = std::exp(static_cast<double>(x[i]));
    if (x[i] >= -87.0f)
      worst = std::max(worst, std::abs(y[i] - ref) / ref);
    else
      EXPECT_LE(y[i], 2e-38f) << x[i];
  }
  std::cout << "[ exp ] max relative error over [-87, 0]: " << worst << "\n";
  EXPECT_LT(worst, 4e-7);  // a few fp32 ulps
}
