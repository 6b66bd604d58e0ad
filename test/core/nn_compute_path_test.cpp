// Every linear kernel and storage/compute combination against a float64 reference, and the
// load-time selection (choice within the candidates, fp32 fallback without BF16).
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/compute_path.h"

using namespace dh_vlm::nn;

namespace
{
// Odd sizes: k not a multiple of 32, n not a multiple of 4 or 64 (kernel tails).
const int64_t kN = 203, kK = 100;

double relErr(const torch::Tensor& y, const torch::Tensor& ref)
{
  return ((y.to(torch::kFloat64) - ref).abs().max() / ref.abs().max()).item<double>();
}

torch::Tensor reference(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b)
{
  return torch::matmul(x.to(torch::kFloat64), w.to(torch::kFloat64).t()) + b.to(torch::kFloat64);
}
}  // namespace

TEST(NnComputePath, EveryKernelMatchesReference)
{
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  const torch::Tensor w = torch::randn({kN, kK}), b = torch::randn({kN});
  const torch::Tensor wb = w.to(torch::kBFloat16), wh = w.to(torch::kFloat16);
  for (int64_t rows : {1, 7, 40})  // decode, few-row tiles (edge tiles), GEMM
  {
    const torch::Tensor x = torch::randn({rows, kK});
    const torch::Tensor ref = reference(x, w, b);
    for (Kernel k : {Kernel::Linear, Kernel::Mv, Kernel::Onednn, Kernel::F32Dot})
    {
      KernelChoice c;
      c.decode = c.small = c.prefill = k;
      if (k == Kernel::F32Dot && !__builtin_cpu_supports("avx512f"))
        continue;
      EXPECT_LT(relErr(applyLinear(x, w, b, c), ref), 1e-5) << kernelName(k) << " rows " << rows;
      // 16-bit storage for fp32 compute (converted per call; bf16 widened in registers by the
      // fp32 dot kernel): exact products of the rounded weights.
      EXPECT_LT(relErr(applyLinear(x, wh, b, c), reference(x, wh, b)), 1e-5) << kernelName(k);
      EXPECT_LT(relErr(applyLinear(x, wb, b, c), reference(x, wb, b)), 1e-5) << kernelName(k);
    }
    if (!cpuHasBf16())
      continue;
    // bf16 compute rounds x to bf16 too: compare with the reference on rounded inputs.
    const torch::Tensor xb = x.to(torch::kBFloat16);
    const torch::Tensor ref_b = reference(xb, wb, b);
    for (Kernel k : {Kernel::Linear, Kernel::Mv, Kernel::Onednn, Kernel::Bf16Dot})
    {
      KernelChoice c;
      c.compute = torch::kBFloat16;
      c.decode = c.small = c.prefill = k;
      // Linear/oneDNN round bias and output to bf16 (rel. 2^-8); the dot kernel (up to 32 rows)
      // keeps fp32 sums and bias.
      const double tol = k == Kernel::Bf16Dot && rows <= KernelChoice::kSmallRows ? 1e-5 : 1e-2;
      EXPECT_LT(relErr(applyLinear(x, wb, b, c), ref_b), tol) << kernelName(k) << " rows " << rows;
    }
  }
}

TEST(NnComputePath, ShapeKeepsLeadingDims)
{
  torch::NoGradGuard ng;
  const torch::Tensor w = torch::randn({6, 4});
  KernelChoice c;
  const torch::Tensor y = applyLinear(torch::randn({2, 3, 4}), w, torch::Tensor(), c);
  EXPECT_EQ(y.sizes().vec(), (std::vector<int64_t>{2, 3, 6}));
}

TEST(NnComputePath, SelectorChoosesAmongCandidatesAndCaches)
{
  torch::NoGradGuard ng;
  ComputeOptions o;
  KernelSelector s(o);
  const torch::Tensor w = torch::randn({64, 32});
  const KernelChoice c = s.choose(w, torch::Tensor());
  EXPECT_EQ(c.compute, torch::kFloat32);
  EXPECT_NE(c.prefill, Kernel::Mv);  // Mv handles one row only
  EXPECT_GT(c.decode_gflops, 0.0);
  EXPECT_GT(c.prefill_gflops, 0.0);
  EXPECT_NE(s.report().find("64x32 f32"), std::string::npos);
  const KernelChoice again = s.choose(torch::randn({64, 32}), torch::Tensor());
  EXPECT_EQ(again.decode_gflops, c.decode_gflops);  // same shape: cached, not re-timed
}

TEST(NnComputePath, Bf16FallsBackToFp32WithoutCpuSupport)
{
  ComputeOptions o;
  o.compute = torch::kBFloat16;
  o.storage = torch::kBFloat16;
  o.allow_bf16 = false;
  o.measure = false;
  EXPECT_EQ(KernelSelector(o).choose(torch::randn({8, 8}), torch::Tensor()).compute, torch::kFloat32);
  o.allow_bf16 = true;
  EXPECT_EQ(KernelSelector(o).choose(torch::randn({8, 8}), torch::Tensor()).compute,
            cpuHasBf16() ? torch::kBFloat16 : torch::kFloat32);
  o.compute = torch::kFloat16;
  EXPECT_THROW(KernelSelector{o}, dh_vlm::Error);
}

TEST(NnComputePath, ParseDtype)
{
  EXPECT_EQ(parseDtype("bf16", "--dtype"), torch::kBFloat16);
  EXPECT_EQ(parseDtype("f16", "--dtype"), torch::kFloat16);
  EXPECT_EQ(parseDtype("f32", "--dtype"), torch::kFloat32);
  try
  {
    parseDtype("int8", "--dtype");
    FAIL();
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("--dtype: unknown dtype 'int8'"), std::string::npos);
  }
}
