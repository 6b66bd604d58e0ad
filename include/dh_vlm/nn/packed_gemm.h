// Packed-panel GEMM for inference: y[m, n] = x[m, k] W[n, k]^T (+ b) with W rearranged once,
// at load time, into panels of 32 output columns, so that every input row count (one decoded
// token, an 11-token second pass, a 128-token prefill) runs one register-blocked AVX-512
// kernel (AVX-512; on hosts with AVX2 + FMA only, AVX2 kernels for fp32 compute on the same
// panels) that streams the weights linearly. fp32 panels use FMA; bf16 panels hold (k, k+1)
// pairs for vdpbf16ps with fp32 accumulation, or, with fp32 compute, are widened to fp32 in
// registers (exact) for FMA on fp32 inputs: half the bytes of fp32 weights at fp32 accuracy
// of the activations, the natural form for bf16 checkpoints. The packed form replaces the
// row-major one in memory (unpackWeight restores it exactly), so it costs no extra RAM.
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
struct PackedMatrix
{
  // f32: [panels, k, 32]; bf16: [panels, kp / 2, 64] with kp = k rounded up to even and,
  // per k pair, the 32 columns' (w[n, 2i], w[n, 2i + 1]) interleaved. Columns past n are 0.
  torch::Tensor data;
  int64_t n = 0;  // output features (rows of W)
  int64_t k = 0;  // input features
  // A gate/up pair (packGated): 2 * ceil(n / 32) panels, gate panel j at 2j and up panel j
  // at 2j + 1, so that one thread computes both halves of 32 SwiGLU outputs at once.
  bool gated = false;
  // bf16 panels only: fp32 inputs and FMA on the widened weights instead of vdpbf16ps.
  bool f32_compute = false;
  bool defined() const
  {
    return data.defined();
  }
  torch::ScalarType type() const  // of the panels (the storage)
  {
    return data.scalar_type();
  }
  torch::ScalarType inputType() const  // of the inputs the kernels read (the compute dtype)
  {
    return f32_compute ? torch::kFloat32 : type();
  }
};

static constexpr int64_t kPanelWidth = 32;

// True where the packed kernels can run for panels of `storage` computing in `compute`
// (f32 and bf16 widened to f32: AVX512F or AVX2 + FMA; bf16: AVX512-BF16).
bool packedAvailable(torch::ScalarType storage, torch::ScalarType compute);
inline bool packedAvailable(torch::ScalarType type)
{
  return packedAvailable(type, type);
}
// W [n, k] (f32 or bf16, any strides) -> packed in the same dtype, computing in `compute`:
// the weight's dtype, or f32 for a bf16 weight.
PackedMatrix packWeight(const torch::Tensor& w, torch::ScalarType compute);
inline PackedMatrix packWeight(const torch::Tensor& w)
{
  return packWeight(w, w.scalar_type());
}
// The stacked [gate; up] matrix [2n, k] of a SwiGLU MLP as one gated matrix of n outputs.
PackedMatrix packGated(const torch::Tensor& gate_up, torch::ScalarType compute);
inline PackedMatrix packGated(const torch::Tensor& gate_up)
{
  return packGated(gate_up, gate_up.scalar_type());
}
// Exact inverse of packWeight (of packGated: the [2n, k] stack): contiguous, packed dtype.
torch::Tensor unpackWeight(const PackedMatrix& p);
// x [m, k] (any float dtype; converted to w.inputType()) -> y [m, n] fp32; bias fp32 [n]
// or undefined. Runs on the torch intra-op threads, split by panels.
torch::Tensor packedLinear(const torch::Tensor& x, const PackedMatrix& w, const torch::Tensor& bias);

// The building block of packedLinear for callers that split the work themselves (the
// few-row forward runs every op of a layer in one thread team): panels [p0, p1), i.e.
// output columns [32 p0, min(32 p1, n)), of y = a W^T + bias, or y += a W^T + bias with
// `accumulate`, on the calling thread. a: m rows of lda values in the panel dtype, lda =
// packedInputStride(w) columns of which the first k are the input (the rest zero); bias
// fp32 [n] or null; y fp32 rows of ldy. w must not be gated (packedGatedPanels).
void packedPanels(const void* a, int64_t m, int64_t lda, const PackedMatrix& w, const float* bias, bool accumulate,
                  float* y, int64_t ldy, int64_t p0, int64_t p1);
// Plain reference of packedLinear (any CPU): the unpacked weights times x (rounded to the
// compute dtype) with double sums, one output at a time; for the tests.
torch::Tensor packedLinearReference(const torch::Tensor& x, const PackedMatrix& w, const torch::Tensor& bias);
// SwiGLU of a gated pair: y[m, n] = silu(x Wgate^T) * (x Wup^T), fp32, without the [m, 2n]
// intermediate; and its panel range form (panels of the n outputs), as packedPanels.
torch::Tensor packedGatedLinear(const torch::Tensor& x, const PackedMatrix& w);
void packedGatedPanels(const void* a, int64_t m, int64_t lda, const PackedMatrix& w, float* y, int64_t ldy, int64_t p0,
                       int64_t p1);
// Panels of the output columns (a gated pair: of its n outputs).
inline int64_t packedPanelCount(const PackedMatrix& w)
{
  return w.gated ? w.data.size(0) / 2 : w.data.size(0);
}
// Row length of the input packedPanels reads (bf16: k rounded up to even).
int64_t packedInputStride(const PackedMatrix& w);
// One input row of n <= k fp32 values in w.inputType() (bf16: rounded to nearest even, as
// torch's conversion), written to out.
void toPanelInput(const float* x, int64_t n, const PackedMatrix& w, void* out);

}  // namespace nn
}  // namespace dh_vlm
