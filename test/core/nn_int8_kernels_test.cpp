// int8 weights: per-row quantization against a hand computation, its dequantization error
// bound and bad input (non-finite weights, all-zero rows); each int8 kernel against its plain
// reference over shapes that hit every tail (row groups of 1..8, k not a multiple of 16 or
// 32, a last thread block of one row), the dispatch by row count, and the kernel rule's choice.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/int8_kernels.h"
#include "dh_vlm/nn/kernel_selection.h"

using namespace dh_vlm::nn;

namespace
{
std::vector<int8_t> values(const torch::Tensor& q)
{
  const torch::Tensor c = q.contiguous();
  return {c.data_ptr<int8_t>(), c.data_ptr<int8_t>() + c.numel()};
}

// Max |y - ref| over the scale of the sums: max over outputs of sum_j |x_j| |w_j| (+ |b|).
double relErr(const torch::Tensor& y, const torch::Tensor& ref, const torch::Tensor& x, const Int8Matrix& w)
{
  const torch::Tensor mag = torch::matmul(x.abs().to(torch::kFloat64), dequantizeRows(w).abs().to(torch::kFloat64).t());
  return (y - ref).abs().max().item<double>() / (mag.max().item<double>() + 1e-30);
}

Int8Matrix randomInt8(int64_t n, int64_t k, uint64_t seed)
{
  torch::manual_seed(seed);
  torch::Tensor w = torch::randn({n, k});
  if (n > 2)
    w[1].zero_();  // a zero row among the others: scale 0
  return quantizeRows(w, "w");
}

struct Shape
{
  int64_t m, n, k;
};
// Row groups 1..8 and a second group, k below one vector step, k tails of 1..31, n of one
// row and n leaving a short last thread block.
const Shape kFewShapes[] = {{1, 1, 1},   {1, 67, 7},    {2, 5, 16},   {3, 130, 31}, {4, 64, 33},
                            {5, 3, 100}, {6, 17, 257},  {7, 129, 64}, {8, 33, 95},  {1, 896, 896},
                            {9, 40, 47}, {13, 11, 200}, {4, 1, 1000}};
const Shape kManyShapes[] = {{9, 5, 7}, {33, 67, 31}, {128, 130, 257}, {40, 2000, 48}, {17, 3, 5000}};
}  // namespace

TEST(NnInt8, QuantizeRowsMatchesHandComputation)
{
  // Row 0: max 1 -> scale 1/127; 0.3 * 127 = 38.1 -> 38, 0.7 * 127 = 88.9 -> 89.
  // Row 1: max |-2| -> scale 2/127; 0.5 / s = 31.75 -> 32, 1.5 / s = 95.25 -> 95.
  // Row 2: all zero -> scale 0, q 0.
  const torch::Tensor w =
      torch::tensor({1.0f, -0.3f, 0.7f, 0.0f, -2.0f, 0.5f, 1.5f, -0.01f, 0.f, 0.f, 0.f, 0.f}).view({3, 4});
  const Int8Matrix m = quantizeRows(w, "w");
  EXPECT_EQ(values(m.q), (std::vector<int8_t>{127, -38, 89, 0, -127, 32, 95, -1, 0, 0, 0, 0}));
  EXPECT_FLOAT_EQ(m.scale[0].item<float>(), 1.0f / 127.0f);
  EXPECT_FLOAT_EQ(m.scale[1].item<float>(), 2.0f / 127.0f);
  EXPECT_EQ(m.scale[2].item<float>(), 0.0f);
  // Dequantized: q * scale, the zero row exactly zero.
  const torch::Tensor d = dequantizeRows(m);
  EXPECT_FLOAT_EQ(d[0][1].item<float>(), -38.0f / 127.0f);
  EXPECT_FLOAT_EQ(d[1][2].item<float>(), 95.0f * 2.0f / 127.0f);
  EXPECT_TRUE(torch::equal(d[2], torch::zeros({4})));
}

TEST(NnInt8, RoundTripErrorIsAtMostHalfAStep)
{
  torch::manual_seed(3);
  const torch::Tensor w = torch::randn({50, 333}) * torch::rand({50, 1}) * 10;
  const Int8Matrix m = quantizeRows(w, "w");
  EXPECT_EQ(m.q.abs().max().item<int>(), 127);  // every row uses the full range
  const torch::Tensor err = (dequantizeRows(m) - w).abs();
  // Half a step per row, plus fp32 rounding of the quotient and the product.
  const torch::Tensor bound = m.scale.unsqueeze(1) * (0.5 + 1e-5) + 1e-7 * w.abs();
  EXPECT_TRUE((err <= bound).all().item<bool>()) << (err - bound).max().item<double>();
  // The maximum of each row is exact up to fp32 rounding (q = +-127).
  EXPECT_LT((std::get<0>(dequantizeRows(m).abs().max(1)) - std::get<0>(w.abs().max(1))).abs().max().item<double>(),
            1e-5);
}

TEST(NnInt8, Bf16WeightsQuantizeAsTheirFp32Values)
{
  torch::manual_seed(4);
  const torch::Tensor w = torch::randn({300, 70}).to(torch::kBFloat16);
  const Int8Matrix a = quantizeRows(w, "w"), b = quantizeRows(w.to(torch::kFloat32), "w");
  EXPECT_TRUE(torch::equal(a.q, b.q));
  EXPECT_TRUE(torch::equal(a.scale, b.scale));
}

TEST(NnInt8, NonFiniteWeightsAreErrorsNamingTensorAndRow)
{
  for (const float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()})
  {
    torch::Tensor w = torch::ones({600, 5});  // rows in several quantization blocks
    w[517][3] = bad;
    w[400][0] = -bad;
    try
    {
      quantizeRows(w, "model.layers.2.mlp.up_proj.weight");
      FAIL() << "no error for a non-finite weight";
    }
    catch (const dh_vlm::Error& e)
    {
      EXPECT_EQ(e.field(), "model.layers.2.mlp.up_proj.weight");
      EXPECT_NE(std::string(e.what()).find("row 400"), std::string::npos) << e.what();  // the first bad row
    }
  }
  EXPECT_THROW(quantizeRows(torch::ones({4}), "w"), dh_vlm::Error);
  EXPECT_THROW(quantizeRows(torch::ones({4, 4}, torch::kInt32), "w"), dh_vlm::Error);
}

TEST(NnInt8, ActivationQuantizationMatchesDefinition)
{
  const torch::Tensor x = torch::tensor({0.5f, -4.0f, 1.0f, 0.0f, 0.0f, 0.0f}).view({2, 3});
  const Int8Matrix xq = quantizeActivationRows(x);
  // 0.5 / (4 / 127) = 15.875 -> 16, 1 / (4 / 127) = 31.75 -> 32; the zero row scale 0.
  EXPECT_EQ(values(xq.q), (std::vector<int8_t>{16, -127, 32, 0, 0, 0}));
  EXPECT_FLOAT_EQ(xq.scale[0].item<float>(), 4.0f / 127.0f);
  EXPECT_EQ(xq.scale[1].item<float>(), 0.0f);
}

TEST(NnInt8, ReferenceMatchesDequantizedMatmul)
{
  const Int8Matrix w = randomInt8(37, 45, 5);
  const torch::Tensor x = torch::randn({6, 45}), b = torch::randn({37});
  const torch::Tensor ref =
      (torch::matmul(x.to(torch::kFloat64), dequantizeRows(w).to(torch::kFloat64).t()) + b.to(torch::kFloat64))
          .to(torch::kFloat32);
  EXPECT_LT(relErr(int8GemmReference(x, w, b), ref, x, w), 1e-6);
  EXPECT_TRUE(torch::equal(int8GemmReference(x, w, b).select(1, 1), torch::full({6}, b[1].item<float>())));  // zero row
}

TEST(NnInt8, WidenKernelMatchesReference)
{
  for (const Shape& s : kFewShapes)
  {
    const Int8Matrix w = randomInt8(s.n, s.k, static_cast<uint64_t>(s.m * 1000 + s.n + s.k));
    const torch::Tensor x = torch::randn({s.m, s.k}), b = torch::randn({s.n});
    if (!cpuHasAvx2Fma())
    {
      EXPECT_THROW(int8GemmWidenAvx2(x, w, b), c10::Error);
      continue;
    }
    const torch::Tensor ref = int8GemmReference(x, w, b);
    EXPECT_LT(relErr(int8GemmWidenAvx2(x, w, b), ref, x, w), 1e-5) << s.m << "x" << s.n << "x" << s.k;
    EXPECT_LT(relErr(int8GemmWidenAvx2(x, w, torch::Tensor()), int8GemmReference(x, w, torch::Tensor()), x, w), 1e-5);
  }
}

TEST(NnInt8, DotKernelEqualsItsReference)
{
  // Integer sums are exact in both, and the scaling is the same expression: equal results.
  for (const Shape& s : kFewShapes)
  {
    const Int8Matrix w = randomInt8(s.n, s.k, static_cast<uint64_t>(s.m * 7 + s.n + s.k));
    const torch::Tensor x = torch::randn({s.m, s.k}), b = torch::randn({s.n});
    if (!cpuHasAvx2Fma())
    {
      EXPECT_THROW(int8GemmDotAvx2(x, w, b), c10::Error);
      continue;
    }
    EXPECT_TRUE(torch::equal(int8GemmDotAvx2(x, w, b), int8GemmDotReference(x, w, b)))
        << s.m << "x" << s.n << "x" << s.k;
  }
}

TEST(NnInt8, DotReferenceErrorIsBoundedByBothSteps)
{
  // Against x times the dequantized W, the only extra error is x's rounding, at most half of
  // its step sx per element: |x Wd^T - (xq sx) Wd^T| <= sx / 2 sum_j |Wd_j|.
  const Int8Matrix w = randomInt8(20, 300, 9);
  const torch::Tensor x = torch::randn({3, 300});
  const Int8Matrix xq = quantizeActivationRows(x);
  const torch::Tensor wd = dequantizeRows(w).to(torch::kFloat64);
  const torch::Tensor exact = torch::matmul(x.to(torch::kFloat64), wd.t());
  const torch::Tensor sx = xq.scale.to(torch::kFloat64).unsqueeze(1);
  const torch::Tensor bound = wd.abs().sum(1).unsqueeze(0) * sx / 2;
  const torch::Tensor err = (int8GemmDotReference(x, w, torch::Tensor()).to(torch::kFloat64) - exact).abs();
  EXPECT_TRUE((err <= bound * (1 + 1e-5) + 1e-6 * exact.abs()).all().item<bool>());
  EXPECT_GT(err.max().item<double>(), 0.0);  // the activation rounding is visible
}

TEST(NnInt8, PanelKernelMatchesReference)
{
  for (const Shape& s : kManyShapes)
  {
    const Int8Matrix w = randomInt8(s.n, s.k, static_cast<uint64_t>(s.m + s.n * 3 + s.k));
    const torch::Tensor x = torch::randn({s.m, s.k}), b = torch::randn({s.n});
    EXPECT_LT(relErr(int8GemmPanel(x, w, b), int8GemmReference(x, w, b), x, w), 1e-5)
        << s.m << "x" << s.n << "x" << s.k;
  }
  const Int8Matrix w = randomInt8(5, 9, 1);
  EXPECT_THROW(int8GemmPanel(torch::randn({3, 8}), w, torch::Tensor()), c10::Error);  // k mismatch
}

TEST(NnInt8, LinearDispatchesByRowCountAndKeepsLeadingDims)
{
  torch::NoGradGuard no_grad;  // applyLinear's inference dispatch (under grad mode it runs torch::linear)
  const Int8Matrix w = randomInt8(70, 90, 11);
  const torch::Tensor b = torch::randn({70});
  KernelChoice c;
  c.one_row = c.few_rows = cpuHasAvx2Fma() ? Kernel::Int8WidenAvx2 : Kernel::Int8Panel;
  c.many_rows = Kernel::Int8Panel;
  for (const int64_t rows : {1, 3, 8, 9, 32, 33, 100})
  {
    const torch::Tensor x = torch::randn({1, rows, 90});
    const torch::Tensor y = int8Linear(x, w, b, c);
    ASSERT_EQ(y.sizes().vec(), (std::vector<int64_t>{1, rows, 70}));
    EXPECT_LT(relErr(y[0], int8GemmReference(x[0], w, b), x[0], w), 1e-5) << rows;
  }
  KernelChoice wrong;  // a row-major kernel cannot take int8 weights
  EXPECT_THROW(int8Linear(torch::randn({2, 90}), w, b, wrong), c10::Error);
  // And the row-major dispatch refuses the int8 kernels (they need the scales).
  EXPECT_THROW(applyLinear(torch::randn({1, 90}), w.q, b, c), c10::Error);
}

TEST(NnInt8, RuleChoosesInt8KernelsForInt8Weights)
{
  ComputeOptions o;
  o.storage = torch::kInt8;
  o.tune = true;  // int8 matrices follow the rule anyway
  KernelSelector selector(o);
  const Int8Matrix w = randomInt8(64, 32, 2);
  for (const bool head : {false, true})
  {
    const KernelChoice c = selector.choose(w.q, torch::Tensor(), head);
    EXPECT_FALSE(c.packed);
    EXPECT_EQ(c.compute, torch::kFloat32);
    EXPECT_EQ(c.one_row, cpuHasAvx2Fma() ? Kernel::Int8WidenAvx2 : Kernel::Int8Panel);
    EXPECT_EQ(c.few_rows, c.one_row);
    EXPECT_EQ(c.many_rows, Kernel::Int8Panel);
  }
  o.compute = torch::kBFloat16;
  EXPECT_THROW(KernelSelector{o}, dh_vlm::Error);  // int8 weights compute in fp32
  EXPECT_EQ(parseDtype("int8", "storage"), torch::kInt8);
  EXPECT_EQ(dtypeName(torch::kInt8), "int8");
}
