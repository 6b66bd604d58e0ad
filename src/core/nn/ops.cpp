// Qwen2 decoder operations on libtorch.
#include "dh_vlm/nn/ops.h"

namespace dh_vlm
{
namespace nn
{
torch::Tensor rmsNorm(const torch::Tensor& x, const torch::Tensor& weight, double eps)
{
  const torch::Tensor xf = x.to(torch::kFloat32);
  const torch::Tensor inv = torch::rsqrt(xf.pow(2).mean(-1, true) + eps);
  return xf * inv * weight.to(torch::kFloat32);
}

std::pair<torch::Tensor, torch::Tensor> ropeTables(const torch::Tensor& positions, int64_t head_dim, double theta)
{
  // Angles in double: positions up to 32k times frequencies near 1 keep full float precision.
  const int64_t half = head_dim / 2;
  const auto dopt = torch::TensorOptions().dtype(torch::kFloat64);
  const torch::Tensor inv_freq =
      torch::pow(theta, -torch::arange(0, half, dopt) * (2.0 / static_cast<double>(head_dim)));
  const torch::Tensor angles = positions.to(torch::kFloat64).unsqueeze(-1) * inv_freq;  // [B, T, half]
  const torch::Tensor emb = torch::cat({angles, angles}, -1);
  return {emb.cos().to(torch::kFloat32), emb.sin().to(torch::kFloat32)};
}

torch::Tensor rotateHalf(const torch::Tensor& x)
{
  const int64_t half = x.size(-1) / 2;
  return torch::cat({-x.narrow(-1, half, half), x.narrow(-1, 0, half)}, -1);
}

torch::Tensor applyRope(const torch::Tensor& x, const torch::Tensor& cos, const torch::Tensor& sin)
{
  return x * cos.unsqueeze(1) + rotateHalf(x) * sin.unsqueeze(1);
}

torch::Tensor attentionMask(const torch::Tensor& query_pos, const torch::Tensor& key_pos,
                            const torch::Tensor& key_valid)
{
  torch::Tensor allowed = key_pos.unsqueeze(1) <= query_pos.unsqueeze(2);  // [B, T, S]
  if (key_valid.defined())
    allowed = allowed.logical_and(key_valid.unsqueeze(1));
  return allowed;
}

torch::Tensor groupedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& allowed)
{
  const int64_t b = q.size(0), h = q.size(1), t = q.size(2), d = q.size(3);
  const int64_t hkv = k.size(1), s = k.size(2);
  const int64_t group = h / hkv;
  // Query heads of one group share a K/V head: fold them into the query-row dimension
  // ([B, Hkv, G*T, D]) instead of copying K and V G times.
  const torch::Tensor qg = q.reshape({b, hkv, group * t, d});
  torch::Tensor scores = torch::matmul(qg, k.transpose(-1, -2)) * (1.0 / std::sqrt(static_cast<double>(d)));
  scores = scores.view({b, hkv, group, t, s});
  // A large finite fill (not -inf) keeps rows without any visible key finite.
  scores = scores.masked_fill(allowed.logical_not().view({b, 1, 1, t, s}), -1e30);
  const torch::Tensor probs = torch::softmax(scores, -1).view({b, hkv, group * t, s});
  return torch::matmul(probs, v).view({b, h, t, d});
}

torch::Tensor swiglu(const torch::Tensor& gate, const torch::Tensor& up)
{
  return torch::silu(gate) * up;
}

}  // namespace nn
}  // namespace dh_vlm
