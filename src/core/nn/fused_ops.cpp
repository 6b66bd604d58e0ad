// Fused inference ops (see fused_ops.h). Rows are independent, so they are split across
// the intra-op threads; the inner loops are plain C++ that the compiler vectorises.
#include "dh_vlm/nn/fused_ops.h"

#include "dh_vlm/nn/cpu_features.h"

#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
void rmsNormRow(const float* x, const float* weight, int64_t h, float eps, float* out)
{
  float ss = 0.0f;
#pragma omp simd reduction(+ : ss)
  for (int64_t i = 0; i < h; ++i)
    ss += x[i] * x[i];
  const float inv = 1.0f / std::sqrt(ss / static_cast<float>(h) + eps);
#pragma omp simd
  for (int64_t i = 0; i < h; ++i)
    out[i] = x[i] * inv * weight[i];
}

void ropeRow(float* v, const float* cos, const float* sin, int64_t d)
{
  const int64_t half = d / 2;
  // out = v * cos + rotate_half(v) * sin, rotate_half(v) = (-v2, v1)
#pragma omp simd
  for (int64_t j = 0; j < half; ++j)
  {
    const float a = v[j], e = v[j + half];
    v[j] = a * cos[j] - e * sin[j];
    v[j + half] = e * cos[j + half] + a * sin[j + half];
  }
}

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
                       rmsNormRow(xp + r * h, wp, h, static_cast<float>(eps), yp + r * h);
                   });
  return y;
}

void ropeInPlace(torch::Tensor& x, const torch::Tensor& cos_in, const torch::Tensor& sin_in)
{
  if (x.dim() != 4 || x.scalar_type() != torch::kFloat32 || x.stride(3) != 1)
    throw Error("", "ropeInPlace", "x must be fp32 [B, T, heads, D] with a contiguous last dim");
  const int64_t b = x.size(0), t = x.size(1), heads = x.size(2), d = x.size(3);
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
                         ropeRow(base + bi * x.stride(0) + ti * x.stride(1) + hh * x.stride(2), ci, si, d);
                     }
                   });
}

namespace
{
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // GCC bug 105593 (AVX-512 reductions)
#pragma GCC diagnostic ignored "-Wuninitialized"

// exp(x) for x <= 0 (scores minus their maximum), 16 lanes: 2^n * e^r with n = round(x /
// ln 2), |r| <= ln 2 / 2, e^r by its degree-7 Taylor polynomial (truncation below 6e-9
// relative), 2^n applied by vscalefps. Inputs below -87 flush towards 0.
__attribute__((target("avx512f"))) inline __m512 expNonPositive(__m512 x)
{
  x = _mm512_max_ps(x, _mm512_set1_ps(-87.0f));
  const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  // r = x - n ln2 with ln2 split in a high and a low part (Cody-Waite), exact enough in fp32.
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693145751953125f), x);
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(1.428606765330187e-06f), r);
  __m512 p = _mm512_set1_ps(1.0f / 5040.0f);
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 720.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 120.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 24.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f / 6.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(0.5f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0f));
  return _mm512_scalef_ps(p, n);
}

// One query row against s keys (d a multiple of 16): scores, softmax, weighted sum into o.
// visible == nullptr: every key counts with the same score (the no-visible-key case).
__attribute__((target("avx512f"))) void attendRowAvx512(const float* q, const float* kb, int64_t ks, const float* vb,
                                                        int64_t vs, const bool* visible, int64_t s, int64_t d,
                                                        float scale, float* score, float* o)
{
  float m = -std::numeric_limits<float>::infinity();
  for (int64_t j = 0; j < s; ++j)
  {
    if (visible != nullptr && !visible[j])
    {
      score[j] = -std::numeric_limits<float>::infinity();
      continue;
    }
    if (visible == nullptr)
    {
      score[j] = 0.0f;
      m = 0.0f;
      continue;
    }
    const float* kj = kb + j * ks;
    __m512 acc = _mm512_setzero_ps();
    for (int64_t i = 0; i < d; i += 16)
      acc = _mm512_fmadd_ps(_mm512_loadu_ps(q + i), _mm512_loadu_ps(kj + i), acc);
    score[j] = _mm512_reduce_add_ps(acc) * scale;
    m = std::max(m, score[j]);
  }
  // Probabilities, 16 at a time (masked keys: exp(-inf - m) -> max(-87) -> ~0, then zeroed).
  __m512 sum16 = _mm512_setzero_ps();
  const __m512 mv = _mm512_set1_ps(m);
  for (int64_t j = 0; j < s; j += 16)
  {
    const __mmask16 lanes = static_cast<__mmask16>(s - j >= 16 ? 0xFFFF : (1u << (s - j)) - 1u);
    const __m512 x = _mm512_maskz_loadu_ps(lanes, score + j);
    const __mmask16 live =
        _mm512_mask_cmp_ps_mask(lanes, x, _mm512_set1_ps(-std::numeric_limits<float>::infinity()), _CMP_NEQ_OQ);
    const __m512 p = _mm512_maskz_mov_ps(live, expNonPositive(_mm512_sub_ps(x, mv)));
    _mm512_mask_storeu_ps(score + j, lanes, p);
    sum16 = _mm512_add_ps(sum16, p);
  }
  const float inv = 1.0f / _mm512_reduce_add_ps(sum16);
  for (int64_t i = 0; i < d; i += 64)
  {
    // Up to 4 accumulators (64 values of the head) per pass over the keys.
    const int64_t w = std::min<int64_t>(64, d - i);
    __m512 a0 = _mm512_setzero_ps(), a1 = _mm512_setzero_ps(), a2 = _mm512_setzero_ps(), a3 = _mm512_setzero_ps();
    for (int64_t j = 0; j < s; ++j)
    {
      if (score[j] == 0.0f)
        continue;
      const __m512 p = _mm512_set1_ps(score[j]);
      const float* vj = vb + j * vs + i;
      a0 = _mm512_fmadd_ps(p, _mm512_loadu_ps(vj), a0);
      if (w > 16)
        a1 = _mm512_fmadd_ps(p, _mm512_loadu_ps(vj + 16), a1);
      if (w > 32)
        a2 = _mm512_fmadd_ps(p, _mm512_loadu_ps(vj + 32), a2);
      if (w > 48)
        a3 = _mm512_fmadd_ps(p, _mm512_loadu_ps(vj + 48), a3);
    }
    const __m512 iv = _mm512_set1_ps(inv);
    _mm512_storeu_ps(o + i, _mm512_mul_ps(a0, iv));
    if (w > 16)
      _mm512_storeu_ps(o + i + 16, _mm512_mul_ps(a1, iv));
    if (w > 32)
      _mm512_storeu_ps(o + i + 32, _mm512_mul_ps(a2, iv));
    if (w > 48)
      _mm512_storeu_ps(o + i + 48, _mm512_mul_ps(a3, iv));
  }
}

// Scores of up to 8 query rows (rows past nr repeat the last one; their results are
// dropped) against the transposed keys kt [d, sp] (sp a multiple of 16), two 16-key blocks
// per pass: 16 independent FMA chains, one weight-free broadcast per row and dimension.
__attribute__((target("avx512f,avx512bw,avx512vl"))) void groupScores(const float* const* q, int64_t nr,
                                                                      const float* kt, int64_t sp, int64_t d,
                                                                      float scale, float* p, int64_t ps)
{
  const float* row[8];
  for (int r = 0; r < 8; ++r)
    row[r] = q[std::min<int64_t>(r, nr - 1)];
  for (int64_t j0 = 0; j0 < sp; j0 += 32)
  {
    const bool two = j0 + 16 < sp;
    __m512 a[8], b[8];
#pragma GCC unroll 8
    for (int r = 0; r < 8; ++r)
      a[r] = b[r] = _mm512_setzero_ps();
    for (int64_t c = 0; c < d; ++c)
    {
      const __m512 k0 = _mm512_loadu_ps(kt + c * sp + j0);
      const __m512 k1 = two ? _mm512_loadu_ps(kt + c * sp + j0 + 16) : _mm512_setzero_ps();
#pragma GCC unroll 8
      for (int r = 0; r < 8; ++r)
      {
        const __m512 qv = _mm512_set1_ps(row[r][c]);
        a[r] = _mm512_fmadd_ps(qv, k0, a[r]);
        b[r] = _mm512_fmadd_ps(qv, k1, b[r]);
      }
    }
    const __m512 sv = _mm512_set1_ps(scale);
    for (int r = 0; r < nr; ++r)
    {
      _mm512_storeu_ps(p + r * ps + j0, _mm512_mul_ps(a[r], sv));
      if (two)
        _mm512_storeu_ps(p + r * ps + j0 + 16, _mm512_mul_ps(b[r], sv));
    }
  }
}

// Softmax of one score row in place over s keys (sp padded): masked keys and the padding
// get 0; returns 1 / sum. No visible key: every key weighs 1 (the reference's equal fill).
__attribute__((target("avx512f,avx512bw,avx512vl"))) float softmaxRow(float* p, const bool* visible, int64_t s,
                                                                      int64_t sp)
{
  const bool any = std::any_of(visible, visible + s, [](bool x) { return x; });
  const __m512 ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  __m512 mv = ninf;
  for (int64_t j = 0; j < sp; j += 16)
  {
    const __mmask16 lanes = static_cast<__mmask16>(s - j >= 16 ? 0xFFFF : s > j ? (1u << (s - j)) - 1u : 0u);
    const __mmask16 live =
        any ? _mm_mask_cmpneq_epi8_mask(lanes, _mm_maskz_loadu_epi8(lanes, visible + j), _mm_setzero_si128()) : lanes;
    const __m512 x = any ? _mm512_mask_loadu_ps(ninf, live, p + j) : _mm512_maskz_mov_ps(live, _mm512_setzero_ps());
    _mm512_storeu_ps(p + j, _mm512_mask_mov_ps(ninf, live, x));
    mv = _mm512_max_ps(mv, x);
  }
  const __m512 m = _mm512_set1_ps(_mm512_reduce_max_ps(mv));
  __m512 sum = _mm512_setzero_ps();
  for (int64_t j = 0; j < sp; j += 16)
  {
    const __m512 x = _mm512_loadu_ps(p + j);
    const __mmask16 live = _mm512_cmp_ps_mask(x, ninf, _CMP_NEQ_OQ);
    const __m512 e = _mm512_maskz_mov_ps(live, expNonPositive(_mm512_sub_ps(x, m)));
    _mm512_storeu_ps(p + j, e);
    sum = _mm512_add_ps(sum, e);
  }
  return 1.0f / _mm512_reduce_add_ps(sum);
}

// out[r][c0 : c0 + 16 NC] = inv[r] * sum_j p[r, j] v[j, c0 : ...] for up to 6 rows (rows
// past nr repeat the last one): 6 NC accumulators share each value load.
template <int NC>
__attribute__((target("avx512f"))) void groupValues(const float* p, int64_t ps, int64_t nr, const float* inv,
                                                    const float* v, int64_t vs, int64_t s, int64_t c0,
                                                    float* const* out)
{
  const float* row[6];
  for (int r = 0; r < 6; ++r)
    row[r] = p + std::min<int64_t>(r, nr - 1) * ps;
  __m512 acc[6][NC];
#pragma GCC unroll 6
  for (int r = 0; r < 6; ++r)
#pragma GCC unroll 4
    for (int c = 0; c < NC; ++c)
      acc[r][c] = _mm512_setzero_ps();
  for (int64_t j = 0; j < s; ++j)
  {
    __m512 vv[NC];
#pragma GCC unroll 4
    for (int c = 0; c < NC; ++c)
      vv[c] = _mm512_loadu_ps(v + j * vs + c0 + 16 * c);
#pragma GCC unroll 6
    for (int r = 0; r < 6; ++r)
    {
      const __m512 pv = _mm512_set1_ps(row[r][j]);
#pragma GCC unroll 4
      for (int c = 0; c < NC; ++c)
        acc[r][c] = _mm512_fmadd_ps(pv, vv[c], acc[r][c]);
    }
  }
  for (int r = 0; r < nr; ++r)
  {
    const __m512 iv = _mm512_set1_ps(inv[r]);
    for (int c = 0; c < NC; ++c)
      _mm512_storeu_ps(out[r] + c0 + 16 * c, _mm512_mul_ps(acc[r][c], iv));
  }
}

__attribute__((target("avx512f,avx512bw,avx512vl"))) void attendGroupAvx512(const float* const* q, int64_t nq,
                                                                            const float* k, int64_t ks, const float* v,
                                                                            int64_t vs, const bool* const* visible,
                                                                            int64_t s, int64_t d, float scale,
                                                                            float* const* out)
{
  const int64_t sp = (s + 15) / 16 * 16;
  // Per-thread scratch, kept between calls: keys transposed [d, sp] (padding zero), then
  // the scores / probabilities [nq, sp] and their 1 / sums.
  thread_local std::vector<float> kt_buf, p_buf, inv_buf;
  kt_buf.resize(static_cast<size_t>(d * sp));
  p_buf.resize(static_cast<size_t>(nq * sp));
  inv_buf.resize(static_cast<size_t>(nq));
  float* kt = kt_buf.data();
  float* p = p_buf.data();
  for (int64_t j = 0; j < s; ++j)
    for (int64_t c = 0; c < d; ++c)
      kt[c * sp + j] = k[j * ks + c];
  for (int64_t c = 0; c < d; ++c)
    std::fill(kt + c * sp + s, kt + (c + 1) * sp, 0.0f);
  for (int64_t r0 = 0; r0 < nq; r0 += 8)
    groupScores(q + r0, std::min<int64_t>(8, nq - r0), kt, sp, d, scale, p + r0 * sp, sp);
  for (int64_t r = 0; r < nq; ++r)
    inv_buf[r] = softmaxRow(p + r * sp, visible[r], s, sp);
  for (int64_t r0 = 0; r0 < nq; r0 += 6)
  {
    const int64_t nr = std::min<int64_t>(6, nq - r0);
    for (int64_t c0 = 0; c0 < d; c0 += 64)
    {
      const float* pr = p + r0 * sp;
      const float* iv = inv_buf.data() + r0;
      switch (std::min<int64_t>(64, d - c0) / 16)
      {
        case 1:
          groupValues<1>(pr, sp, nr, iv, v, vs, s, c0, out + r0);
          break;
        case 2:
          groupValues<2>(pr, sp, nr, iv, v, vs, s, c0, out + r0);
          break;
        case 3:
          groupValues<3>(pr, sp, nr, iv, v, vs, s, c0, out + r0);
          break;
        default:
          groupValues<4>(pr, sp, nr, iv, v, vs, s, c0, out + r0);
      }
    }
  }
}

#pragma GCC diagnostic pop

// AVX2 + FMA forms for hosts without AVX-512 (8 lanes; no masks, so ragged tails go through
// a padded block of 8).
// exp(x) for x <= 0, as expNonPositive: 2^n by building the exponent bits of n + 127 (n >=
// -126 after the clamp at -87, so always a normal number).
__attribute__((target("avx2,fma"))) inline __m256 expNonPositiveAvx2(__m256 x)
{
  x = _mm256_max_ps(x, _mm256_set1_ps(-87.0f));
  const __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504088896341f)),
                                   _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693145751953125f), x);
  r = _mm256_fnmadd_ps(n, _mm256_set1_ps(1.428606765330187e-06f), r);
  __m256 p = _mm256_set1_ps(1.0f / 5040.0f);
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 720.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 120.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 24.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f / 6.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(0.5f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0f));
  const __m256i bits = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(bits));
}

__attribute__((target("avx2,fma"))) inline float hsumAvx2(__m256 v)
{
  const __m128 h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  const __m128 q = _mm_add_ps(h, _mm_movehl_ps(h, h));
  return _mm_cvtss_f32(_mm_add_ss(q, _mm_shuffle_ps(q, q, 1)));
}

// exp(x - m) over 8 scores in place, masked keys (-inf) to exactly 0; returns their sum.
__attribute__((target("avx2,fma"))) inline __m256 softmaxBlockAvx2(float* p, __m256 m)
{
  const __m256 x = _mm256_loadu_ps(p);
  const __m256 live = _mm256_cmp_ps(x, _mm256_set1_ps(-std::numeric_limits<float>::infinity()), _CMP_NEQ_OQ);
  const __m256 e = _mm256_and_ps(live, expNonPositiveAvx2(_mm256_sub_ps(x, m)));
  _mm256_storeu_ps(p, e);
  return e;
}

// attendRowAvx512 for d a multiple of 8: one FMA chain pair per key for the score (a
// horizontal sum per key; the transposed-key form pays off only for many rows), the
// softmax 8 scores at a time, and the weighted sum of the values 32 head values per pass.
__attribute__((target("avx2,fma"))) void attendRowAvx2(const float* q, const float* kb, int64_t ks, const float* vb,
                                                       int64_t vs, const bool* visible, int64_t s, int64_t d,
                                                       float scale, float* score, float* o)
{
  float m = -std::numeric_limits<float>::infinity();
  for (int64_t j = 0; j < s; ++j)
  {
    if (visible == nullptr)
    {
      score[j] = 0.0f;
      m = 0.0f;
      continue;
    }
    if (!visible[j])
    {
      score[j] = -std::numeric_limits<float>::infinity();
      continue;
    }
    const float* kj = kb + j * ks;
    __m256 a0 = _mm256_setzero_ps(), a1 = _mm256_setzero_ps();
    int64_t i = 0;
    for (; i + 16 <= d; i += 16)
    {
      a0 = _mm256_fmadd_ps(_mm256_loadu_ps(q + i), _mm256_loadu_ps(kj + i), a0);
      a1 = _mm256_fmadd_ps(_mm256_loadu_ps(q + i + 8), _mm256_loadu_ps(kj + i + 8), a1);
    }
    if (i < d)
      a0 = _mm256_fmadd_ps(_mm256_loadu_ps(q + i), _mm256_loadu_ps(kj + i), a0);
    score[j] = hsumAvx2(_mm256_add_ps(a0, a1)) * scale;
    m = std::max(m, score[j]);
  }
  const __m256 mv = _mm256_set1_ps(m);
  __m256 sum8 = _mm256_setzero_ps();
  int64_t j = 0;
  for (; j + 8 <= s; j += 8)
    sum8 = _mm256_add_ps(sum8, softmaxBlockAvx2(score + j, mv));
  if (j < s)
  {
    float tail[8];
    std::fill(tail, tail + 8, -std::numeric_limits<float>::infinity());
    std::copy(score + j, score + s, tail);
    sum8 = _mm256_add_ps(sum8, softmaxBlockAvx2(tail, mv));
    std::copy(tail, tail + (s - j), score + j);
  }
  const __m256 iv = _mm256_set1_ps(1.0f / hsumAvx2(sum8));
  for (int64_t i = 0; i < d; i += 32)
  {
    const int64_t w = std::min<int64_t>(32, d - i);
    __m256 a0 = _mm256_setzero_ps(), a1 = _mm256_setzero_ps(), a2 = _mm256_setzero_ps(), a3 = _mm256_setzero_ps();
    for (int64_t jj = 0; jj < s; ++jj)
    {
      if (score[jj] == 0.0f)
        continue;
      const __m256 p = _mm256_set1_ps(score[jj]);
      const float* vj = vb + jj * vs + i;
      a0 = _mm256_fmadd_ps(p, _mm256_loadu_ps(vj), a0);
      if (w > 8)
        a1 = _mm256_fmadd_ps(p, _mm256_loadu_ps(vj + 8), a1);
      if (w > 16)
        a2 = _mm256_fmadd_ps(p, _mm256_loadu_ps(vj + 16), a2);
      if (w > 24)
        a3 = _mm256_fmadd_ps(p, _mm256_loadu_ps(vj + 24), a3);
    }
    _mm256_storeu_ps(o + i, _mm256_mul_ps(a0, iv));
    if (w > 8)
      _mm256_storeu_ps(o + i + 8, _mm256_mul_ps(a1, iv));
    if (w > 16)
      _mm256_storeu_ps(o + i + 16, _mm256_mul_ps(a2, iv));
    if (w > 24)
      _mm256_storeu_ps(o + i + 24, _mm256_mul_ps(a3, iv));
  }
}

// silu(g) * u, 8 lanes, as swigluAvx512 (the ragged tail through a padded block).
__attribute__((target("avx2,fma"))) inline __m256 swigluBlockAvx2(__m256 g, __m256 u)
{
  const __m256 abs_g = _mm256_andnot_ps(_mm256_set1_ps(-0.0f), g);
  const __m256 e = expNonPositiveAvx2(_mm256_sub_ps(_mm256_setzero_ps(), abs_g));
  const __m256 inv = _mm256_div_ps(_mm256_set1_ps(1.0f), _mm256_add_ps(_mm256_set1_ps(1.0f), e));
  const __m256 neg = _mm256_cmp_ps(g, _mm256_setzero_ps(), _CMP_LT_OQ);
  const __m256 sig = _mm256_blendv_ps(inv, _mm256_mul_ps(inv, e), neg);  // g < 0: e / (1 + e)
  return _mm256_mul_ps(_mm256_mul_ps(g, sig), u);
}
__attribute__((target("avx2,fma"))) void swigluAvx2(const float* gate, const float* up, int64_t n, float* out)
{
  int64_t i = 0;
  for (; i + 8 <= n; i += 8)
    _mm256_storeu_ps(out + i, swigluBlockAvx2(_mm256_loadu_ps(gate + i), _mm256_loadu_ps(up + i)));
  if (i < n)
  {
    float g[8] = {0}, u[8] = {0}, y[8];
    std::copy(gate + i, gate + n, g);
    std::copy(up + i, up + n, u);
    _mm256_storeu_ps(y, swigluBlockAvx2(_mm256_loadu_ps(g), _mm256_loadu_ps(u)));
    std::copy(y, y + (n - i), out + i);
  }
}

__attribute__((target("avx2,fma"))) void expRowAvx2(const float* x, int64_t n, float* out)
{
  int64_t i = 0;
  for (; i + 8 <= n; i += 8)
    _mm256_storeu_ps(out + i, expNonPositiveAvx2(_mm256_loadu_ps(x + i)));
  if (i < n)
  {
    float t[8] = {0};
    std::copy(x + i, x + n, t);
    _mm256_storeu_ps(t, expNonPositiveAvx2(_mm256_loadu_ps(t)));
    std::copy(t, t + (n - i), out + i);
  }
}

// Portable form of attendRowAvx512 (any d; visible == nullptr: every key weighs the same).
void attendRowPlain(const float* q, const float* kb, int64_t ks, const float* vb, int64_t vs, const bool* visible,
                    int64_t s, int64_t d, float scale, float* score, float* o)
{
  float m = -std::numeric_limits<float>::infinity();
  for (int64_t j = 0; j < s; ++j)
  {
    if (visible != nullptr && !visible[j])
      continue;
    float dot = 0.0f;
    for (int64_t i = 0; visible != nullptr && i < d; ++i)
      dot += q[i] * kb[j * ks + i];
    score[j] = dot * scale;
    m = std::max(m, score[j]);
  }
  float sum = 0.0f;
  for (int64_t i = 0; i < d; ++i)
    o[i] = 0.0f;
  for (int64_t j = 0; j < s; ++j)
  {
    if (visible != nullptr && !visible[j])
      continue;
    const float p = std::exp(score[j] - m);
    sum += p;
    for (int64_t i = 0; i < d; ++i)
      o[i] += p * vb[j * vs + i];
  }
  for (int64_t i = 0; i < d; ++i)
    o[i] /= sum;
}

// silu(g) * u, 16 lanes: sigmoid from exp(-|g|) (<= 1, no overflow) for either sign.
__attribute__((target("avx512f"))) void swigluAvx512(const float* gate, const float* up, int64_t n, float* out)
{
  for (int64_t i = 0; i < n; i += 16)
  {
    const __mmask16 lanes = static_cast<__mmask16>(n - i >= 16 ? 0xFFFF : (1u << (n - i)) - 1u);
    const __m512 g = _mm512_maskz_loadu_ps(lanes, gate + i);
    const __m512 e = expNonPositive(_mm512_sub_ps(_mm512_setzero_ps(), _mm512_abs_ps(g)));
    const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_add_ps(_mm512_set1_ps(1.0f), e));
    const __mmask16 neg = _mm512_cmp_ps_mask(g, _mm512_setzero_ps(), _CMP_LT_OQ);
    const __m512 sig = _mm512_mask_mul_ps(inv, neg, inv, e);  // g < 0: e / (1 + e)
    _mm512_mask_storeu_ps(out + i, lanes, _mm512_mul_ps(_mm512_mul_ps(g, sig), _mm512_maskz_loadu_ps(lanes, up + i)));
  }
}
}  // namespace

void attendRowReference(const float* q, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                        const bool* visible, int64_t s, int64_t d, float scale, float* scratch, float* out)
{
  const bool any = std::any_of(visible, visible + s, [](bool x) { return x; });
  attendRowPlain(q, k, k_stride, v, v_stride, any ? visible : nullptr, s, d, scale, scratch, out);
}

void attendRow(const float* q, const float* k, int64_t k_stride, const float* v, int64_t v_stride, const bool* visible,
               int64_t s, int64_t d, float scale, float* scratch, float* out)
{
  // No visible key: the reference's equal fill gives a uniform average.
  const bool any = std::any_of(visible, visible + s, [](bool x) { return x; });
  static const bool avx512 = cpuHasAvx512();
  static const bool avx2 = cpuHasAvx2Fma();
  auto* row = avx512 && d % 16 == 0 ? attendRowAvx512 : avx2 && d % 8 == 0 ? attendRowAvx2 : attendRowPlain;
  row(q, k, k_stride, v, v_stride, any ? visible : nullptr, s, d, scale, scratch, out);
}

void attendGroup(const float* const* q, int64_t nq, const float* k, int64_t k_stride, const float* v, int64_t v_stride,
                 const bool* const* visible, int64_t s, int64_t d, float scale, float* const* out)
{
  if (nq <= 0)
    return;
  static const bool avx512 =
      __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
  // Below 8 rows the transpose costs more than it saves (7 rows, 139 keys: 14 vs 12 us).
  if (avx512 && d % 16 == 0 && s > 0 && nq >= 8)
  {
    attendGroupAvx512(q, nq, k, k_stride, v, v_stride, visible, s, d, scale, out);
    return;
  }
  std::vector<float> scratch(static_cast<size_t>(s + 16));
  for (int64_t r = 0; r < nq; ++r)
    attendRow(q[r], k, k_stride, v, v_stride, visible[r], s, d, scale, scratch.data(), out[r]);
}

namespace
{
__attribute__((target("avx512f"))) void expRowAvx512(const float* x, int64_t n, float* out)
{
  for (int64_t i = 0; i < n; i += 16)
  {
    const __mmask16 lanes = static_cast<__mmask16>(n - i >= 16 ? 0xFFFF : (1u << (n - i)) - 1u);
    _mm512_mask_storeu_ps(out + i, lanes, expNonPositive(_mm512_maskz_loadu_ps(lanes, x + i)));
  }
}
}  // namespace

void expNonPositiveRow(const float* x, int64_t n, float* out)
{
  if (cpuHasAvx512())
    expRowAvx512(x, n, out);
  else if (cpuHasAvx2Fma())
    expRowAvx2(x, n, out);
  else
    throw c10::Error({__func__, __FILE__, __LINE__}, "expNonPositiveRow needs AVX-512F or AVX2 + FMA");
}

void swigluRow(const float* gate, const float* up, int64_t n, float* out)
{
  static const bool avx512 = cpuHasAvx512();
  static const bool avx2 = cpuHasAvx2Fma();
  if (avx512)
  {
    swigluAvx512(gate, up, n, out);
    return;
  }
  if (avx2)
  {
    swigluAvx2(gate, up, n, out);
    return;
  }
  for (int64_t i = 0; i < n; ++i)
    out[i] = gate[i] / (1.0f + std::exp(-gate[i])) * up[i];
}

torch::Tensor swigluFused(const torch::Tensor& gate_in, const torch::Tensor& up_in)
{
  if (gate_in.sizes() != up_in.sizes())
    throw Error("", "swigluFused", "gate and up shapes differ");
  const torch::Tensor g = gate_in.to(torch::kFloat32).contiguous(), u = up_in.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty_like(g);
  const int64_t n = g.size(-1), rows = g.numel() / std::max<int64_t>(n, 1);
  const float* gp = g.data_ptr<float>();
  const float* up = u.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  at::parallel_for(0, rows, 1,
                   [&](int64_t r0, int64_t r1)
                   {
                     for (int64_t r = r0; r < r1; ++r)
                       swigluRow(gp + r * n, up + r * n, n, yp + r * n);
                   });
  return y;
}

torch::Tensor attentionFused(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                             const torch::Tensor& allowed_in)
{
  if (q_in.dim() != 4 || k_in.dim() != 4 || v_in.dim() != 4)
    throw Error("", "attentionFused", "q must be [B, T, H, D], k and v [B, Hkv, S, D]");
  const int64_t b = q_in.size(0), t = q_in.size(1), h = q_in.size(2), d = q_in.size(3);
  const int64_t hkv = k_in.size(1), s = k_in.size(2);
  if (hkv == 0 || h % hkv != 0 || k_in.size(3) != d || v_in.sizes() != k_in.sizes() || k_in.size(0) != b)
    throw Error("", "attentionFused", "k/v shapes do not match q");
  if (allowed_in.size(0) != b || allowed_in.size(1) != t || allowed_in.size(2) != s)
    throw Error("", "attentionFused", "allowed must be [B, T, S]");
  auto last_contiguous = [](const torch::Tensor& x)
  { return x.scalar_type() == torch::kFloat32 && x.stride(3) == 1 ? x : x.to(torch::kFloat32).contiguous(); };
  const torch::Tensor q = last_contiguous(q_in), k = last_contiguous(k_in), v = last_contiguous(v_in);
  const torch::Tensor allowed = allowed_in.to(torch::kBool).contiguous();
  torch::Tensor out = torch::empty({b, t, h * d}, torch::kFloat32);
  const int64_t group = h / hkv;
  const float scale = 1.0f / std::sqrt(static_cast<float>(d));
  const float* qp = q.data_ptr<float>();
  const float* kp = k.data_ptr<float>();
  const float* vp = v.data_ptr<float>();
  const bool* ap = allowed.data_ptr<bool>();
  float* op = out.data_ptr<float>();
  // Work units of up to 64 query rows of one (batch, K/V head): each unit transposes its
  // keys once (O(S D)) for O(64 S D) of products.
  const int64_t rows = t * group, chunks = (rows + 63) / 64, chunk = (rows + chunks - 1) / chunks;
  at::parallel_for(0, b * hkv * chunks, 1,
                   [&](int64_t u0, int64_t u1)
                   {
                     std::vector<const float*> q_rows;
                     std::vector<const bool*> visible;
                     std::vector<float*> out_rows;
                     for (int64_t u = u0; u < u1; ++u)
                     {
                       const int64_t bi = u / (hkv * chunks), kh = (u / chunks) % hkv, c = u % chunks;
                       q_rows.clear();
                       visible.clear();
                       out_rows.clear();
                       for (int64_t r = c * chunk; r < std::min(rows, (c + 1) * chunk); ++r)
                       {
                         const int64_t hi = kh * group + r / t, ti = r % t;
                         q_rows.push_back(qp + bi * q.stride(0) + ti * q.stride(1) + hi * q.stride(2));
                         visible.push_back(ap + (bi * t + ti) * s);
                         out_rows.push_back(op + (bi * t + ti) * h * d + hi * d);
                       }
                       attendGroup(q_rows.data(), static_cast<int64_t>(q_rows.size()),
                                   kp + bi * k.stride(0) + kh * k.stride(1), k.stride(2),
                                   vp + bi * v.stride(0) + kh * v.stride(1), v.stride(2), visible.data(), s, d, scale,
                                   out_rows.data());
                     }
                   });
  return out;
}

}  // namespace nn
}  // namespace dh_vlm
