// Fused inference ops (see fused_ops.h). Rows are independent, so they are split across
// the intra-op threads; the inner loops are plain C++ that the compiler vectorises.
#include "dh_vlm/nn/fused_ops.h"

#include <cmath>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
torch::Tensor rmsNormFused(const torch::Tensor& x_in, const torch::Tensor& weight, double eps)
{
  const int64_t h = x_in.size(-1);
  if (weight.numel() != h)
    throw Error("", "rmsNormFused",
                "weight has " + std::to_string(weight.numel()) + " values for " + std::to_string(h));
  const torch::Tensor x = x_in.to(torch::kFloat32).contiguous();
  const torch::Tensor w = weight.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty_like(x);
  const int64_t rows = x.numel() / std::max<int64_t>(h, 1);
  const float* xp = x.data_ptr<float>();
  const float* wp = w.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  at::parallel_for(0, rows, 16,
                   [&](int64_t r0, int64_t r1)
                   {
                     for (int64_t r = r0; r < r1; ++r)
                     {
                       const float* a = xp + r * h;
                       float* out = yp + r * h;
                       float ss = 0.0f;
#pragma omp simd reduction(+ : ss)
                       for (int64_t i = 0; i < h; ++i)
                         ss += a[i] * a[i];
                       const float inv = 1.0f / std::sqrt(ss / static_cast<float>(h) + static_cast<float>(eps));
#pragma omp simd
                       for (int64_t i = 0; i < h; ++i)
                         out[i] = a[i] * inv * wp[i];
                     }
                   });
  return y;
}

void ropeInPlace(torch::Tensor& x, const torch::Tensor& cos_in, const torch::Tensor& sin_in)
{
  if (x.dim() != 4 || x.scalar_type() != torch::kFloat32 || x.stride(3) != 1)
    throw Error("", "ropeInPlace", "x must be fp32 [B, T, heads, D] with a contiguous last dim");
  const int64_t b = x.size(0), t = x.size(1), heads = x.size(2), d = x.size(3), half = d / 2;
  if (cos_in.size(0) != b || cos_in.size(1) != t || cos_in.size(2) != d)
    throw Error("", "ropeInPlace", "tables must be [B, T, D] of x");
  const torch::Tensor c = cos_in.to(torch::kFloat32).contiguous(), s = sin_in.to(torch::kFloat32).contiguous();
  float* base = x.data_ptr<float>();
  const float* cp = c.data_ptr<float>();
  const float* sp = s.data_ptr<float>();
  at::parallel_for(0, b * t, 8,
                   [&](int64_t i0, int64_t i1)
                   {
                     for (int64_t i = i0; i < i1; ++i)
                     {
                       const int64_t bi = i / t, ti = i % t;
                       const float* ci = cp + i * d;
                       const float* si = sp + i * d;
                       for (int64_t hh = 0; hh < heads; ++hh)
                       {
                         float* v = base + bi * x.stride(0) + ti * x.stride(1) + hh * x.stride(2);
        // out = v * cos + rotate_half(v) * sin, rotate_half(v) = (-v2, v1)
#pragma omp simd
                         for (int64_t j = 0; j < half; ++j)
                         {
                           const float a = v[j], e = v[j + half];
                           v[j] = a * ci[j] - e * si[j];
                           v[j + half] = e * ci[j + half] + a * si[j + half];
                         }
                       }
                     }
                   });
}

}  // namespace nn
}  // namespace dh_vlm
