// Tensor operations of the Qwen2 decoder, written once and shared by inference and training
// (all differentiable): RMSNorm, rotary embeddings (rotate-half form), grouped-query
// attention with an explicit position/padding mask, SwiGLU.
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
// x * rsqrt(mean(x^2, last dim) + eps) * weight, computed in float32.
torch::Tensor rmsNorm(const torch::Tensor& x, const torch::Tensor& weight, double eps);

// cos and sin tables [B, T, head_dim] for integer positions [B, T]:
// angle(p, i) = p * theta^(-2 (i mod head_dim/2) / head_dim), the two halves repeated.
std::pair<torch::Tensor, torch::Tensor> ropeTables(const torch::Tensor& positions, int64_t head_dim, double theta);
// (-x2, x1) for x = (x1, x2) split at the middle of the last dim.
torch::Tensor rotateHalf(const torch::Tensor& x);
// x [B, H, T, D] rotated: x * cos + rotateHalf(x) * sin, tables [B, T, D].
torch::Tensor applyRope(const torch::Tensor& x, const torch::Tensor& cos, const torch::Tensor& sin);

// allowed[b, t, s] = key s is visible from query t: key_pos <= query_pos and key_valid
// (key_valid [B, S] bool, may be undefined = all valid).
torch::Tensor attentionMask(const torch::Tensor& query_pos, const torch::Tensor& key_pos,
                            const torch::Tensor& key_valid);
// Scaled dot-product attention with grouped K/V heads: q [B, H, T, D], k and v [B, Hkv, S, D]
// with H a multiple of Hkv (query head h reads K/V head h / (H / Hkv)), allowed [B, T, S].
// Returns [B, H, T, D]. Rows with no visible key yield a uniform average, never NaN.
torch::Tensor groupedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& allowed);
// silu(gate) * up.
torch::Tensor swiglu(const torch::Tensor& gate, const torch::Tensor& up);

}  // namespace nn
}  // namespace dh_vlm
