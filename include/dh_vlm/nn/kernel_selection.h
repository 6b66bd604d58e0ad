// Which kernel each weight matrix of the decoder runs, per input row count.
//
// By default a fixed rule per CPU feature set, derived from the measurements in
// docs/benchmarks.md, so that the same input gives the same numbers and the same speed on
// every run:
//   layer matrices (q/k/v stack, o, gate/up stack, down), Packing::Rule:
//     AVX-512F, fp32 compute on fp32 or bf16 weights   -> packed panels (FMA; bf16 widened)
//     AVX512-BF16, bf16 compute on bf16 weights        -> packed bf16 panels (vdpbf16ps)
//     AVX2 + FMA without AVX-512, fp32 compute on fp32 or bf16 weights
//                                                      -> the same packed panels, AVX2 kernels
//                                                         (bf16 widened in registers)
//     otherwise (f16 storage, Packing::Never, no AVX2) -> row-major: oneDNN (all OpenMP
//                                                         threads), but torch::mv for one row
//                                                         of a matrix under 4M weights (16-bit
//                                                         weights converted per call); with
//                                                         AVX2 + FMA (no AVX-512), 1 ..
//                                                         kAvx2FewRows rows of fp32 / bf16
//                                                         weights by FewRowAvx2
//   vocabulary head (never packed: it shares storage with the token embedding):
//     1 .. kFewRows rows: AVX-512F with fp32 compute on fp32/bf16 rows -> FewRowF32;
//                         AVX512-BF16 with bf16 compute on bf16 rows   -> FewRowBf16;
//                         AVX2 + FMA (no AVX-512), fp32 compute on fp32/bf16 rows
//                                                    -> FewRowAvx2 up to kAvx2FewRows rows;
//                         otherwise torch::mv for one row, torch::linear for more
//     more rows:          torch::linear
//   bf16 compute without AVX512-BF16 (or allow_bf16 = false) computes in fp32.
//   int8 weights (every matrix, vocabulary head included; fp32 compute only, also under tune):
//     1 .. kInt8FewRows rows: AVX2 + FMA -> Int8WidenAvx2; otherwise Int8Panel
//     more rows:              Int8Panel (int8_kernels.h)
// With ComputeOptions::tune the candidates are timed on each shape at load time instead
// (best of 3 batches at 1, 16 and 128 rows; the packed GEMM wins a matrix when its geometric
// mean speed-up over the best row-major kernel is above 1).
#pragma once

#include <map>
#include <string>
#include <tuple>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/linear.h"

namespace dh_vlm
{
namespace nn
{
class KernelSelector
{
public:
  explicit KernelSelector(const ComputeOptions& options);
  // The compute dtype every choice uses (bf16 falls back to f32 without CPU support).
  torch::ScalarType compute() const
  {
    return compute_;
  }
  // vocabulary_head: the (possibly tied) vocabulary projection: never packed, and tuned on
  // 8 rows instead of 128 (prompts ask for the logits of a few rows).
  KernelChoice choose(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head = false);
  // One line per shape with the chosen kernels (and the timed rates under --tune).
  std::string report() const;

private:
  KernelChoice rule(const torch::Tensor& weight, bool vocabulary_head) const;
  KernelChoice tuned(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head) const;
  bool canPack(const torch::Tensor& weight, bool vocabulary_head) const;

  ComputeOptions options_;
  torch::ScalarType compute_;
  // (out, in, vocabulary head) -> choice: equal shapes are decided (and timed) once.
  std::map<std::tuple<int64_t, int64_t, bool>, KernelChoice> cache_;
};

}  // namespace nn
}  // namespace dh_vlm
