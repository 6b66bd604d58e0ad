// The packed-panel GEMM against a float64 matmul of the same (rounded) operands, over the
// shapes that exercise its edges (row-block tails, partial last panel, odd k for bf16 pairs,
// k spanning several blocks), for each panel dtype and compute dtype (f32, bf16, and bf16
// panels widened for fp32 compute), the exact pack/unpack round trip, and its error paths.
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/panel_schedule.h"

using namespace dh_vlm::nn;

namespace
{
// Panel (storage) dtype and compute dtype.
struct Mode
{
  torch::ScalarType storage, compute;
};
const Mode kModes[] = {
    {torch::kFloat32, torch::kFloat32}, {torch::kBFloat16, torch::kBFloat16}, {torch::kBFloat16, torch::kFloat32}};
std::string modeName(const Mode& mode)
{
  return dtypeName(mode.storage) + " panels, " + dtypeName(mode.compute) + " compute";
}
// The input as the kernels multiply it: rounded to bf16 for bf16 compute only.
torch::Tensor asComputed(const torch::Tensor& x, const Mode& mode)
{
  return mode.compute == torch::kBFloat16 ? x.to(torch::kBFloat16) : x;
}

torch::Tensor reference(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b)
{
  torch::Tensor y = torch::matmul(x.to(torch::kFloat64), w.to(torch::kFloat64).t());
  return b.defined() ? y + b.to(torch::kFloat64) : y;
}

// Max |y - ref| relative to the largest sum |b| + sum_i |x_i| |w_i| (the scale of rounding).
double relErr(const torch::Tensor& y, const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b,
              const torch::Tensor& ref)
{
  torch::Tensor mag = torch::matmul(x.to(torch::kFloat64).abs(), w.to(torch::kFloat64).abs().t());
  if (b.defined())
    mag = mag + b.to(torch::kFloat64).abs();
  return (y.to(torch::kFloat64) - ref).abs().max().item<double>() / (mag.max().item<double>() + 1e-30);
}
// A test over the modes runs those this CPU has and prints the others; with none at all it
// reports itself skipped rather than passing without a check.
#define SKIP_WITHOUT_ANY_PACKED_MODE()                                                                  \
  do                                                                                                    \
  {                                                                                                     \
    bool any = false;                                                                                   \
    for (const Mode& m : kModes)                                                                        \
      any = any || packedAvailable(m.storage, m.compute);                                               \
    if (!any)                                                                                           \
      GTEST_SKIP() << "no packed mode runs here: the packed kernels need AVX-512F (this CPU lacks it)"; \
  } while (false)
}  // namespace

TEST(NnPackedGemm, MatchesReferenceOverEdgeShapes)
{
  SKIP_WITHOUT_ANY_PACKED_MODE();
  torch::NoGradGuard ng;
  torch::manual_seed(11);
  for (const Mode& mode : kModes)
  {
    if (!packedAvailable(mode.storage, mode.compute))
    {
      std::cout << "[ SKIPPED  ] packed " << modeName(mode) << ": CPU lacks the instructions\n";
      continue;
    }
    // k = 1100 spans three f32 blocks (512) and two bf16 blocks (1024 values); 7 and 33 are
    // odd (a padded pair); n = 33 and 100 leave a partial last panel, 31 a single one.
    for (int64_t k : {1, 7, 33, 1100})
      for (int64_t n : {1, 31, 32, 33, 100})
        for (int64_t m : {1, 5, 12, 13, 40})
        {
          const torch::Tensor w = torch::randn({n, k}).to(mode.storage);
          const torch::Tensor x = torch::randn({m, k});
          const torch::Tensor b = torch::randn({n});
          const PackedMatrix p = packWeight(w, mode.compute);
          EXPECT_EQ(p.inputType(), mode.compute);
          // bf16 compute multiplies x rounded to bf16, with fp32 sums and an fp32 bias.
          const torch::Tensor xr = asComputed(x, mode);
          for (bool with_bias : {false, true})
          {
            const torch::Tensor bias = with_bias ? b : torch::Tensor();
            const torch::Tensor y = packedLinear(x, p, bias);
            ASSERT_EQ(y.sizes(), torch::IntArrayRef({m, n}));
            EXPECT_EQ(y.scalar_type(), torch::kFloat32);
            EXPECT_LT(relErr(y, xr, w, bias, reference(xr, w, bias)), 2e-6)
                << modeName(mode) << " m " << m << " n " << n << " k " << k << " bias " << with_bias;
          }
        }
  }
}

TEST(NnPackedGemm, UnpackIsExactInverse)
{
  torch::NoGradGuard ng;
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    for (auto [n, k] : {std::pair<int64_t, int64_t>{1, 1}, {33, 7}, {64, 896}, {100, 33}})
    {
      const torch::Tensor w = torch::randn({n, k}).to(type);
      const PackedMatrix p = packWeight(w);
      EXPECT_EQ(p.n, n);
      EXPECT_EQ(p.k, k);
      EXPECT_EQ(p.data.size(0), (n + kPanelWidth - 1) / kPanelWidth);
      const torch::Tensor back = unpackWeight(p);
      EXPECT_EQ(back.scalar_type(), type);
      EXPECT_TRUE(torch::equal(back, w)) << dtypeName(type) << " " << n << "x" << k;
      // A non-contiguous source (a transposed view) packs by value, not by memory layout.
      const torch::Tensor wt = w.t().contiguous().t();
      EXPECT_TRUE(torch::equal(unpackWeight(packWeight(wt)), w));
    }
}

TEST(NnPackedGemm, PanelLayoutByHand)
{
  // W [2, 3] f32: one panel [k = 3, 32] whose column j holds row j of W (zero past n).
  const torch::Tensor w = torch::tensor({1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f}).view({2, 3});
  const PackedMatrix p = packWeight(w);
  ASSERT_EQ(p.data.sizes(), torch::IntArrayRef({1, 3, 32}));
  EXPECT_FLOAT_EQ(p.data[0][0][0].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(p.data[0][0][1].item<float>(), 4.0f);
  EXPECT_FLOAT_EQ(p.data[0][2][1].item<float>(), 6.0f);
  EXPECT_FLOAT_EQ(p.data[0][1][2].item<float>(), 0.0f);
  // bf16: pairs (k = 0, 1) and (k = 2, padded 0) interleaved per column.
  const PackedMatrix pb = packWeight(w.to(torch::kBFloat16));
  ASSERT_EQ(pb.data.sizes(), torch::IntArrayRef({1, 2, 64}));
  const torch::Tensor d = pb.data.to(torch::kFloat32);
  EXPECT_FLOAT_EQ(d[0][0][0].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(d[0][0][1].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(d[0][0][2].item<float>(), 4.0f);
  EXPECT_FLOAT_EQ(d[0][0][3].item<float>(), 5.0f);
  EXPECT_FLOAT_EQ(d[0][1][2].item<float>(), 6.0f);
  EXPECT_FLOAT_EQ(d[0][1][3].item<float>(), 0.0f);
  if (packedAvailable(torch::kFloat32))
  {
    // [1, 1, 1] . (1, 2, 3) = 6 and . (4, 5, 6) = 15, bias (0.5, -1).
    const torch::Tensor y = packedLinear(torch::ones({1, 3}), p, torch::tensor({0.5f, -1.0f}));
    EXPECT_FLOAT_EQ(y[0][0].item<float>(), 6.5f);
    EXPECT_FLOAT_EQ(y[0][1].item<float>(), 14.0f);
  }
}

TEST(NnPackedGemm, ErrorsNameTheProblem)
{
  auto message = [](auto&& f)
  {
    try
    {
      f();
    }
    catch (const std::exception& e)
    {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message([] { packWeight(torch::zeros({4})); }).find("2-D"), std::string::npos);
  EXPECT_NE(message([] { packWeight(torch::zeros({4, 4}, torch::kFloat16)); }).find("f16"), std::string::npos);
  EXPECT_NE(message([] { packWeight(torch::zeros({4, 4}), torch::kBFloat16); }).find("not bf16"), std::string::npos);
  EXPECT_NE(message([] { unpackWeight(PackedMatrix()); }).find("not packed"), std::string::npos);
  if (!packedAvailable(torch::kFloat32))
    return;
  const PackedMatrix p = packWeight(torch::zeros({8, 5}));
  EXPECT_NE(message([&] { packedLinear(torch::zeros({2, 6}), p, torch::Tensor()); }).find("[m, 5]"), std::string::npos);
  EXPECT_NE(message(
                [&] {
                  packedLinear(torch::zeros({2, 5}), p, torch::zeros({7}));
                })
                .find("bias has 7"),
            std::string::npos);
}

TEST(NnPackedGemm, GatedPairEqualsSwigluOfBothProducts)
{
  SKIP_WITHOUT_ANY_PACKED_MODE();
  // packGated + packedGatedLinear against silu(x Wg^T) * (x Wu^T) in float64 from the same
  // rounded operands; the [gate; up] stack comes back exactly.
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  for (const Mode& mode : kModes)
  {
    if (!packedAvailable(mode.storage, mode.compute))
    {
      std::cout << "[ SKIPPED  ] packed " << modeName(mode) << ": CPU lacks the instructions\n";
      continue;
    }
    const torch::ScalarType type = mode.storage;
    for (int64_t k : {7, 64})
      for (int64_t n : {5, 32, 45})
        for (int64_t m : {1, 11, 13})
        {
          const torch::Tensor w = torch::randn({2 * n, k}).to(type);
          const torch::Tensor x = torch::randn({m, k});
          const PackedMatrix p = packGated(w, mode.compute);
          EXPECT_TRUE(p.gated);
          EXPECT_EQ(p.inputType(), mode.compute);
          EXPECT_EQ(packedPanelCount(p), (n + 31) / 32);
          EXPECT_TRUE(torch::equal(unpackWeight(p), w));
          const torch::Tensor xr = asComputed(x, mode).to(torch::kFloat64);
          const torch::Tensor g = torch::matmul(xr, w.narrow(0, 0, n).to(torch::kFloat64).t());
          const torch::Tensor u = torch::matmul(xr, w.narrow(0, n, n).to(torch::kFloat64).t());
          const torch::Tensor ref = g * torch::sigmoid(g) * u;
          const torch::Tensor y = packedGatedLinear(x, p);
          ASSERT_EQ(y.sizes(), torch::IntArrayRef({m, n}));
          const double scale = ref.abs().max().item<double>() + 1.0;
          EXPECT_LT((y.to(torch::kFloat64) - ref).abs().max().item<double>() / scale, 1e-5)
              << modeName(mode) << " m=" << m << " n=" << n << " k=" << k;
        }
    EXPECT_THROW(
        packedLinear(torch::randn({2, 7}), packGated(torch::randn({10, 7}).to(type), mode.compute), torch::Tensor()),
        dh_vlm::Error);
    EXPECT_THROW(packedGatedLinear(torch::randn({2, 7}), packWeight(torch::randn({10, 7}).to(type), mode.compute)),
                 dh_vlm::Error);
  }
  EXPECT_THROW(packGated(torch::randn({5, 4})), dh_vlm::Error);
}

TEST(NnPackedGemm, PanelRangesAccumulateWithBias)
{
  SKIP_WITHOUT_ANY_PACKED_MODE();
  // packedPanels over two disjoint panel ranges, accumulating onto y0 with the bias, equals
  // y0 + x W^T + b; the input converted by toPanelInput (bf16: torch's rounding, bit-exact).
  torch::NoGradGuard ng;
  torch::manual_seed(6);
  for (const Mode& mode : kModes)
  {
    if (!packedAvailable(mode.storage, mode.compute))
    {
      std::cout << "[ SKIPPED  ] packed " << modeName(mode) << ": CPU lacks the instructions\n";
      continue;
    }
    const int64_t m = 11, n = 100, k = 33;
    const torch::Tensor w = torch::randn({n, k}).to(mode.storage);
    const torch::Tensor x = torch::randn({m, k}), b = torch::randn({n}), y0 = torch::randn({m, n});
    const PackedMatrix p = packWeight(w, mode.compute);
    const int64_t lda = packedInputStride(p);
    EXPECT_EQ(lda, mode.storage == torch::kBFloat16 ? 34 : 33);  // bf16 pairs: k rounded up to even
    torch::Tensor a = torch::zeros({m, lda}, mode.compute);
    for (int64_t r = 0; r < m; ++r)
      toPanelInput(x[r].data_ptr<float>(), k, p, static_cast<char*>(a.data_ptr()) + r * lda * a.element_size());
    const torch::Tensor xr = asComputed(x, mode);
    EXPECT_TRUE(torch::equal(a.narrow(1, 0, k), xr));
    torch::Tensor y = y0.clone();
    const int64_t panels = packedPanelCount(p);
    ASSERT_EQ(panels, 4);
    packedPanels(a.data_ptr(), m, lda, p, b.data_ptr<float>(), true, y.data_ptr<float>(), n, 0, 1);
    packedPanels(a.data_ptr(), m, lda, p, b.data_ptr<float>(), true, y.data_ptr<float>(), n, 1, panels);
    const torch::Tensor ref = y0.to(torch::kFloat64) + reference(xr, w, b);
    EXPECT_LT((y.to(torch::kFloat64) - ref).abs().max().item<double>(), 1e-4) << modeName(mode);
  }
}

TEST(NnPackedGemm, ParallelPanelsEqualOneThread)
{
  // packedLinear split over the threads by PanelSchedule gives bit-identical results to one
  // thread: every panel computed once, by whichever thread.
  SKIP_WITHOUT_ANY_PACKED_MODE();
  torch::NoGradGuard ng;
  torch::manual_seed(8);
  const int saved = at::get_num_threads();
  const PackedMatrix p = packWeight(torch::randn({1000, 96}));
  const torch::Tensor x = torch::randn({11, 96}), b = torch::randn({1000});
  at::set_num_threads(1);
  const torch::Tensor one = packedLinear(x, p, b);
  at::set_num_threads(std::max(2, saved));
  for (int i = 0; i < 20; ++i)
    EXPECT_TRUE(torch::equal(packedLinear(x, p, b), one));
  at::set_num_threads(saved);
}
