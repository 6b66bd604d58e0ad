// Few-row GEMM kernels on row-major weights, AVX-512 and AVX2 (see few_row_kernels.h).
#include "dh_vlm/nn/few_row_kernels.h"

#include <immintrin.h>

#include <algorithm>
#include <cstring>

#include "dh_vlm/nn/cpu_features.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
// GCC 12 reports the undefined operands inside the AVX-512 extract/shuffle intrinsics as
// maybe-uninitialized wherever they are inlined (GCC bug 105593); that warning is off for the
// kernels below only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

// Horizontal sum (a sum through memory was measurably slower, docs/benchmarks.md) at
// k = 896 (16 reductions per tile against 56 FMA steps).
__attribute__((target("avx512f"), always_inline)) inline float hsum(__m512 v)
{
  return _mm512_reduce_add_ps(v);
}

// A weight as fp32 (bf16: exact, its bits are the high half of the fp32 word).
inline float widen(float v)
{
  return v;
}
inline float widen(uint16_t v)
{
  const uint32_t u = static_cast<uint32_t>(v) << 16;
  float out;
  std::memcpy(&out, &u, 4);
  return out;
}

// y[r] = dot(w[r, :], x) for rows [r0, r1) of a bf16 matrix [n, k] and a bf16 vector, fp32
// accumulation. Compiled for AVX512-BF16 only; called only where cpuHasBf16() holds. Four
// rows per step share each load of x; the loop is bound by reading the weights.
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void bf16DotRows(const uint16_t* w, const uint16_t* x, float* y,
                                                                        int64_t k, int64_t r0, int64_t r1)
{
  auto tail = [&](const uint16_t* row, int64_t from)
  {
    float s = 0.0f;
    for (int64_t i = from; i < k; ++i)
      s += widen(row[i]) * widen(x[i]);
    return s;
  };
  const int64_t full = k / 32 * 32;
  int64_t r = r0;
  for (; r + 4 <= r1; r += 4)
  {
    const uint16_t* p0 = w + r * k;
    const uint16_t* p1 = p0 + k;
    const uint16_t* p2 = p1 + k;
    const uint16_t* p3 = p2 + k;
    __m512 a0 = _mm512_setzero_ps(), a1 = _mm512_setzero_ps(), a2 = _mm512_setzero_ps(), a3 = _mm512_setzero_ps();
    for (int64_t i = 0; i < full; i += 32)
    {
      const __m512bh xv = (__m512bh)_mm512_loadu_si512(x + i);
      a0 = _mm512_dpbf16_ps(a0, (__m512bh)_mm512_loadu_si512(p0 + i), xv);
      a1 = _mm512_dpbf16_ps(a1, (__m512bh)_mm512_loadu_si512(p1 + i), xv);
      a2 = _mm512_dpbf16_ps(a2, (__m512bh)_mm512_loadu_si512(p2 + i), xv);
      a3 = _mm512_dpbf16_ps(a3, (__m512bh)_mm512_loadu_si512(p3 + i), xv);
    }
    y[r] = hsum(a0) + tail(p0, full);
    y[r + 1] = hsum(a1) + tail(p1, full);
    y[r + 2] = hsum(a2) + tail(p2, full);
    y[r + 3] = hsum(a3) + tail(p3, full);
  }
  for (; r < r1; ++r)
  {
    const uint16_t* p = w + r * k;
    __m512 a = _mm512_setzero_ps();
    for (int64_t i = 0; i < full; i += 32)
      a = _mm512_dpbf16_ps(a, (__m512bh)_mm512_loadu_si512(p + i), (__m512bh)_mm512_loadu_si512(x + i));
    y[r] = hsum(a) + tail(p, full);
  }
}

// 16 weights as fp32: a float load, or bf16 widened.
__attribute__((target("avx512f"), always_inline)) inline __m512 load16(const float* p)
{
  return _mm512_loadu_ps(p);
}
__attribute__((target("avx512f"), always_inline)) inline __m512 load16(const uint16_t* p)
{
  const __m512i wide = _mm512_cvtepu16_epi32(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
  return _mm512_castsi512_ps(_mm512_slli_epi32(wide, 16));
}
// fp32 counterpart of bf16DotRows: y[r] = dot(w[r, :], x) with AVX512F FMAs. W is float,
// or uint16_t for bf16 weights widened to fp32 as they are loaded (fp32 compute on bf16
// storage: half the bytes, and no per-call fp32 copy of the matrix).
template <typename W>
__attribute__((target("avx512f"))) void f32DotRows(const W* w, const float* x, float* y, int64_t k, int64_t r0,
                                                   int64_t r1)
{
  const int64_t full = k / 16 * 16;
  auto tail = [&](const W* row)
  {
    float s = 0.0f;
    for (int64_t i = full; i < k; ++i)
      s += widen(row[i]) * x[i];
    return s;
  };
  int64_t r = r0;
  for (; r + 4 <= r1; r += 4)
  {
    const W* p0 = w + r * k;
    const W* p1 = p0 + k;
    const W* p2 = p1 + k;
    const W* p3 = p2 + k;
    __m512 a0 = _mm512_setzero_ps(), a1 = _mm512_setzero_ps(), a2 = _mm512_setzero_ps(), a3 = _mm512_setzero_ps();
    for (int64_t i = 0; i < full; i += 16)
    {
      const __m512 xv = _mm512_loadu_ps(x + i);
      a0 = _mm512_fmadd_ps(load16(p0 + i), xv, a0);
      a1 = _mm512_fmadd_ps(load16(p1 + i), xv, a1);
      a2 = _mm512_fmadd_ps(load16(p2 + i), xv, a2);
      a3 = _mm512_fmadd_ps(load16(p3 + i), xv, a3);
    }
    y[r] = hsum(a0) + tail(p0);
    y[r + 1] = hsum(a1) + tail(p1);
    y[r + 2] = hsum(a2) + tail(p2);
    y[r + 3] = hsum(a3) + tail(p3);
  }
  for (; r < r1; ++r)
  {
    const W* p = w + r * k;
    __m512 a = _mm512_setzero_ps();
    for (int64_t i = 0; i < full; i += 16)
      a = _mm512_fmadd_ps(load16(p + i), _mm512_loadu_ps(x + i), a);
    y[r] = hsum(a) + tail(p);
  }
}

// Few-row GEMM y[m, n] = x[m, k] w[n, k]^T for m <= kFewRows, weights streamed once: tiles of 4
// weight rows x 4 input rows (16 accumulators). Edge tiles repeat the last valid row and
// drop the duplicate results, which keeps the loops fixed-size (registers, no spills).
template <typename W>
__attribute__((target("avx512f"))) void f32DotTiles(const W* w, const float* x, float* y, int64_t k, int64_t m,
                                                    int64_t n, int64_t r0, int64_t r1)
{
  const int64_t full = k / 16 * 16;
  for (int64_t r = r0; r < r1; r += 4)
  {
    const W* p[4];
    const W* next[4];
    for (int rr = 0; rr < 4; ++rr)
    {
      p[rr] = w + std::min(r + rr, r1 - 1) * k;
      next[rr] = w + std::min(r + 4 + rr, r1 - 1) * k;
    }
    for (int64_t xi = 0; xi < m; xi += 4)
    {
      const float* q[4];
      for (int j = 0; j < 4; ++j)
        q[j] = x + std::min(xi + j, m - 1) * k;
      __m512 acc[4][4];
#pragma GCC unroll 4
      for (int rr = 0; rr < 4; ++rr)
#pragma GCC unroll 4
        for (int j = 0; j < 4; ++j)
          acc[rr][j] = _mm512_setzero_ps();
      for (int64_t i = 0; i < full; i += 16)
      {
        // The first pass over the input rows pulls this block from memory; asking for the
        // next block meanwhile lets the later, cache-bound passes overlap with that fetch
        // (docs/benchmarks.md).
        if (xi == 0)
          for (int rr = 0; rr < 4; ++rr)
            _mm_prefetch(reinterpret_cast<const char*>(next[rr] + i), _MM_HINT_T0);
        __m512 wv[4];
#pragma GCC unroll 4
        for (int rr = 0; rr < 4; ++rr)
          wv[rr] = load16(p[rr] + i);
#pragma GCC unroll 4
        for (int j = 0; j < 4; ++j)
        {
          const __m512 xv = _mm512_loadu_ps(q[j] + i);
#pragma GCC unroll 4
          for (int rr = 0; rr < 4; ++rr)
            acc[rr][j] = _mm512_fmadd_ps(wv[rr], xv, acc[rr][j]);
        }
      }
      for (int rr = 0; rr < 4 && r + rr < r1; ++rr)
        for (int j = 0; j < 4 && xi + j < m; ++j)
        {
          float s = hsum(acc[rr][j]);
          for (int64_t i = full; i < k; ++i)
            s += widen(p[rr][i]) * q[j][i];
          y[(xi + j) * n + r + rr] = s;
        }
    }
  }
}

// bf16 counterpart of f32DotTiles (vdpbf16ps, fp32 accumulation).
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void bf16DotTiles(const uint16_t* w, const uint16_t* x, float* y,
                                                                         int64_t k, int64_t m, int64_t n, int64_t r0,
                                                                         int64_t r1)
{
  const int64_t full = k / 32 * 32;
  for (int64_t r = r0; r < r1; r += 4)
  {
    const uint16_t* p[4];
    const uint16_t* next[4];
    for (int rr = 0; rr < 4; ++rr)
    {
      p[rr] = w + std::min(r + rr, r1 - 1) * k;
      next[rr] = w + std::min(r + 4 + rr, r1 - 1) * k;
    }
    for (int64_t xi = 0; xi < m; xi += 4)
    {
      const uint16_t* q[4];
      for (int j = 0; j < 4; ++j)
        q[j] = x + std::min(xi + j, m - 1) * k;
      __m512 acc[4][4];
#pragma GCC unroll 4
      for (int rr = 0; rr < 4; ++rr)
#pragma GCC unroll 4
        for (int j = 0; j < 4; ++j)
          acc[rr][j] = _mm512_setzero_ps();
      for (int64_t i = 0; i < full; i += 32)
      {
        if (xi == 0)  // next block on its way during the first pass, as in f32DotTiles
          for (int rr = 0; rr < 4; ++rr)
            _mm_prefetch(reinterpret_cast<const char*>(next[rr] + i), _MM_HINT_T0);
        __m512bh wv[4];
#pragma GCC unroll 4
        for (int rr = 0; rr < 4; ++rr)
          wv[rr] = (__m512bh)_mm512_loadu_si512(p[rr] + i);
#pragma GCC unroll 4
        for (int j = 0; j < 4; ++j)
        {
          const __m512bh xv = (__m512bh)_mm512_loadu_si512(q[j] + i);
#pragma GCC unroll 4
          for (int rr = 0; rr < 4; ++rr)
            acc[rr][j] = _mm512_dpbf16_ps(acc[rr][j], wv[rr], xv);
        }
      }
      for (int rr = 0; rr < 4 && r + rr < r1; ++rr)
        for (int j = 0; j < 4 && xi + j < m; ++j)
        {
          float s = hsum(acc[rr][j]);
          for (int64_t i = full; i < k; ++i)
            s += widen(p[rr][i]) * widen(q[j][i]);
          y[(xi + j) * n + r + rr] = s;
        }
    }
  }
}

#pragma GCC diagnostic pop

// The weight rows [0, n) split across the intra-op threads in blocks of 64 (a multiple of
// the 4-row step): rows(r0, r1) for one input row, tiles(r0, r1) for several.
template <typename Rows, typename Tiles>
void forWeightRows(int64_t n, int64_t m, const Rows& rows, const Tiles& tiles)
{
  at::parallel_for(0, (n + 63) / 64, 1,
                   [&](int64_t b0, int64_t b1)
                   {
                     const int64_t r0 = b0 * 64, r1 = std::min(n, b1 * 64);
                     if (m == 1)
                       rows(r0, r1);
                     else
                       tiles(r0, r1);
                   });
}

}  // namespace

torch::Tensor fewRowGemmF32(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  const bool bf16 = w.scalar_type() == torch::kBFloat16;
  const int64_t n = w.size(0), k = w.size(1), m = x2.size(0);
  if (!cpuHasAvx512() || !(bf16 || w.scalar_type() == torch::kFloat32) || !w.is_contiguous() || m > kFewRows)
    throw c10::Error({__func__, __FILE__, __LINE__},
                     "few_row_f32 needs a contiguous fp32 or bf16 weight, AVX512F and at most 32 rows");
  const torch::Tensor xf = x2.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const float* xp = xf.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  auto run = [&](const auto* wp)
  {
    forWeightRows(
        n, m, [&](int64_t r0, int64_t r1) { f32DotRows(wp, xp, yp, k, r0, r1); },
        [&](int64_t r0, int64_t r1) { f32DotTiles(wp, xp, yp, k, m, n, r0, r1); });
  };
  if (bf16)
    run(reinterpret_cast<const uint16_t*>(w.data_ptr<at::BFloat16>()));
  else
    run(w.data_ptr<float>());
  if (b.defined())
    y += b.to(torch::kFloat32);
  return y;
}

torch::Tensor fewRowGemmBf16(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  const int64_t n = w.size(0), k = w.size(1), m = x2.size(0);
  if (!cpuHasBf16() || w.scalar_type() != torch::kBFloat16 || !w.is_contiguous() || m > kFewRows)
    throw c10::Error({__func__, __FILE__, __LINE__},
                     "few_row_bf16 needs a contiguous bf16 weight, AVX512-BF16 and at most 32 rows");
  const torch::Tensor xb = x2.to(torch::kBFloat16).contiguous();
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const auto* wp = reinterpret_cast<const uint16_t*>(w.data_ptr<at::BFloat16>());
  const auto* xp = reinterpret_cast<const uint16_t*>(xb.data_ptr<at::BFloat16>());
  float* yp = y.data_ptr<float>();
  forWeightRows(
      n, m, [&](int64_t r0, int64_t r1) { bf16DotRows(wp, xp, yp, k, r0, r1); },
      [&](int64_t r0, int64_t r1) { bf16DotTiles(wp, xp, yp, k, m, n, r0, r1); });
  if (b.defined())
    y += b.to(torch::kFloat32);
  return y;
}

namespace
{
// 8 weights as fp32 (AVX2): a float load, or 8 bf16 zero-extended to 32 bits and shifted
// into the high half (exact).
__attribute__((target("avx2,fma"), always_inline)) inline __m256 load8(const float* p)
{
  return _mm256_loadu_ps(p);
}
__attribute__((target("avx2,fma"), always_inline)) inline __m256 load8(const uint16_t* p)
{
  const __m256i wide = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
  return _mm256_castsi256_ps(_mm256_slli_epi32(wide, 16));
}
__attribute__((target("avx2,fma"), always_inline)) inline float hsum8(__m256 v)
{
  const __m128 h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  const __m128 q = _mm_add_ps(h, _mm_movehl_ps(h, h));
  return _mm_cvtss_f32(_mm_add_ss(q, _mm_shuffle_ps(q, q, 1)));
}

// y[j, r] = dot(w[r, :], x[j, :]) for weight rows r in [r0, r0 + 4) and MR input rows j (rows
// past r1 repeat the last valid one and their results are dropped): 4 MR accumulators in
// registers, each weight vector loaded once for the MR input rows.
template <int MR, typename W>
__attribute__((target("avx2,fma"))) void dotTileAvx2(const W* w, const float* x, float* y, int64_t k, int64_t ldy,
                                                     int64_t r0, int64_t r1)
{
  const int64_t k8 = k / 8 * 8;
  const W* p[4];
  for (int rr = 0; rr < 4; ++rr)
    p[rr] = w + std::min(r0 + rr, r1 - 1) * k;
  __m256 acc[4][MR];
#pragma GCC unroll 4
  for (int rr = 0; rr < 4; ++rr)
#pragma GCC unroll 2
    for (int j = 0; j < MR; ++j)
      acc[rr][j] = _mm256_setzero_ps();
  for (int64_t i = 0; i < k8; i += 8)
  {
    __m256 wv[4];
#pragma GCC unroll 4
    for (int rr = 0; rr < 4; ++rr)
      wv[rr] = load8(p[rr] + i);
#pragma GCC unroll 2
    for (int j = 0; j < MR; ++j)
    {
      const __m256 xv = _mm256_loadu_ps(x + j * k + i);
#pragma GCC unroll 4
      for (int rr = 0; rr < 4; ++rr)
        acc[rr][j] = _mm256_fmadd_ps(wv[rr], xv, acc[rr][j]);
    }
  }
  for (int rr = 0; rr < 4 && r0 + rr < r1; ++rr)
    for (int j = 0; j < MR; ++j)
    {
      float sum = hsum8(acc[rr][j]);
      for (int64_t i = k8; i < k; ++i)
        sum += widen(p[rr][i]) * x[j * k + i];
      y[j * ldy + r0 + rr] = sum;
    }
}

// Weight rows [r0, r1) against all m input rows: per tile of 4 weight rows, the input rows in
// pairs, so that the tile (4 k values) comes from memory once and from L1 / L2 for the other
// pairs.
template <typename W>
void dotRowsAvx2(const W* w, const float* x, float* y, int64_t k, int64_t m, int64_t n, int64_t r0, int64_t r1)
{
  for (int64_t r = r0; r < r1; r += 4)
  {
    const int64_t re = std::min(r + 4, r1);
    int64_t j = 0;
    for (; j + 2 <= m; j += 2)
      dotTileAvx2<2>(w, x + j * k, y + j * n, k, n, r, re);
    if (j < m)
      dotTileAvx2<1>(w, x + j * k, y + j * n, k, n, r, re);
  }
}
}  // namespace

torch::Tensor fewRowGemmReference(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  const torch::Tensor wf = w.to(torch::kFloat32).contiguous(), xf = x2.to(torch::kFloat32).contiguous();
  const int64_t n = wf.size(0), k = wf.size(1), m = xf.size(0);
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const float* wp = wf.data_ptr<float>();
  const float* xp = xf.data_ptr<float>();
  const torch::Tensor bf = b.defined() ? b.to(torch::kFloat32).contiguous() : torch::Tensor();
  float* yp = y.data_ptr<float>();
  for (int64_t j = 0; j < m; ++j)
    for (int64_t r = 0; r < n; ++r)
    {
      double sum = bf.defined() ? static_cast<double>(bf.data_ptr<float>()[r]) : 0.0;
      for (int64_t i = 0; i < k; ++i)
        sum += static_cast<double>(wp[r * k + i]) * static_cast<double>(xp[j * k + i]);
      yp[j * n + r] = static_cast<float>(sum);
    }
  return y;
}

torch::Tensor fewRowGemmF32Avx2(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  const bool bf16 = w.scalar_type() == torch::kBFloat16;
  if (!cpuHasAvx2Fma() || !(bf16 || w.scalar_type() == torch::kFloat32) || !w.is_contiguous() || w.dim() != 2 ||
      x2.dim() != 2 || x2.size(1) != w.size(1))
    throw c10::Error({__func__, __FILE__, __LINE__},
                     "few_row_f32_avx2 needs AVX2 + FMA, a contiguous fp32 or bf16 weight [n, k] and x [m, k]");
  const int64_t n = w.size(0), k = w.size(1), m = x2.size(0);
  const torch::Tensor xf = x2.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const float* xp = xf.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  // Tasks of 4-row tiles, about 64 KiB of weights each, so that both threads get an even share
  // of one linear stream.
  const int64_t row_bytes = k * (bf16 ? 2 : 4);
  const int64_t grain = std::max<int64_t>(1, (int64_t{64} << 10) / std::max<int64_t>(4 * row_bytes, 1));
  auto run = [&](const auto* wp)
  {
    at::parallel_for(0, (n + 3) / 4, grain,
                     [&](int64_t t0, int64_t t1) { dotRowsAvx2(wp, xp, yp, k, m, n, 4 * t0, std::min(n, 4 * t1)); });
  };
  if (bf16)
    run(reinterpret_cast<const uint16_t*>(w.data_ptr<at::BFloat16>()));
  else
    run(w.data_ptr<float>());
  if (b.defined())
    y += b.to(torch::kFloat32);
  return y;
}

}  // namespace nn
}  // namespace dh_vlm
