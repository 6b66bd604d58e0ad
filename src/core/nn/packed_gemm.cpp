// Packed-panel GEMM kernels (see packed_gemm.h). The micro-kernel keeps an MR x 32 block of
// outputs in 2 * MR zmm accumulators and, per k step, loads 32 weights (one panel row) once
// and broadcasts one input value per row: with MR = 12 that is 24 independent FMA chains,
// enough to cover the FMA latency on both pipes, while the weights are read exactly once per
// 12 input rows. The weight panels are contiguous, so one thread's share of a matrix is a
// single linear stream (the decode and second-pass case, bound by memory bandwidth), helped
// along by a software prefetch 8 KiB ahead.
#include "dh_vlm/nn/packed_gemm.h"

#include <immintrin.h>

#include <array>
#include <cstring>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/panel_schedule.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
constexpr int kMaxRows = 12;  // MR: 24 accumulators + 2 weight registers of the 32
// k extent of one block: a 32-column panel block of 64 KiB (f32 512 x 32 x 4 B, bf16
// 1024 x 32 x 2 B) stays in L2 while all row blocks of a prefill pass over it.
constexpr int64_t kBlockF32 = 512;
constexpr int64_t kBlockPairs = 512;
constexpr int64_t kPrefetchBytes = 8192;

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // GCC bug 105593 (AVX-512 intrinsics)

// Accumulators of an MR x 32 output block: from c (a later k block, or the first one of an
// accumulating call), plus the bias on the first block; zero otherwise. The masks cut the
// columns past n in the last panel (masked lanes are not read, so bias needs no padding).
template <int MR>
__attribute__((target("avx512f"), always_inline)) inline void loadBlock(__m512* acc0, __m512* acc1, const float* c,
                                                                        int64_t ldc, const float* bias, bool from_c,
                                                                        __mmask16 m0, __mmask16 m1)
{
  const __m512 b0 = bias != nullptr ? _mm512_maskz_loadu_ps(m0, bias) : _mm512_setzero_ps();
  const __m512 b1 = bias != nullptr ? _mm512_maskz_loadu_ps(m1, bias + 16) : _mm512_setzero_ps();
#pragma GCC unroll 12
  for (int r = 0; r < MR; ++r)
  {
    if (from_c)
    {
      acc0[r] = _mm512_add_ps(b0, _mm512_maskz_loadu_ps(m0, c + r * ldc));
      acc1[r] = _mm512_add_ps(b1, _mm512_maskz_loadu_ps(m1, c + r * ldc + 16));
    }
    else
    {
      acc0[r] = b0;
      acc1[r] = b1;
    }
  }
}

template <int MR>
__attribute__((target("avx512f"), always_inline)) inline void storeBlock(const __m512* acc0, const __m512* acc1,
                                                                         float* c, int64_t ldc, __mmask16 m0,
                                                                         __mmask16 m1)
{
#pragma GCC unroll 12
  for (int r = 0; r < MR; ++r)
  {
    _mm512_mask_storeu_ps(c + r * ldc, m0, acc0[r]);
    _mm512_mask_storeu_ps(c + r * ldc + 16, m1, acc1[r]);
  }
}

// c[r, 0:32] = (from_c ? c[r, 0:32] : 0) + bias + sum_kk a[r, kk] * b[kk, 0:32] for r < MR
// (bias null after the first k block). Masks cut the columns past n in the last panel.
template <int MR>
__attribute__((target("avx512f"))) void f32Micro(const float* a, int64_t lda, const float* b, int64_t kc, float* c,
                                                 int64_t ldc, const float* bias, bool from_c, __mmask16 m0,
                                                 __mmask16 m1)
{
  __m512 acc0[MR], acc1[MR];
  loadBlock<MR>(acc0, acc1, c, ldc, bias, from_c, m0, m1);
  for (int64_t kk = 0; kk < kc; ++kk)
  {
    // Few-row calls are bound by the weight stream: asking for the panel 8 KiB ahead keeps
    // more lines in flight than the hardware prefetcher alone (distances and hints compared in
    // docs/benchmarks.md; 2, 4, 16 and 32 KiB and an L2
    // hint were no better within the noise of this shared host).
    _mm_prefetch(reinterpret_cast<const char*>(b + kk * kPanelWidth) + kPrefetchBytes, _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + kk * kPanelWidth) + kPrefetchBytes + 64, _MM_HINT_T0);
    const __m512 b0 = _mm512_loadu_ps(b + kk * kPanelWidth);
    const __m512 b1 = _mm512_loadu_ps(b + kk * kPanelWidth + 16);
#pragma GCC unroll 12
    for (int r = 0; r < MR; ++r)
    {
      const __m512 av = _mm512_set1_ps(a[r * lda + kk]);
      acc0[r] = _mm512_fmadd_ps(av, b0, acc0[r]);
      acc1[r] = _mm512_fmadd_ps(av, b1, acc1[r]);
    }
  }
  storeBlock<MR>(acc0, acc1, c, ldc, m0, m1);
}

// bf16 counterpart: per k pair, one 32-bit broadcast of (a[r, 2i], a[r, 2i + 1]) against the
// panel's interleaved pairs; vdpbf16ps adds both products to the fp32 accumulator.
template <int MR>
__attribute__((target("avx512f,avx512bw,avx512bf16"))) void bf16Micro(const uint16_t* a, int64_t lda, const uint16_t* b,
                                                                      int64_t kc2, float* c, int64_t ldc,
                                                                      const float* bias, bool from_c, __mmask16 m0,
                                                                      __mmask16 m1)
{
  __m512 acc0[MR], acc1[MR];
  loadBlock<MR>(acc0, acc1, c, ldc, bias, from_c, m0, m1);
  for (int64_t kp = 0; kp < kc2; ++kp)
  {
    _mm_prefetch(reinterpret_cast<const char*>(b + kp * 2 * kPanelWidth) + kPrefetchBytes, _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + kp * 2 * kPanelWidth) + kPrefetchBytes + 64, _MM_HINT_T0);
    const __m512bh b0 = (__m512bh)_mm512_loadu_si512(b + kp * 2 * kPanelWidth);
    const __m512bh b1 = (__m512bh)_mm512_loadu_si512(b + kp * 2 * kPanelWidth + kPanelWidth);
#pragma GCC unroll 12
    for (int r = 0; r < MR; ++r)
    {
      int32_t pair;
      std::memcpy(&pair, a + r * lda + 2 * kp, sizeof(pair));
      const __m512bh av = (__m512bh)_mm512_set1_epi32(pair);
      acc0[r] = _mm512_dpbf16_ps(acc0[r], av, b0);
      acc1[r] = _mm512_dpbf16_ps(acc1[r], av, b1);
    }
  }
  storeBlock<MR>(acc0, acc1, c, ldc, m0, m1);
}

// bf16 panels with fp32 compute: the 32-bit lane of column j holds (w[j, 2i], w[j, 2i + 1])
// as bf16, so a shift left by 16 gives w[j, 2i] and clearing the low half gives
// w[j, 2i + 1], both exact in fp32. One ALU op per 16 weights beside MR FMAs, so the FMAs
// set the pace (rates in docs/benchmarks.md) while only half
// the bytes of fp32 panels come from memory.
template <int MR>
__attribute__((target("avx512f"))) void wideMicro(const float* a, int64_t lda, const uint16_t* b, int64_t kc2, float* c,
                                                  int64_t ldc, const float* bias, bool from_c, __mmask16 m0,
                                                  __mmask16 m1)
{
  __m512 acc0[MR], acc1[MR];
  loadBlock<MR>(acc0, acc1, c, ldc, bias, from_c, m0, m1);
  const __m512i high = _mm512_set1_epi32(static_cast<int32_t>(0xFFFF0000u));
  for (int64_t kp = 0; kp < kc2; ++kp)
  {
    _mm_prefetch(reinterpret_cast<const char*>(b + kp * 2 * kPanelWidth) + kPrefetchBytes, _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + kp * 2 * kPanelWidth) + kPrefetchBytes + 64, _MM_HINT_T0);
    const __m512i p0 = _mm512_loadu_si512(b + kp * 2 * kPanelWidth);
    const __m512i p1 = _mm512_loadu_si512(b + kp * 2 * kPanelWidth + kPanelWidth);
    const __m512 even0 = _mm512_castsi512_ps(_mm512_slli_epi32(p0, 16));  // w[0:16, 2 kp]
    const __m512 odd0 = _mm512_castsi512_ps(_mm512_and_si512(p0, high));  // w[0:16, 2 kp + 1]
    const __m512 even1 = _mm512_castsi512_ps(_mm512_slli_epi32(p1, 16));
    const __m512 odd1 = _mm512_castsi512_ps(_mm512_and_si512(p1, high));
#pragma GCC unroll 12
    for (int r = 0; r < MR; ++r)
    {
      const __m512 ae = _mm512_set1_ps(a[r * lda + 2 * kp]);
      const __m512 ao = _mm512_set1_ps(a[r * lda + 2 * kp + 1]);
      acc0[r] = _mm512_fmadd_ps(ao, odd0, _mm512_fmadd_ps(ae, even0, acc0[r]));
      acc1[r] = _mm512_fmadd_ps(ao, odd1, _mm512_fmadd_ps(ae, even1, acc1[r]));
    }
  }
  storeBlock<MR>(acc0, acc1, c, ldc, m0, m1);
}

#pragma GCC diagnostic pop

// AVX2 + FMA counterparts for hosts without AVX-512, on the same panels. 16 ymm registers
// hold MR x NV accumulators of 8 columns (MR NV <= 12) beside the weight and broadcast
// registers: 6 rows x 16 columns (half a panel, col0 = 0 or 16) for the many-row case, the
// classic AVX2 GEMM tile (12 FMA chains per k, 2 weight loads and 6 broadcasts), and up to
// 3 rows x the whole panel for 1-3 rows, where the weights stream from memory once and the
// 128 bytes of a panel row are read in order. No masks in AVX2: partial panels run on a
// padded tile (runPanelAvx2).
template <int MR, int NV>
__attribute__((target("avx2,fma"))) void f32MicroAvx2(const float* a, int64_t lda, const float* b, int64_t kc, float* c,
                                                      int64_t ldc, const float* bias, bool from_c)
{
  __m256 acc[MR][NV];
#pragma GCC unroll 6
  for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
    {
      __m256 init = bias != nullptr ? _mm256_loadu_ps(bias + 8 * v) : _mm256_setzero_ps();
      if (from_c)
        init = _mm256_add_ps(init, _mm256_loadu_ps(c + r * ldc + 8 * v));
      acc[r][v] = init;
    }
  for (int64_t kk = 0; kk < kc; ++kk)
  {
    // The weight stream 8 KiB ahead, as in the AVX-512 kernels (one line per 64 bytes read).
    _mm_prefetch(reinterpret_cast<const char*>(b + kk * kPanelWidth) + kPrefetchBytes, _MM_HINT_T0);
    if (NV > 2)
      _mm_prefetch(reinterpret_cast<const char*>(b + kk * kPanelWidth) + kPrefetchBytes + 64, _MM_HINT_T0);
    __m256 bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
      bv[v] = _mm256_loadu_ps(b + kk * kPanelWidth + 8 * v);
#pragma GCC unroll 6
    for (int r = 0; r < MR; ++r)
    {
      const __m256 av = _mm256_broadcast_ss(a + r * lda + kk);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v)
        acc[r][v] = _mm256_fmadd_ps(av, bv[v], acc[r][v]);
    }
  }
#pragma GCC unroll 6
  for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
      _mm256_storeu_ps(c + r * ldc + 8 * v, acc[r][v]);
}

// bf16 panels widened to fp32 with AVX2 (the split of wideMicro: shift left by 16 for the
// even k, clear the low half for the odd k). One vector of 8 columns at a time, so that its
// two widened forms and the two broadcasts fit beside 12 accumulators.
template <int MR, int NV>
__attribute__((target("avx2,fma"))) void wideMicroAvx2(const float* a, int64_t lda, const uint16_t* b, int64_t kc2,
                                                       float* c, int64_t ldc, const float* bias, bool from_c)
{
  __m256 acc[MR][NV];
#pragma GCC unroll 6
  for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
    {
      __m256 init = bias != nullptr ? _mm256_loadu_ps(bias + 8 * v) : _mm256_setzero_ps();
      if (from_c)
        init = _mm256_add_ps(init, _mm256_loadu_ps(c + r * ldc + 8 * v));
      acc[r][v] = init;
    }
  const __m256i high = _mm256_set1_epi32(static_cast<int32_t>(0xFFFF0000u));
  for (int64_t kp = 0; kp < kc2; ++kp)
  {
    const uint16_t* row = b + kp * 2 * kPanelWidth;
    _mm_prefetch(reinterpret_cast<const char*>(row) + kPrefetchBytes, _MM_HINT_T0);
    if (NV > 2)
      _mm_prefetch(reinterpret_cast<const char*>(row) + kPrefetchBytes + 64, _MM_HINT_T0);
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
    {
      const __m256i p = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(row + 16 * v));
      const __m256 even = _mm256_castsi256_ps(_mm256_slli_epi32(p, 16));
      const __m256 odd = _mm256_castsi256_ps(_mm256_and_si256(p, high));
#pragma GCC unroll 6
      for (int r = 0; r < MR; ++r)
      {
        acc[r][v] = _mm256_fmadd_ps(_mm256_broadcast_ss(a + r * lda + 2 * kp), even, acc[r][v]);
        acc[r][v] = _mm256_fmadd_ps(_mm256_broadcast_ss(a + r * lda + 2 * kp + 1), odd, acc[r][v]);
      }
    }
  }
#pragma GCC unroll 6
  for (int r = 0; r < MR; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
      _mm256_storeu_ps(c + r * ldc + 8 * v, acc[r][v]);
}

using F32Fn = void (*)(const float*, int64_t, const float*, int64_t, float*, int64_t, const float*, bool, __mmask16,
                       __mmask16);
using Bf16Fn = void (*)(const uint16_t*, int64_t, const uint16_t*, int64_t, float*, int64_t, const float*, bool,
                        __mmask16, __mmask16);
using WideFn = void (*)(const float*, int64_t, const uint16_t*, int64_t, float*, int64_t, const float*, bool, __mmask16,
                        __mmask16);

template <typename Fn, template <int> class Pick, size_t... I>
constexpr std::array<Fn, sizeof...(I)> table(std::index_sequence<I...>)
{
  return {Pick<static_cast<int>(I) + 1>::fn...};
}
template <int MR>
struct PickF32
{
  static constexpr F32Fn fn = &f32Micro<MR>;
};
template <int MR>
struct PickBf16
{
  static constexpr Bf16Fn fn = &bf16Micro<MR>;
};
template <int MR>
struct PickWide
{
  static constexpr WideFn fn = &wideMicro<MR>;
};
constexpr auto kF32 = table<F32Fn, PickF32>(std::make_index_sequence<kMaxRows>());
constexpr auto kWide = table<WideFn, PickWide>(std::make_index_sequence<kMaxRows>());
constexpr auto kBf16 = table<Bf16Fn, PickBf16>(std::make_index_sequence<kMaxRows>());

// AVX2 tables: [MR - 1] for the half-panel tile (MR <= 6) and the whole-panel one (MR <= 3).
constexpr int kAvx2Rows = 6;
constexpr int kAvx2WideRows = 3;
using F32Avx2Fn = void (*)(const float*, int64_t, const float*, int64_t, float*, int64_t, const float*, bool);
using WideAvx2Fn = void (*)(const float*, int64_t, const uint16_t*, int64_t, float*, int64_t, const float*, bool);
template <int NV, size_t... I>
constexpr std::array<F32Avx2Fn, sizeof...(I)> f32Avx2Table(std::index_sequence<I...>)
{
  return {&f32MicroAvx2<static_cast<int>(I) + 1, NV>...};
}
template <int NV, size_t... I>
constexpr std::array<WideAvx2Fn, sizeof...(I)> wideAvx2Table(std::index_sequence<I...>)
{
  return {&wideMicroAvx2<static_cast<int>(I) + 1, NV>...};
}
constexpr auto kF32Half = f32Avx2Table<2>(std::make_index_sequence<kAvx2Rows>());
constexpr auto kF32Whole = f32Avx2Table<4>(std::make_index_sequence<kAvx2WideRows>());
constexpr auto kWideHalf = wideAvx2Table<2>(std::make_index_sequence<kAvx2Rows>());
constexpr auto kWideWhole = wideAvx2Table<4>(std::make_index_sequence<kAvx2WideRows>());
// k extent of one AVX2 block: half a panel block (f32 256 x 16 x 4 B, bf16 256 pairs x 16 x
// 4 B = 16 KiB) stays in the 32 KiB L1 while the 6-row blocks of a prefill pass over it.
constexpr int64_t kBlockAvx2F32 = 256;
constexpr int64_t kBlockAvx2Pairs = 256;

}  // namespace

bool packedAvailable(torch::ScalarType storage, torch::ScalarType compute)
{
  if (compute == torch::kFloat32 && (storage == torch::kFloat32 || storage == torch::kBFloat16))
    return cpuHasAvx512() || cpuHasAvx2Fma();
  if (storage == torch::kBFloat16 && compute == torch::kBFloat16)
    return cpuHasBf16();
  return false;
}

PackedMatrix packWeight(const torch::Tensor& w, torch::ScalarType compute)
{
  if (w.dim() != 2)
    throw Error("", "packWeight", "weight must be 2-D, got " + std::to_string(w.dim()) + " dims");
  const torch::ScalarType type = w.scalar_type();
  if (type != torch::kFloat32 && type != torch::kBFloat16)
    throw Error("", "packWeight", "packed weights are f32 or bf16, got " + dtypeName(type));
  if (compute != type && !(type == torch::kBFloat16 && compute == torch::kFloat32))
    throw Error("", "packWeight",
                "a " + dtypeName(type) + " weight packs for " + dtypeName(type) +
                    (type == torch::kBFloat16 ? " or f32" : "") + " compute, not " + dtypeName(compute));
  torch::NoGradGuard no_grad;
  const int64_t n = w.size(0), k = w.size(1);
  const int64_t panels = (n + kPanelWidth - 1) / kPanelWidth;
  const int64_t kp = type == torch::kBFloat16 ? (k + 1) / 2 * 2 : k;
  // Zero rows up to a whole number of panels (and a zero column for odd k in bf16).
  torch::Tensor padded = torch::constant_pad_nd(w.detach(), {0, kp - k, 0, panels * kPanelWidth - n}, 0.0);
  PackedMatrix p;
  p.n = n;
  p.k = k;
  p.f32_compute = type == torch::kBFloat16 && compute == torch::kFloat32;
  if (type == torch::kFloat32)
    p.data = padded.view({panels, kPanelWidth, k}).transpose(1, 2).contiguous();  // [P, k, 32]
  else
    p.data = padded.view({panels, kPanelWidth, kp / 2, 2})
                 .permute({0, 2, 1, 3})
                 .contiguous()
                 .view({panels, kp / 2, 2 * kPanelWidth});  // [P, kp/2, 64]
  return p;
}

PackedMatrix packGated(const torch::Tensor& gate_up, torch::ScalarType compute)
{
  if (gate_up.dim() != 2 || gate_up.size(0) % 2 != 0)
    throw Error("", "packGated", "gate/up stack must be 2-D with an even row count, got " + c10::str(gate_up.sizes()));
  const int64_t n = gate_up.size(0) / 2;
  const PackedMatrix g = packWeight(gate_up.narrow(0, 0, n), compute), u = packWeight(gate_up.narrow(0, n, n), compute);
  PackedMatrix p;
  p.n = n;
  p.k = g.k;
  p.gated = true;
  p.f32_compute = g.f32_compute;
  std::vector<int64_t> shape = g.data.sizes().vec();
  shape[0] *= 2;
  p.data = torch::stack({g.data, u.data}, 1).view(shape);  // gate panel j at 2j, up panel j at 2j + 1
  return p;
}

torch::Tensor unpackWeight(const PackedMatrix& p)
{
  if (!p.defined())
    throw Error("", "unpackWeight", "matrix is not packed");
  torch::NoGradGuard no_grad;
  if (p.gated)
  {
    const int64_t pairs = p.data.size(0) / 2;
    std::vector<int64_t> shape = p.data.sizes().vec();
    shape[0] = pairs;
    shape.insert(shape.begin() + 1, 2);
    const torch::Tensor both = p.data.view(shape);
    PackedMatrix half = p;
    half.gated = false;
    half.data = both.select(1, 0);
    const torch::Tensor gate = unpackWeight(half);
    half.data = both.select(1, 1);
    return torch::cat({gate, unpackWeight(half)}, 0);
  }
  const int64_t panels = p.data.size(0);
  torch::Tensor rows;
  if (p.type() == torch::kFloat32)
    rows = p.data.transpose(1, 2).reshape({panels * kPanelWidth, p.k});
  else
    rows = p.data.view({panels, p.data.size(1), kPanelWidth, 2})
               .permute({0, 2, 1, 3})
               .reshape({panels * kPanelWidth, p.data.size(1) * 2})
               .narrow(1, 0, p.k);
  return rows.narrow(0, 0, p.n).contiguous();
}

namespace
{
// runPanel for AVX2 hosts (fp32 compute on f32 or bf16 panels). A partial last panel runs on
// a 32-column tile padded with zeros (the panel's columns past n are zero weights), and only
// its valid columns go back to y.
void runPanelAvx2(const void* a_in, int64_t m, int64_t lda, const PackedMatrix& w, int64_t panel, int64_t valid,
                  const float* bias, bool accumulate, float* y, int64_t ldy)
{
  thread_local std::vector<float> tile;
  float bias_pad[kPanelWidth];
  float* c = y;
  int64_t ldc = ldy;
  if (valid < kPanelWidth)
  {
    tile.assign(static_cast<size_t>(m * kPanelWidth), 0.0f);
    if (accumulate)
      for (int64_t r = 0; r < m; ++r)
        std::memcpy(tile.data() + r * kPanelWidth, y + r * ldy, static_cast<size_t>(valid) * sizeof(float));
    if (bias != nullptr)
    {
      std::fill(bias_pad, bias_pad + kPanelWidth, 0.0f);
      std::memcpy(bias_pad, bias, static_cast<size_t>(valid) * sizeof(float));
      bias = bias_pad;
    }
    c = tile.data();
    ldc = kPanelWidth;
  }
  const float* a = static_cast<const float*>(a_in);
  // Weights per k step (floats of a panel row; bf16: per k pair, in 16-bit units) and the
  // k steps of a block.
  const bool f32 = w.type() == torch::kFloat32;
  const int64_t steps = f32 ? w.k : w.data.size(1);
  const int64_t block = f32 ? kBlockAvx2F32 : kBlockAvx2Pairs;
  const float* bf = f32 ? w.data.data_ptr<float>() + panel * w.k * kPanelWidth : nullptr;
  const uint16_t* bw =
      f32 ? nullptr
          : reinterpret_cast<const uint16_t*>(w.data.data_ptr<at::BFloat16>()) + panel * steps * 2 * kPanelWidth;
  for (int64_t s0 = 0; s0 < steps; s0 += block)
  {
    const int64_t sc = std::min(block, steps - s0);
    const float* bias_k = s0 == 0 ? bias : nullptr;
    const bool from_c = s0 > 0 || accumulate;
    const int64_t a_off = f32 ? s0 : 2 * s0;  // input column of the block
    if (m <= kAvx2WideRows)
    {
      const int mr = static_cast<int>(m);
      if (f32)
        kF32Whole[mr - 1](a + a_off, lda, bf + s0 * kPanelWidth, sc, c, ldc, bias_k, from_c);
      else
        kWideWhole[mr - 1](a + a_off, lda, bw + s0 * 2 * kPanelWidth, sc, c, ldc, bias_k, from_c);
      continue;
    }
    for (int64_t r0 = 0; r0 < m; r0 += kAvx2Rows)
    {
      const int mr = static_cast<int>(std::min<int64_t>(kAvx2Rows, m - r0));
      for (int64_t col0 = 0; col0 < kPanelWidth; col0 += 16)
      {
        const float* bh = bias_k != nullptr ? bias_k + col0 : nullptr;
        if (f32)
          kF32Half[mr - 1](a + r0 * lda + a_off, lda, bf + s0 * kPanelWidth + col0, sc, c + r0 * ldc + col0, ldc, bh,
                           from_c);
        else  // 16 columns of a pair row: 16 32-bit lanes, 32 bf16 values
          kWideHalf[mr - 1](a + r0 * lda + a_off, lda, bw + s0 * 2 * kPanelWidth + 2 * col0, sc, c + r0 * ldc + col0,
                            ldc, bh, from_c);
      }
    }
  }
  if (c != y)
    for (int64_t r = 0; r < m; ++r)
      std::memcpy(y + r * ldy, tile.data() + r * kPanelWidth, static_cast<size_t>(valid) * sizeof(float));
}

// One panel's 32 (valid: fewer in the last panel) output columns for all m rows:
// y[:, 0:32] = (accumulate ? y : 0) + bias + a W_panel^T, k blocked.
void runPanel(const void* a, int64_t m, int64_t lda, const PackedMatrix& w, int64_t panel, int64_t valid,
              const float* bias, bool accumulate, float* y, int64_t ldy)
{
  if (!cpuHasAvx512())
  {
    runPanelAvx2(a, m, lda, w, panel, valid, bias, accumulate, y, ldy);
    return;
  }
  const int64_t k = w.k;
  auto mask = [](int64_t bits) { return static_cast<__mmask16>(bits >= 16 ? 0xFFFF : (1u << bits) - 1u); };
  const __mmask16 m0 = mask(valid), m1 = mask(std::max<int64_t>(0, valid - 16));
  if (w.type() == torch::kFloat32)
  {
    const float* ap = static_cast<const float*>(a);
    const float* b = w.data.data_ptr<float>() + panel * k * kPanelWidth;
    for (int64_t k0 = 0; k0 < k; k0 += kBlockF32)
    {
      const int64_t kc = std::min(kBlockF32, k - k0);
      for (int64_t r0 = 0; r0 < m; r0 += kMaxRows)
      {
        const int64_t mr = std::min<int64_t>(kMaxRows, m - r0);
        kF32[mr - 1](ap + r0 * lda + k0, lda, b + k0 * kPanelWidth, kc, y + r0 * ldy, ldy, k0 == 0 ? bias : nullptr,
                     k0 > 0 || accumulate, m0, m1);
      }
    }
    return;
  }
  const int64_t pairs = w.data.size(1);
  const auto* b = reinterpret_cast<const uint16_t*>(w.data.data_ptr<at::BFloat16>()) + panel * pairs * 2 * kPanelWidth;
  for (int64_t q0 = 0; q0 < pairs; q0 += kBlockPairs)
  {
    const int64_t kc2 = std::min(kBlockPairs, pairs - q0);
    for (int64_t r0 = 0; r0 < m; r0 += kMaxRows)
    {
      const int64_t mr = std::min<int64_t>(kMaxRows, m - r0);
      if (w.f32_compute)
        kWide[mr - 1](static_cast<const float*>(a) + r0 * lda + 2 * q0, lda, b + q0 * 2 * kPanelWidth, kc2,
                      y + r0 * ldy, ldy, q0 == 0 ? bias : nullptr, q0 > 0 || accumulate, m0, m1);
      else
        kBf16[mr - 1](static_cast<const uint16_t*>(a) + r0 * lda + 2 * q0, lda, b + q0 * 2 * kPanelWidth, kc2,
                      y + r0 * ldy, ldy, q0 == 0 ? bias : nullptr, q0 > 0 || accumulate, m0, m1);
    }
  }
}
}  // namespace

void packedPanels(const void* a, int64_t m, int64_t lda, const PackedMatrix& w, const float* bias, bool accumulate,
                  float* y, int64_t ldy, int64_t p0, int64_t p1)
{
  for (int64_t p = p0; p < p1; ++p)
    runPanel(a, m, lda, w, p, std::min<int64_t>(kPanelWidth, w.n - p * kPanelWidth),
             bias != nullptr ? bias + p * kPanelWidth : nullptr, accumulate, y + p * kPanelWidth, ldy);
}

void packedGatedPanels(const void* a, int64_t m, int64_t lda, const PackedMatrix& w, float* y, int64_t ldy, int64_t p0,
                       int64_t p1)
{
  // The gate and up tiles of a panel pair stay in L1; only the product leaves. Per-thread
  // tiles, kept between calls: the few-row forward calls this once per claim of 2 pairs.
  thread_local std::vector<float> gate, up;
  if (gate.size() < static_cast<size_t>(m * kPanelWidth))
  {
    gate.resize(static_cast<size_t>(m * kPanelWidth));
    up.resize(static_cast<size_t>(m * kPanelWidth));
  }
  for (int64_t p = p0; p < p1; ++p)
  {
    const int64_t valid = std::min<int64_t>(kPanelWidth, w.n - p * kPanelWidth);
    runPanel(a, m, lda, w, 2 * p, valid, nullptr, false, gate.data(), kPanelWidth);
    runPanel(a, m, lda, w, 2 * p + 1, valid, nullptr, false, up.data(), kPanelWidth);
    for (int64_t r = 0; r < m; ++r)
      swigluRow(gate.data() + r * kPanelWidth, up.data() + r * kPanelWidth, valid, y + r * ldy + p * kPanelWidth);
  }
}

int64_t packedInputStride(const PackedMatrix& w)
{
  return w.type() == torch::kBFloat16 ? w.data.size(1) * 2 : w.k;
}

namespace
{
__attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16"))) void toBf16Avx512(const float* x, int64_t n,
                                                                                  uint16_t* out)
{
  int64_t i = 0;
  for (; i + 16 <= n; i += 16)
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + i), (__m256i)_mm512_cvtneps_pbh(_mm512_loadu_ps(x + i)));
  if (i < n)
  {
    const __mmask16 lanes = static_cast<__mmask16>((1u << (n - i)) - 1u);
    _mm256_mask_storeu_epi16(out + i, lanes, (__m256i)_mm512_cvtneps_pbh(_mm512_maskz_loadu_ps(lanes, x + i)));
  }
}
}  // namespace

void toPanelInput(const float* x, int64_t n, const PackedMatrix& w, void* out)
{
  if (w.inputType() == torch::kFloat32)
    std::memcpy(out, x, static_cast<size_t>(n) * sizeof(float));
  else
    toBf16Avx512(x, n, static_cast<uint16_t*>(out));
}

namespace
{
// The checks both packed entry points share, and x [m, k] in the panel dtype with rows of
// packedInputStride(w) values (bf16, odd k: a zero pair partner).
torch::Tensor panelInputRows(const char* fn, const torch::Tensor& x, const PackedMatrix& w, bool gated)
{
  if (!w.defined())
    throw Error("", fn, "matrix is not packed");
  if (w.gated != gated)
    throw Error("", fn,
                gated ? "matrix is not a packed gate/up pair" : "a gate/up pair runs through packedGatedLinear");
  if (!packedAvailable(w.type(), w.inputType()))
    throw c10::Error({__func__, __FILE__, __LINE__},
                     "packed " + dtypeName(w.type()) + " kernels with " + dtypeName(w.inputType()) +
                         " compute need AVX-512" + (w.inputType() == torch::kFloat32 ? " or AVX2 + FMA" : "-BF16"));
  if (x.dim() != 2 || x.size(1) != w.k)
    throw Error("", fn, "input must be [m, " + std::to_string(w.k) + "], got " + c10::str(x.sizes()));
  torch::Tensor xa = x.to(w.inputType()).contiguous();
  const int64_t lda = packedInputStride(w);
  return lda == w.k ? xa : torch::constant_pad_nd(xa, {0, lda - w.k}, 0.0);
}
}  // namespace

torch::Tensor packedLinear(const torch::Tensor& x, const PackedMatrix& w, const torch::Tensor& bias)
{
  const torch::Tensor xa = panelInputRows("packedLinear", x, w, /*gated=*/false);
  const int64_t m = x.size(0), n = w.n, lda = xa.size(1);
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  if (m == 0)
    return y;
  torch::Tensor bf;
  if (bias.defined())
  {
    if (bias.numel() != n)
      throw Error("", "packedLinear", "bias has " + std::to_string(bias.numel()) + " values for " + std::to_string(n));
    bf = bias.to(torch::kFloat32).reshape({n}).contiguous();
  }
  const void* ap = xa.data_ptr();
  const float* bias_p = bf.defined() ? bf.data_ptr<float>() : nullptr;
  float* yp = y.data_ptr<float>();
  forPanelsInParallel(packedPanelCount(w),
                      [&](int64_t p0, int64_t p1) { packedPanels(ap, m, lda, w, bias_p, false, yp, n, p0, p1); });
  return y;
}

torch::Tensor packedLinearReference(const torch::Tensor& x, const PackedMatrix& w, const torch::Tensor& bias)
{
  if (w.gated)
    throw Error("", "packedLinearReference", "a gate/up pair has no single product");
  const torch::Tensor wf = unpackWeight(w).to(torch::kFloat32).contiguous();
  // The inputs as the kernels read them (bf16 compute: rounded to bf16).
  const torch::Tensor xf = x.to(w.inputType()).to(torch::kFloat32).contiguous();
  const torch::Tensor bf = bias.defined() ? bias.to(torch::kFloat32).reshape({w.n}).contiguous() : torch::Tensor();
  const int64_t m = xf.size(0), n = w.n, k = w.k;
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const float* wp = wf.data_ptr<float>();
  const float* xp = xf.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  for (int64_t r = 0; r < m; ++r)
    for (int64_t c = 0; c < n; ++c)
    {
      double sum = bf.defined() ? static_cast<double>(bf.data_ptr<float>()[c]) : 0.0;
      for (int64_t i = 0; i < k; ++i)
        sum += static_cast<double>(xp[r * k + i]) * static_cast<double>(wp[c * k + i]);
      yp[r * n + c] = static_cast<float>(sum);
    }
  return y;
}

torch::Tensor packedGatedLinear(const torch::Tensor& x, const PackedMatrix& w)
{
  const torch::Tensor xa = panelInputRows("packedGatedLinear", x, w, /*gated=*/true);
  const int64_t m = x.size(0), n = w.n, lda = xa.size(1);
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  if (m == 0)
    return y;
  const void* ap = xa.data_ptr();
  float* yp = y.data_ptr<float>();
  forPanelsInParallel(packedPanelCount(w),
                      [&](int64_t p0, int64_t p1) { packedGatedPanels(ap, m, lda, w, yp, n, p0, p1); });
  return y;
}

}  // namespace nn
}  // namespace dh_vlm
