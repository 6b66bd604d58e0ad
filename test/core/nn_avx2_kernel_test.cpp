// The AVX2 + FMA kernels (hosts without AVX-512) against their plain references: the few-row
// GEMM on fp32 and bf16 weights, the packed-panel GEMM (whole- and half-panel tiles, k blocks,
// partial panels, accumulation), the attention row, SwiGLU and the vectorised exp, over odd
// shapes (k not a multiple of 8 or 16, rows not a multiple of the tiles, one row). On an
// AVX-512 host the same entry points run the AVX-512 kernels and are checked the same way.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/few_row_kernels.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/kernel_selection.h"
#include "dh_vlm/nn/packed_gemm.h"

using namespace dh_vlm::nn;

namespace
{
// Max |y - ref| over the largest sum of |x_i w_i| (+ |b|): the scale of fp32 rounding.
double relErr(const torch::Tensor& y, const torch::Tensor& ref, const torch::Tensor& x, const torch::Tensor& w,
              const torch::Tensor& b)
{
  torch::Tensor mag = torch::matmul(x.to(torch::kFloat64).abs(), w.to(torch::kFloat64).abs().t());
  if (b.defined())
    mag = mag + b.to(torch::kFloat64).abs();
  return (y.to(torch::kFloat64) - ref.to(torch::kFloat64)).abs().max().item<double>() /
         (mag.max().item<double>() + 1e-30);
}

#define SKIP_WITHOUT_AVX2()                                                \
  do                                                                       \
  {                                                                        \
    if (!cpuHasAvx2Fma())                                                  \
      GTEST_SKIP() << "no AVX2 + FMA on this CPU (nor any vector kernel)"; \
  } while (false)
}  // namespace

TEST(NnAvx2Kernels, FewRowEqualsReferenceForFp32AndBf16Weights)
{
  SKIP_WITHOUT_AVX2();
  torch::NoGradGuard ng;
  torch::manual_seed(21);
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    for (int64_t k : {1, 7, 37, 64, 203, 1031})
      for (int64_t n : {1, 3, 53})
        for (int64_t m : {1, 2, 3, 4, 5, 8, 9})
        {
          const torch::Tensor w = torch::randn({n, k}).to(type);
          const torch::Tensor x = torch::randn({m, k});
          const torch::Tensor b = torch::randn({n});
          for (bool with_bias : {false, true})
          {
            const torch::Tensor bias = with_bias ? b : torch::Tensor();
            const torch::Tensor y = fewRowGemmF32Avx2(x, w, bias);
            ASSERT_EQ(y.sizes(), torch::IntArrayRef({m, n}));
            EXPECT_LT(relErr(y, fewRowGemmReference(x, w, bias), x, w, bias), 2e-6)
                << dtypeName(type) << " k " << k << " n " << n << " m " << m << " bias " << with_bias;
          }
        }
  // The reference itself against torch in double precision (bf16 weights: exactly widened).
  const torch::Tensor w = torch::randn({9, 13}).to(torch::kBFloat16), x = torch::randn({2, 13}), b = torch::randn({9});
  const torch::Tensor ref64 = torch::linear(x.to(torch::kFloat64), w.to(torch::kFloat64), b.to(torch::kFloat64));
  EXPECT_LT((fewRowGemmReference(x, w, b).to(torch::kFloat64) - ref64).abs().max().item<double>(), 1e-5);
  EXPECT_THROW(fewRowGemmF32Avx2(x, w.to(torch::kFloat16), b), c10::Error);
  EXPECT_THROW(fewRowGemmF32Avx2(torch::randn({2, 12}), w, b), c10::Error);
}

TEST(NnAvx2Kernels, ApplyLinearWidensBf16WeightsInTheFewRowKernel)
{
  SKIP_WITHOUT_AVX2();
  torch::NoGradGuard ng;
  torch::manual_seed(22);
  const torch::Tensor w = torch::randn({77, 45}).to(torch::kBFloat16), b = torch::randn({77});
  KernelChoice c;
  c.one_row = c.few_rows = Kernel::FewRowAvx2;
  c.many_rows = Kernel::Linear;
  for (int64_t m :
       {int64_t{1}, int64_t{6}, kAvx2FewRows, kAvx2FewRows + 1, int64_t{40}})  // past kAvx2FewRows: the many-row kernel
  {
    const torch::Tensor x = torch::randn({1, m, 45});
    const torch::Tensor y = applyLinear(x, w, b, c);
    ASSERT_EQ(y.sizes(), torch::IntArrayRef({1, m, 77}));
    const torch::Tensor x2 = x.view({m, 45});
    EXPECT_LT(relErr(y.view({m, 77}), fewRowGemmReference(x2, w, b), x2, w, b), 2e-6) << "m " << m;
  }
}

TEST(NnAvx2Kernels, PackedEqualsReferenceOverTilesBlocksAndPartialPanels)
{
  SKIP_WITHOUT_AVX2();
  torch::NoGradGuard ng;
  torch::manual_seed(23);
  ASSERT_TRUE(packedAvailable(torch::kFloat32, torch::kFloat32));
  ASSERT_TRUE(packedAvailable(torch::kBFloat16, torch::kFloat32));
  // Rows: 1-3 take the whole-panel tile, more the 6-row half-panel tiles with their tails;
  // k: 255-257 and 600 straddle the 256-step blocks (bf16: 256 pairs), odd k pads a pair;
  // n: partial last panels (1, 17, 33, 100) and a whole one (32).
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    for (int64_t k : {1, 7, 255, 256, 257, 600})
      for (int64_t n : {1, 17, 32, 33, 100})
        for (int64_t m : {1, 2, 3, 4, 5, 6, 7, 11, 13, 40})
        {
          const torch::Tensor w = torch::randn({n, k}).to(type);
          const torch::Tensor x = torch::randn({m, k});
          const torch::Tensor b = torch::randn({n});
          const PackedMatrix p = packWeight(w, torch::kFloat32);
          for (bool with_bias : {false, true})
          {
            const torch::Tensor bias = with_bias ? b : torch::Tensor();
            const torch::Tensor y = packedLinear(x, p, bias);
            ASSERT_EQ(y.sizes(), torch::IntArrayRef({m, n}));
            EXPECT_LT(relErr(y, packedLinearReference(x, p, bias), x, w, bias), 2e-6)
                << dtypeName(type) << " m " << m << " n " << n << " k " << k << " bias " << with_bias;
          }
        }
  // The reference against torch in double precision.
  const torch::Tensor w = torch::randn({40, 9}).to(torch::kBFloat16), x = torch::randn({3, 9}), b = torch::randn({40});
  const torch::Tensor ref64 = torch::linear(x.to(torch::kFloat64), w.to(torch::kFloat64), b.to(torch::kFloat64));
  EXPECT_LT((packedLinearReference(x, packWeight(w, torch::kFloat32), b).to(torch::kFloat64) - ref64)
                .abs()
                .max()
                .item<double>(),
            1e-5);
}

TEST(NnAvx2Kernels, PackedPanelsAccumulateOntoPartialPanels)
{
  SKIP_WITHOUT_AVX2();
  // The one-team forward's form: y += a W^T + b over panel ranges, where the last panel is
  // partial (its columns past n must stay untouched: they belong to the next row).
  torch::NoGradGuard ng;
  torch::manual_seed(24);
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    for (int64_t m : {1, 3, 7})
    {
      const int64_t n = 45, k = 19;
      const torch::Tensor w = torch::randn({n, k}).to(type);
      const PackedMatrix p = packWeight(w, torch::kFloat32);
      const int64_t lda = packedInputStride(p);
      const torch::Tensor x = torch::randn({m, k}), b = torch::randn({n});
      torch::Tensor a = torch::zeros({m, lda});
      a.narrow(1, 0, k).copy_(x);
      // y rows of ldy = n + 5, the 5 extra columns a sentinel.
      torch::Tensor y = torch::randn({m, n + 5});
      const torch::Tensor y0 = y.clone();
      packedPanels(a.data_ptr(), m, lda, p, b.data_ptr<float>(), true, y.data_ptr<float>(), n + 5, 0,
                   packedPanelCount(p));
      const torch::Tensor ref = y0.narrow(1, 0, n) + packedLinearReference(x, p, b);
      EXPECT_LT((y.narrow(1, 0, n) - ref).abs().max().item<double>(), 1e-4) << dtypeName(type) << " m " << m;
      EXPECT_TRUE(torch::equal(y.narrow(1, n, 5), y0.narrow(1, n, 5))) << "columns past n written";
    }
}

TEST(NnAvx2Kernels, GatedPanelsEqualSwigluOfReferences)
{
  SKIP_WITHOUT_AVX2();
  torch::NoGradGuard ng;
  torch::manual_seed(25);
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    for (int64_t m : {1, 2, 5, 11})
    {
      const int64_t n = 37, k = 263;
      const torch::Tensor gu = torch::randn({2 * n, k}).to(type);
      const torch::Tensor x = torch::randn({m, k});
      const torch::Tensor g = packedLinearReference(x, packWeight(gu.narrow(0, 0, n), torch::kFloat32), {});
      const torch::Tensor u = packedLinearReference(x, packWeight(gu.narrow(0, n, n), torch::kFloat32), {});
      const torch::Tensor ref = g * torch::sigmoid(g) * u;
      const torch::Tensor y = packedGatedLinear(x, packGated(gu, torch::kFloat32));
      EXPECT_LT((y - ref).abs().max().item<double>() / (ref.abs().max().item<double>() + 1.0), 1e-5)
          << dtypeName(type) << " m " << m;
    }
}

TEST(NnAvx2Kernels, AttendRowEqualsReference)
{
  SKIP_WITHOUT_AVX2();
  torch::manual_seed(26);
  for (int64_t d : {8, 24, 40, 64})
    for (int64_t s : {1, 7, 8, 9, 139})
      for (int mask = 0; mask < 3; ++mask)  // all visible, random (causal-like), none visible
      {
        const int64_t ks = d + 3, vs = d + 5;  // rows apart by more than d (cache views)
        const torch::Tensor q = torch::randn({d}) * 2.0, k = torch::randn({s, ks}), v = torch::randn({s, vs});
        std::vector<char> vis(static_cast<size_t>(s));
        for (int64_t j = 0; j < s; ++j)
          vis[static_cast<size_t>(j)] = mask == 0 ? 1 : mask == 1 ? ((j * 7 + 3) % 5 != 0) : 0;
        const bool* visible = reinterpret_cast<const bool*>(vis.data());
        std::vector<float> scratch(static_cast<size_t>(s + 16)), out(static_cast<size_t>(d)),
            ref(static_cast<size_t>(d));
        const float scale = 1.0f / std::sqrt(static_cast<float>(d));
        attendRow(q.data_ptr<float>(), k.data_ptr<float>(), ks, v.data_ptr<float>(), vs, visible, s, d, scale,
                  scratch.data(), out.data());
        attendRowReference(q.data_ptr<float>(), k.data_ptr<float>(), ks, v.data_ptr<float>(), vs, visible, s, d, scale,
                           scratch.data(), ref.data());
        double worst = 0.0;
        for (int64_t i = 0; i < d; ++i)
        {
          ASSERT_TRUE(std::isfinite(out[static_cast<size_t>(i)]));
          worst =
              std::max(worst, static_cast<double>(std::abs(out[static_cast<size_t>(i)] - ref[static_cast<size_t>(i)])));
        }
        EXPECT_LT(worst, 2e-5) << "d " << d << " s " << s << " mask " << mask;
      }
  // No visible key: the uniform average of the values (the reference's equal fill).
  const int64_t s = 5, d = 16;
  const torch::Tensor q = torch::randn({d}), k = torch::randn({s, d}), v = torch::randn({s, d});
  const bool none[5] = {false, false, false, false, false};
  std::vector<float> scratch(s + 16), out(d);
  attendRow(q.data_ptr<float>(), k.data_ptr<float>(), d, v.data_ptr<float>(), d, none, s, d, 0.25f, scratch.data(),
            out.data());
  const torch::Tensor mean = v.mean(0);
  for (int64_t i = 0; i < d; ++i)
    EXPECT_NEAR(out[static_cast<size_t>(i)], mean[i].item<float>(), 1e-6);
}

TEST(NnAvx2Kernels, SwigluRowAndExpEqualPlainFormulas)
{
  SKIP_WITHOUT_AVX2();
  torch::manual_seed(27);
  for (int64_t n : {1, 7, 8, 9, 4864})
  {
    const torch::Tensor g = torch::randn({n}) * 6.0, u = torch::randn({n});
    std::vector<float> out(static_cast<size_t>(n));
    swigluRow(g.data_ptr<float>(), u.data_ptr<float>(), n, out.data());
    for (int64_t i = 0; i < n; ++i)
    {
      const double gi = g[i].item<double>();
      const double ref = gi / (1.0 + std::exp(-gi)) * u[i].item<double>();
      EXPECT_NEAR(out[static_cast<size_t>(i)], ref, 1e-6 * (1.0 + std::abs(ref))) << "n " << n << " i " << i;
    }
  }
  // exp on x <= 0 with a ragged tail (13 values), including 0 and the flush below -87.
  std::vector<float> x = {0.0f,   -1e-30f, -0.5f,  -1.0f,   -2.7f, -10.0f, -33.3f,
                          -60.0f, -86.9f,  -87.5f, -100.0f, -1e6f, -3.0f};
  std::vector<float> y(x.size());
  expNonPositiveRow(x.data(), static_cast<int64_t>(x.size()), y.data());
  for (size_t i = 0; i < x.size(); ++i)
  {
    if (x[i] >= -87.0f)
      EXPECT_NEAR(y[i] / std::exp(static_cast<double>(x[i])), 1.0, 4e-7) << x[i];
    else
      EXPECT_LE(y[i], 2e-38f) << x[i];
  }
}

TEST(NnAvx2Kernels, RulePacksLayersAndStreamsTheHeadOnAvx2)
{
  SKIP_WITHOUT_AVX2();
  if (cpuHasAvx512())
    GTEST_SKIP() << "AVX-512 host: the AVX-512 rule applies (NnComputePath.RuleFollowsTheCpuFeatureTable)";
  ComputeOptions o;
  KernelSelector s(o);
  const torch::Tensor w = torch::randn({64, 32});
  EXPECT_TRUE(s.choose(w, torch::Tensor()).packed);
  EXPECT_TRUE(s.choose(w.to(torch::kBFloat16), torch::Tensor()).packed);
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
  {
    // (choices are cached by shape: one shape per dtype)
    const int64_t n = type == torch::kFloat32 ? 80 : 81;
    const KernelChoice head = s.choose(torch::randn({n, 32}).to(type), torch::Tensor(), /*vocabulary_head=*/true);
    EXPECT_FALSE(head.packed);
    EXPECT_EQ(head.one_row, Kernel::FewRowAvx2) << dtypeName(type);
    EXPECT_EQ(head.few_rows, Kernel::FewRowAvx2) << dtypeName(type);
    EXPECT_EQ(head.many_rows, Kernel::Linear);
  }
  // Packing::Never: row-major, the AVX2 kernel for a few rows of fp32 and bf16 weights alike.
  o.packing = Packing::Never;
  KernelSelector never(o);
  const KernelChoice bf = never.choose(w.to(torch::kBFloat16), torch::Tensor());
  EXPECT_FALSE(bf.packed);
  EXPECT_EQ(bf.one_row, Kernel::FewRowAvx2);
  EXPECT_EQ(bf.many_rows, Kernel::Onednn);
}
