// Inference-only fused forms of decoder operations (no autograd), each equal to its plain
// reference in ops.h: one pass over the data instead of a chain of libtorch ops, because in
// the few-token passes (decode, IDLE's second pass) the per-op dispatch, not arithmetic,
// dominated the non-GEMM time (about 40 small ops per layer).
#pragma once

#include <torch/torch.h>

namespace dh_vlm
{
namespace nn
{
// rmsNorm(x, weight, eps) for fp32 x [..., H] (any leading shape, contiguous last dim).
torch::Tensor rmsNormFused(const torch::Tensor& x, const torch::Tensor& weight, double eps);

// applyRope in place on x [B, T, heads, D] fp32 (the layout of a q or k slice of the
// projection output, before the head transpose; last dim contiguous), tables [B, T, D].
void ropeInPlace(torch::Tensor& x, const torch::Tensor& cos, const torch::Tensor& sin);

// groupedAttention for few query rows, output already in the o_proj input layout:
// q [B, T, H, D] (last dim contiguous), k and v [B, Hkv, S, D] (last dim contiguous, e.g.
// KV-cache views), allowed [B, T, S] bool -> [B, T, H * D] fp32. Rows with no visible key
// give the uniform average over all S keys, as the reference does. One pass per query row
// (scores, softmax, weighted sum) instead of ~10 libtorch ops; for many rows the batched
// matrix products of the reference are faster.
torch::Tensor attentionFused(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& allowed);

}  // namespace nn
}  // namespace dh_vlm
