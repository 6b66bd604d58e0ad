// Row-major GEMMs for a few input rows (1 .. kFewRows): y[m, n] = x[m, k] W[n, k]^T (+ b),
// each weight row streamed once with AVX-512 (or AVX2 + FMA, fewRowGemmF32Avx2). The layer matrices run the
// packed-panel GEMM (packed_gemm.h) instead; these serve the vocabulary head, which is never packed because it shares
// its storage with the token embedding (docs/benchmarks.md has the measurements).
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
// Most input rows the few-row kernels (and the one-team forward) take.
constexpr int64_t kFewRows = 32;

// fp32 compute: W fp32, or bf16 widened to fp32 as it is loaded (exact; half the bytes and
// no fp32 copy of the matrix). x any float dtype (converted to fp32). Needs AVX-512F;
// throws c10::Error otherwise or for more than kFewRows rows.
torch::Tensor fewRowGemmF32(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);
// bf16 compute (vdpbf16ps, fp32 sums, fp32 bias): W bf16, x rounded to bf16. Needs
// AVX512-BF16.
torch::Tensor fewRowGemmBf16(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);

// Most input rows the AVX2 kernel below is chosen for (past them oneDNN's blocked GEMM, or
// the packed GEMM, does better).
constexpr int64_t kAvx2FewRows = 8;
// fp32 compute for hosts without AVX-512 (AVX2 + FMA) on an fp32 W, or a bf16 W widened to
// fp32 in registers as it streams (exact; half the bytes, no per-call fp32 copy of the
// matrix): tiles of 4 weight rows, each read from memory once and dotted with the input rows
// in pairs while it is in L1, split over the intra-op threads, so that a decode step runs at
// memory bandwidth (oneDNN reorders for every call there: 5-15x slower on 4 rows,
// docs/benchmarks.md). Any row count and k; x any float dtype. Throws c10::Error without
// AVX2 + FMA or for another W dtype.
torch::Tensor fewRowGemmF32Avx2(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);
// Plain reference of the few-row kernels: y = x W^T (+ b) with W widened to fp32 and double
// sums, one output at a time (for the tests; any CPU).
torch::Tensor fewRowGemmReference(const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& b);

}  // namespace nn
}  // namespace dh_vlm
