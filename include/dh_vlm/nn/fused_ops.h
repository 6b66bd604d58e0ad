// Inference-only fused forms of decoder operations (no autograd), each equal to its plain
// reference in ops.h: one pass over the data instead of a chain of libtorch ops, because in
// the few-token passes (decode, IDLE's second pass) the per-op dispatch, not arithmetic,
// dominated the non-GEMM time (about 40 small ops per layer).
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
// Row kernels of the ops below, on raw fp32 memory, for callers that split the work
// themselves (the one-team forward of qwen2_team_forward.cpp runs a whole layer in one region).
// rmsNorm of one row of h values.
void rmsNormRow(const float* x, const float* weight, int64_t h, float eps, float* out);
// RoPE in place on one head vector of d values (rotate-half form) with its cos/sin rows.
void ropeRow(float* v, const float* cos, const float* sin, int64_t d);
// Softmax attention of one query row q [d] over s keys/values (rows k_stride / v_stride
// apart); visible [s] marks the keys it may see (none: uniform average, as the reference).
// scratch holds s + 16 floats. AVX-512 (d a multiple of 16), AVX2 + FMA (d a multiple of 8),
// otherwise attendRowReference.
void attendRow(const float* q, const float* k, int64_t k_stride, const float* v, int64_t v_stride, const bool* visible,
               int64_t s, int64_t d, float scale, float* scratch, float* out);
// The plain scalar form of attendRow (any d, std::exp), the reference its vector forms are
// tested against.
void attendRowReference(const float* q, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                        const bool* visible, int64_t s, int64_t d, float scale, float* scratch, float* out);
// attendRow for nq query rows that share one K/V head (the query heads of a GQA group, for
// any tokens): row r reads q[r], sees the keys visible[r] marks and writes out[r]. The keys
// are transposed once so that the scores come 16 at a time from plain FMAs, without a
// horizontal sum per key, and each value row is loaded once for 6 query rows.
void attendGroup(const float* const* q, int64_t nq, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                 const bool* const* visible, int64_t s, int64_t d, float scale, float* const* out);
// exp(x[i]) for x[i] <= 0 into out (the vectorised exp of the attention softmax: 2^n e^r with
// a degree-7 polynomial, below 6e-9 relative truncation; inputs below -87 flush towards 0).
// AVX-512F or AVX2 + FMA (c10::Error otherwise); exposed so that it is tested against std::exp.
void expNonPositiveRow(const float* x, int64_t n, float* out);
// silu(gate) * up over n values.
void swigluRow(const float* gate, const float* up, int64_t n, float* out);

// swiglu(gate, up) of ops.h for fp32 tensors of one shape (contiguous last dim).
torch::Tensor swigluFused(const torch::Tensor& gate, const torch::Tensor& up);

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
