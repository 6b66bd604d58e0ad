// int8 weights, the on-board storage mode: symmetric per-output-row quantization of a weight
// matrix (done at load from fp32 or bf16 tensors), and the kernels that multiply fp32
// activations by it, each beside the plain reference it is tested against:
//   int8GemmWidenAvx2  few rows (decode, a second pass): each weight row streamed once per
//                      group of up to 8 input rows, int8 widened to fp32 in registers, fp32 FMAs;
//   int8GemmDotAvx2    the same with the input rows quantized to int8 per row too and integer
//                      dot products (vpmaddubsw / vpmaddwd, exact int32 sums);
//   int8GemmPanel      many rows (prefill): blocks of weight rows dequantized into an L2-sized
//                      fp32 panel per thread, then an fp32 GEMM on it.
// The kernel rule (kernel_selection.h) and docs/model.md say which one runs where.
#pragma once

#include <string>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/linear.h"

namespace dh_vlm
{
namespace nn
{
// W ~ diag(scale) q: q int8 [n, k] in [-127, 127], scale fp32 [n] = max_j |W[r, j]| / 127
// (0 for an all-zero row, whose q is then all 0: the row dequantizes to exact zeros).
struct Int8Matrix
{
  torch::Tensor q;      // int8 [n, k], contiguous
  torch::Tensor scale;  // fp32 [n]
  bool defined() const
  {
    return q.defined();
  }
  int64_t rows() const
  {
    return q.size(0);
  }
  int64_t cols() const
  {
    return q.size(1);
  }
};

// Quantizes a 2-D float matrix (fp32, bf16 or f16) row by row: q = round(W / scale) (half away
// from zero), clamped to [-127, 127]. A non-finite weight is a dh_vlm::Error naming `name`
// and the row (a NaN would make the row's scale NaN and every output of that row NaN).
Int8Matrix quantizeRows(const torch::Tensor& weight, const std::string& name);
// diag(scale) q as fp32 [n, k].
torch::Tensor dequantizeRows(const Int8Matrix& m);

// Most input rows the few-row kernels are chosen for (kernel_selection.h): each streams the
// weights once per 8 input rows, so past 8 the panel GEMM is the better choice.
constexpr int64_t kInt8FewRows = 8;

// y[m, n] = x[m, k] (diag(scale) q)^T (+ b) with fp32 sums: the plain reference of the widening
// and panel kernels (double accumulation, one output at a time).
torch::Tensor int8GemmReference(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b);
// The widening AVX2 + FMA kernel; any m, k. Throws c10::Error without AVX2 + FMA.
torch::Tensor int8GemmWidenAvx2(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b);

// Per-row int8 quantization of activations, as int8GemmDot* use it: xq = round(x / sx),
// sx = max_j |x[i, j]| / 127 (0 for a zero row). Returns {xq int8 [m, k], sx fp32 [m]}.
Int8Matrix quantizeActivationRows(const torch::Tensor& x);
// y[i, r] = (sum_j xq[i, j] q[r, j]) sx[i] scale[r] (+ b): the plain reference of the integer
// kernel (exact int64 sums).
torch::Tensor int8GemmDotReference(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b);
// The integer AVX2 kernel: same quantization of x as the reference, int32 sums (exact for
// k < 2^31 / 127^2 = 133,000). Throws c10::Error without AVX2 or for a larger k.
torch::Tensor int8GemmDotAvx2(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b);

// The many-row kernel: per thread, blocks of weight rows dequantized into an fp32 panel of
// about 256 KB (kept in L2) and multiplied with libtorch's fp32 GEMM; same sums as
// int8GemmReference up to fp32 rounding. Plain C++ (any CPU).
torch::Tensor int8GemmPanel(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b);

// y = x W^T (+ b) for x [..., k] with the kernel `choice` names for the row count (one_row,
// few_rows up to kFewRows, many_rows), a few-row kernel past kInt8FewRows rows falling back to
// the panel. Returns fp32 [..., n]. Inference only (no autograd through int8 weights).
torch::Tensor int8Linear(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b,
                         const KernelChoice& choice);

}  // namespace nn
}  // namespace dh_vlm
