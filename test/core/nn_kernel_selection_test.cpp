// Every linear kernel and storage/compute combination against a float64 reference, the
// kernel rule per CPU feature set, the load-time tuner, and the fp32 fallback without BF16.
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/few_row_kernels.h"
#include "dh_vlm/nn/kernel_selection.h"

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

TEST(NnComputePath, RowMajorKernelsMatchReference)
{
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  const torch::Tensor w = torch::randn({kN, kK}), b = torch::randn({kN});
  const torch::Tensor wb = w.to(torch::kBFloat16), wh = w.to(torch::kFloat16);
  for (int64_t rows : {1, 7, 40})  // decode, few rows, GEMM
  {
    const torch::Tensor x = torch::randn({rows, kK});
    const torch::Tensor ref = reference(x, w, b);
    for (Kernel k : {Kernel::Linear, Kernel::Mv, Kernel::Onednn})
    {
      KernelChoice c;
      c.one_row = c.few_rows = c.many_rows = k;
      EXPECT_LT(relErr(applyLinear(x, w, b, c), ref), 1e-5) << kernelName(k) << " rows " << rows;
      // 16-bit storage for fp32 compute (converted per call): exact products of the rounded weights.
      EXPECT_LT(relErr(applyLinear(x, wh, b, c), reference(x, wh, b)), 1e-5) << kernelName(k);
      EXPECT_LT(relErr(applyLinear(x, wb, b, c), reference(x, wb, b)), 1e-5) << kernelName(k);
    }
  }
}

TEST(NnComputePath, FewRowF32MatchesReference)
{
  if (!cpuHasAvx512())
    GTEST_SKIP() << "the few-row fp32 kernel needs AVX-512F, which this CPU lacks";
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  const torch::Tensor w = torch::randn({kN, kK}), b = torch::randn({kN});
  const torch::Tensor wb = w.to(torch::kBFloat16);
  KernelChoice c;
  c.one_row = c.few_rows = c.many_rows = Kernel::FewRowF32;
  for (int64_t rows :
       {int64_t{1}, int64_t{7}, kFewRows, int64_t{40}})  // one row, edge tiles, the limit, beyond (falls back)
  {
    const torch::Tensor x = torch::randn({rows, kK});
    EXPECT_LT(relErr(applyLinear(x, w, b, c), reference(x, w, b)), 1e-5) << rows;
    // bf16 weights widened in registers: exact products of the rounded weights.
    EXPECT_LT(relErr(applyLinear(x, wb, b, c), reference(x, wb, b)), 1e-5) << rows;
  }
  EXPECT_THROW(fewRowGemmF32(torch::randn({kFewRows + 1, kK}), w, b), c10::Error);
}

TEST(NnComputePath, Bf16KernelsMatchReference)
{
  if (!cpuHasBf16())
    GTEST_SKIP() << "bf16 compute needs AVX512-BF16, which this CPU lacks";
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  const torch::Tensor w = torch::randn({kN, kK}), b = torch::randn({kN});
  const torch::Tensor wb = w.to(torch::kBFloat16);
  for (int64_t rows : {1, 7, 40})
  {
    // bf16 compute rounds x to bf16 too: compare with the reference on rounded inputs.
    const torch::Tensor x = torch::randn({rows, kK});
    const torch::Tensor ref_b = reference(x.to(torch::kBFloat16), wb, b);
    for (Kernel k : {Kernel::Linear, Kernel::Mv, Kernel::Onednn, Kernel::FewRowBf16})
    {
      KernelChoice c;
      c.compute = torch::kBFloat16;
      c.one_row = c.few_rows = c.many_rows = k;
      // Linear/oneDNN round bias and output to bf16 (rel. 2^-8); the few-row kernel (up to
      // kFewRows rows) keeps fp32 sums and bias.
      const double tol = k == Kernel::FewRowBf16 && rows <= kFewRows ? 1e-5 : 1e-2;
      EXPECT_LT(relErr(applyLinear(x, wb, b, c), ref_b), tol) << kernelName(k) << " rows " << rows;
    }
  }
}

TEST(NnComputePath, RuleFollowsTheCpuFeatureTable)
{
  // The documented rule of kernel_selection.h, for this CPU.
  const torch::Tensor w = torch::randn({64, 32});
  ComputeOptions o;
  KernelSelector s(o);
  const KernelChoice layer = s.choose(w, torch::Tensor());
  // Packed with AVX-512F, and with AVX2 + FMA (the AVX2 panel kernels).
  const bool avx2 = !cpuHasAvx512() && cpuHasAvx2Fma();
  EXPECT_EQ(layer.packed, cpuHasAvx512() || avx2);
  // Used where not packed: a small matrix's one row by GEMV, more rows by oneDNN, a large
  // matrix by oneDNN throughout.
  EXPECT_EQ(layer.one_row, Kernel::Mv);
  EXPECT_EQ(layer.few_rows, Kernel::Onednn);
  EXPECT_EQ(layer.many_rows, Kernel::Onednn);
  EXPECT_EQ(s.choose(torch::zeros({4096, 1024}), torch::Tensor()).one_row, Kernel::Onednn);
  const KernelChoice head = s.choose(w, torch::Tensor(), /*vocabulary_head=*/true);
  EXPECT_FALSE(head.packed);
  EXPECT_EQ(head.one_row, cpuHasAvx512() ? Kernel::FewRowF32 : avx2 ? Kernel::FewRowAvx2 : Kernel::Mv);
  EXPECT_EQ(head.few_rows, cpuHasAvx512() ? Kernel::FewRowF32 : avx2 ? Kernel::FewRowAvx2 : Kernel::Linear);
  EXPECT_EQ(head.many_rows, Kernel::Linear);
  EXPECT_EQ(head.gflops[0], 0.0);  // nothing timed
  // bf16 weights with fp32 compute: packed (widened) and the widening head kernel.
  const KernelChoice wide = s.choose(w.to(torch::kBFloat16), torch::Tensor());
  EXPECT_EQ(wide.packed, cpuHasAvx512() || avx2);
  EXPECT_EQ(s.choose(w.to(torch::kBFloat16), torch::Tensor(), true).one_row, cpuHasAvx512() ? Kernel::FewRowF32
                                                                             : avx2         ? Kernel::FewRowAvx2
                                                                                            : Kernel::Mv);
  // f16 weights: no panels, torch::linear (converted per call).
  KernelSelector s16(o);
  EXPECT_FALSE(s16.choose(w.to(torch::kFloat16), torch::Tensor()).packed);
  // Packing::Never keeps everything row-major (without AVX-512, a few rows by the AVX2 kernel).
  o.packing = Packing::Never;
  const KernelChoice row_major = KernelSelector(o).choose(w, torch::Tensor());
  EXPECT_FALSE(row_major.packed);
  EXPECT_EQ(row_major.one_row, avx2 ? Kernel::FewRowAvx2 : Kernel::Mv);
  EXPECT_EQ(row_major.few_rows, avx2 ? Kernel::FewRowAvx2 : Kernel::Onednn);
  // bf16 compute with BF16: packed bf16 panels and the bf16 head kernel.
  if (cpuHasBf16())
  {
    ComputeOptions b;
    b.storage = b.compute = torch::kBFloat16;
    KernelSelector sb(b);
    EXPECT_TRUE(sb.choose(w.to(torch::kBFloat16), torch::Tensor()).packed);
    EXPECT_EQ(sb.choose(w.to(torch::kBFloat16), torch::Tensor(), true).one_row, Kernel::FewRowBf16);
  }
  // Deterministic: a second selector decides the same.
  KernelSelector again{ComputeOptions()};
  EXPECT_EQ(again.choose(w, torch::Tensor(), true).one_row, head.one_row);
  EXPECT_NE(again.report().find("64x32 vocabulary head f32"), std::string::npos) << again.report();
}

TEST(NnComputePath, ShapeKeepsLeadingDims)
{
  torch::NoGradGuard ng;
  const torch::Tensor w = torch::randn({6, 4});
  KernelChoice c;
  const torch::Tensor y = applyLinear(torch::randn({2, 3, 4}), w, torch::Tensor(), c);
  EXPECT_EQ(y.sizes().vec(), (std::vector<int64_t>{2, 3, 6}));
}

TEST(NnComputePath, TunerChoosesAmongCandidatesAndCaches)
{
  torch::NoGradGuard ng;
  ComputeOptions o;
  o.tune = true;
  KernelSelector s(o);
  const torch::Tensor w = torch::randn({64, 32});
  const KernelChoice c = s.choose(w, torch::Tensor());
  EXPECT_EQ(c.compute, torch::kFloat32);
  EXPECT_NE(c.many_rows, Kernel::Mv);       // Mv handles one row only
  EXPECT_NE(c.one_row, Kernel::FewRowF32);  // few-row kernels serve the vocabulary head only
  EXPECT_GT(c.gflops[0], 0.0);
  EXPECT_GT(c.gflops[2], 0.0);
  EXPECT_EQ(c.packed_gflops[0] > 0.0, packedAvailable(torch::kFloat32));  // packed timed where it can run
  EXPECT_NE(s.report().find("64x32 f32"), std::string::npos);
  EXPECT_NE(s.report().find("tuned"), std::string::npos);
  const KernelChoice again = s.choose(torch::randn({64, 32}), torch::Tensor());
  EXPECT_EQ(again.gflops[0], c.gflops[0]);  // same shape: cached, not re-timed
}

TEST(NnComputePath, Bf16FallsBackToFp32WithoutCpuSupport)
{
  ComputeOptions o;
  o.compute = torch::kBFloat16;
  o.storage = torch::kBFloat16;
  o.allow_bf16 = false;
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
  EXPECT_EQ(parseDtype("int8", "--dtype"), torch::kInt8);  // the int8 weight storage
  try
  {
    parseDtype("int4", "--dtype");
    FAIL();
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("--dtype: unknown dtype 'int4'"), std::string::npos);
  }
}

TEST(NnComputePath, Avx2FewRowKernelEqualsTorchLinear)
{
  if (!cpuHasAvx2Fma())
    GTEST_SKIP() << "no AVX2 + FMA on this CPU";
  torch::NoGradGuard ng;
  torch::manual_seed(3);
  // k not a multiple of 8 (the scalar tail), row counts across the groups of 4, with and
  // without bias; the reference is torch::linear in double precision.
  for (int64_t k : {37, 64, 203})
    for (int64_t m : {1, 3, 4, 5, 8, 9})
    {
      const torch::Tensor w = torch::randn({53, k});
      const torch::Tensor x = torch::randn({m, k});
      const torch::Tensor b = torch::randn({53});
      const torch::Tensor ref = torch::linear(x.to(torch::kFloat64), w.to(torch::kFloat64), b.to(torch::kFloat64));
      const torch::Tensor y = fewRowGemmF32Avx2(x, w, b);
      ASSERT_EQ(y.sizes(), ref.sizes());
      EXPECT_LT((y.to(torch::kFloat64) - ref).abs().max().item<double>(), 1e-4) << "k " << k << " m " << m;
      const torch::Tensor y0 = fewRowGemmF32Avx2(x, w, torch::Tensor());
      EXPECT_LT((y0.to(torch::kFloat64) - (ref - b.to(torch::kFloat64))).abs().max().item<double>(), 1e-4);
    }
  // Dispatch: past kAvx2FewRows rows applyLinear falls back to oneDNN with the same result.
  KernelChoice c;
  c.one_row = c.few_rows = Kernel::FewRowAvx2;
  c.many_rows = Kernel::Onednn;
  const torch::Tensor w = torch::randn({40, 24});
  const torch::Tensor x = torch::randn({kAvx2FewRows + 3, 24});
  EXPECT_TRUE(torch::allclose(applyLinear(x, w, torch::Tensor(), c), torch::linear(x, w), 1e-4, 1e-5));
  EXPECT_THROW(fewRowGemmF32Avx2(x, w.to(torch::kFloat16), torch::Tensor()), c10::Error);
}
