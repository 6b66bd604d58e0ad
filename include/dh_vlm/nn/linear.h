// One linear map y = x W^T (+ b) of the decoder, dispatched to the kernel chosen for its
// weight (kernel_selection.h): libtorch's GEMMs, the few-row AVX-512 and AVX2 kernels, or the
// packed-panel GEMM, with 16-bit weights converted or widened for the compute dtype.
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/packed_gemm.h"

namespace dh_vlm
{
namespace nn
{
enum class Kernel
{
  Linear,      // torch::linear (OpenBLAS sgemm for fp32; oneDNN inside ATen for bf16)
  Mv,          // torch::mv, one row only
  Onednn,      // torch::mkldnn_linear on the dense weight (oneDNN fp32/bf16 GEMM)
  FewRowF32,   // fewRowGemmF32: fp32 compute on fp32 or bf16 weights, <= kFewRows rows
  FewRowBf16,  // fewRowGemmBf16: bf16 compute on bf16 weights, <= kFewRows rows
  FewRowAvx2,  // fewRowGemmF32Avx2: fp32 on fp32 / bf16 weights without AVX-512, <= kAvx2FewRows rows
               // (the many-row kernel past them)
  // int8 weights (int8_kernels.h; they need the row scales, so they run through int8Linear):
  Int8WidenAvx2,  // int8GemmWidenAvx2: int8 widened to fp32, <= kInt8FewRows rows (panel past)
  Int8DotAvx2,    // int8GemmDotAvx2: int8 activations, integer dot products, <= kInt8FewRows rows
  Int8Panel,      // int8GemmPanel: fp32 panels dequantized per block, fp32 GEMM
};
const char* kernelName(Kernel k);

// The kernels of one weight matrix per input row count. A packed matrix runs the packed GEMM
// for every row count (its row-major form no longer exists in the plan).
struct KernelChoice
{
  torch::ScalarType compute = torch::kFloat32;
  Kernel one_row = Kernel::Linear;    // decode
  Kernel few_rows = Kernel::Linear;   // 2 .. kFewRows rows (second pass, a few logits)
  Kernel many_rows = Kernel::Linear;  // prefill
  bool packed = false;
  // Rates measured by --tune (0 when the rule chose): one / 16 / many rows.
  double gflops[3] = {0.0, 0.0, 0.0};
  double packed_gflops[3] = {0.0, 0.0, 0.0};
};

// y = x W^T (+ b) for x [..., in]: W [out, in] in its storage dtype, b fp32 or undefined.
// With `packed` defined, the packed GEMM (inference only); otherwise the chosen row-major
// kernel. Under grad mode, plain torch::linear (differentiable). Returns fp32 [..., out].
torch::Tensor applyLinear(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          const KernelChoice& choice, const PackedMatrix* packed = nullptr);

}  // namespace nn
}  // namespace dh_vlm
