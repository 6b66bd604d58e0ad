// Kernel candidates and their load-time timing.
#include "dh_vlm/nn/compute_path.h"

#include <immintrin.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
const char* kernelName(Kernel k)
{
  switch (k)
  {
    case Kernel::Linear:
      return "linear";
    case Kernel::Mv:
      return "mv";
    case Kernel::Onednn:
      return "onednn";
    case Kernel::Bf16Dot:
      return "bf16dot";
    case Kernel::F32Dot:
      return "f32dot";
  }
  return "?";
}

torch::ScalarType parseDtype(const std::string& name, const std::string& field)
{
  if (name == "f32" || name == "float32" || name == "F32")
    return torch::kFloat32;
  if (name == "f16" || name == "float16" || name == "F16")
    return torch::kFloat16;
  if (name == "bf16" || name == "bfloat16" || name == "BF16")
    return torch::kBFloat16;
  throw Error("", field, "unknown dtype '" + name + "' (f32, f16 or bf16)");
}

std::string dtypeName(torch::ScalarType t)
{
  switch (t)
  {
    case torch::kFloat32:
      return "f32";
    case torch::kFloat16:
      return "f16";
    case torch::kBFloat16:
      return "bf16";
    default:
      return c10::toString(t);
  }
}

bool cpuHasBf16()
{
  static const bool has = []
  {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line))
    {
      if (line.rfind("flags", 0) != 0)
        continue;
      std::istringstream words(line);
      std::string w;
      while (words >> w)
        if (w == "avx512_bf16" || w == "amx_bf16")
          return true;
      return false;
    }
    return false;
  }();
  return has;
}

namespace
{
// GCC 12 reports the undefined operands inside the AVX-512 extract/shuffle intrinsics as
// maybe-uninitialized wherever they are inlined (GCC bug 105593); that warning is off for the
// kernels below only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

// Horizontal sum. A sum through memory instead made the few-row kernels about 20 % slower at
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

// Few-row GEMM y[m, n] = x[m, k] w[n, k]^T for m <= 32, weights streamed once: tiles of 4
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
        // (measured 1.2-1.8x on 11 rows with weights not in cache).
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

bool cpuHasAvx512()
{
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
}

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

torch::Tensor f32Gemv(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  const bool bf16 = w.scalar_type() == torch::kBFloat16;
  if (!cpuHasAvx512() || !(bf16 || w.scalar_type() == torch::kFloat32) || !w.is_contiguous())
    throw c10::Error({__func__, __FILE__, __LINE__}, "f32dot needs a contiguous fp32 or bf16 weight and AVX512F");
  const int64_t n = w.size(0), k = w.size(1), m = x2.size(0);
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

torch::Tensor bf16Gemv(const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  if (!cpuHasBf16() || w.scalar_type() != torch::kBFloat16 || !w.is_contiguous())
    throw c10::Error({__func__, __FILE__, __LINE__}, "bf16dot needs a contiguous bf16 weight and AVX512-BF16");
  const int64_t n = w.size(0), k = w.size(1), m = x2.size(0);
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

torch::Tensor runKernel(Kernel kernel, const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  switch (kernel)
  {
    case Kernel::Mv:
    {
      torch::Tensor y = torch::mv(w, x2.select(0, 0));
      if (b.defined())
        y = y + b;
      return y.unsqueeze(0);
    }
    case Kernel::Onednn:
    {
      const c10::optional<torch::Tensor> bias = b.defined() ? c10::optional<torch::Tensor>(b) : c10::nullopt;
      return torch::mkldnn_linear(x2.contiguous().to_mkldnn(), w, bias).to_dense();
    }
    case Kernel::Bf16Dot:
      return bf16Gemv(x2, w, b);
    case Kernel::F32Dot:
      return f32Gemv(x2, w, b);
    case Kernel::Linear:
    default:
      return torch::linear(x2, w, b);
  }
}
}  // namespace

torch::Tensor applyLinear(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          const KernelChoice& choice, const PackedMatrix* packed)
{
  if (packed != nullptr && packed->defined())
  {
    if (torch::GradMode::is_enabled())
      throw Error("", "applyLinear", "packed weights are for inference; unpack them to train");
    const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
    torch::Tensor y = packedLinear(x.reshape({-1, packed->k}), *packed, bias);
    auto shape = lead;
    shape.push_back(packed->n);
    return y.view(shape);
  }
  if (torch::GradMode::is_enabled())
  {
    const torch::Tensor w = weight.scalar_type() == torch::kFloat32 ? weight : weight.to(torch::kFloat32);
    return torch::linear(x, w, bias);
  }
  const int64_t in = weight.size(1), out = weight.size(0);
  const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
  torch::Tensor x2 = x.reshape({-1, in});
  const int64_t rows = x2.size(0);
  Kernel k = rows == 1 ? choice.decode : rows <= KernelChoice::kSmallRows ? choice.small : choice.prefill;
  if (k == Kernel::Mv && rows != 1)
    k = Kernel::Linear;
  if ((k == Kernel::Bf16Dot || k == Kernel::F32Dot) && rows > KernelChoice::kSmallRows)
    k = Kernel::Linear;
  // Per-call conversion of 16-bit storage to the compute type (one layer at a time, so only
  // one layer's fp32 copy exists at once), except where the fp32 dot kernel widens bf16
  // weights itself.
  const bool widened = k == Kernel::F32Dot && weight.scalar_type() == torch::kBFloat16;
  torch::Tensor w = weight.scalar_type() == choice.compute || widened ? weight : weight.to(choice.compute);
  torch::Tensor b = bias.defined() && bias.scalar_type() != choice.compute ? bias.to(choice.compute) : bias;
  if (x2.scalar_type() != choice.compute)
    x2 = x2.to(choice.compute);
  // The dot kernels add the fp32 bias themselves (no rounding of the bias to bf16).
  torch::Tensor y = runKernel(k, x2, w, k == Kernel::Bf16Dot || k == Kernel::F32Dot ? bias : b);
  if (y.scalar_type() != torch::kFloat32)
    y = y.to(torch::kFloat32);
  auto shape = lead;
  shape.push_back(out);
  return y.view(shape);
}

KernelSelector::KernelSelector(const ComputeOptions& options) : options_(options), compute_(options.compute)
{
  if (compute_ != torch::kFloat32 && compute_ != torch::kBFloat16)
    throw Error("", "compute", "compute dtype must be f32 or bf16, got " + dtypeName(compute_));
  if (compute_ == torch::kBFloat16 && !(cpuHasBf16() && options.allow_bf16))
    compute_ = torch::kFloat32;  // no BF16 instructions: bf16 GEMM would be emulated and slow
}

KernelChoice KernelSelector::choose(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head)
{
  KernelChoice choice;
  choice.compute = compute_;
  const int64_t out = weight.size(0), in = weight.size(1);
  // The vocabulary projection is not packed: a second copy of it would cost hundreds of MB
  // while it is timed, and it shares its storage with the embedding.
  // bf16 weights with fp32 compute pack too (widened in registers), not f16 ones.
  const bool can_pack = options_.packing != Packing::Never && !vocabulary_head &&
                        (weight.scalar_type() == compute_ || weight.scalar_type() == torch::kBFloat16) &&
                        packedAvailable(weight.scalar_type(), compute_);
  if (!options_.measure)
  {
    choice.packed = can_pack && options_.packing == Packing::Always;
    return choice;
  }
  const auto key = std::make_tuple(out, in);
  auto it = cache_.find(key);
  if (it != cache_.end())
    return it->second;
  torch::NoGradGuard no_grad;
  using Clock = std::chrono::steady_clock;
  // The vocabulary projection is timed on fewer rows: at 128 rows it would cost seconds at
  // load time, and prompts request logits for a few rows only. (A size rule instead also
  // caught the 7B shape's MLP matrices, which then ran an untimed GEMM at 150 GFLOPS.)
  const int64_t many = vocabulary_head ? 8 : 128;
  // GFLOPS of call() on `rows` rows: best of 3 batches of repetitions, so that a burst of
  // load from other processes does not decide the choice.
  auto time_call = [&](const auto& call, int64_t rows)
  {
    call();  // warm-up (the first oneDNN call creates its primitive)
    const double flop = 2.0 * static_cast<double>(rows * in * out);
    // Enough repetitions for ~10 ms of work, at least 2.
    const int reps = std::max(2, static_cast<int>(std::min(30.0, 1e-2 / (flop / 50e9))));
    double best_s = 1e30;
    for (int trial = 0; trial < 3; ++trial)
    {
      const auto t0 = Clock::now();
      for (int r = 0; r < reps; ++r)
        call();
      best_s = std::min(best_s, std::chrono::duration<double>(Clock::now() - t0).count() / reps);
    }
    return flop / best_s / 1e9;
  };
  auto time_kernel = [&](Kernel k, int64_t rows, const torch::Tensor& x)
  {
    KernelChoice c = choice;
    c.decode = c.small = c.prefill = k;
    return time_call([&] { applyLinear(x, weight, bias, c); }, rows);
  };
  auto best = [&](std::initializer_list<Kernel> ks, int64_t rows, double* gflops)
  {
    const torch::Tensor x = torch::randn({rows, in});
    Kernel b = *ks.begin();
    double g = -1.0;
    for (Kernel k : ks)
    {
      // oneDNN reorders a dense weight into its blocked layout on every call: for the
      // vocabulary projection that is a transient copy of hundreds of MB (peak RSS), and
      // it never won there.
      if (vocabulary_head && k == Kernel::Onednn)
        continue;
      double v = -1.0;
      try
      {
        v = time_kernel(k, rows, x);
      }
      catch (const c10::Error&)
      {
        continue;  // kernel unavailable for this dtype/shape in this libtorch build
      }
      if (v > g)
      {
        g = v;
        b = k;
      }
    }
    *gflops = g;
    return b;
  };
  // A bf16 vocabulary head with fp32 compute: every kernel but the fp32 dot kernel (which
  // widens the weights as it loads them) converts the whole matrix to an fp32 copy per call
  // (545 MB for the 0.5B shape) at load time and in every decode step, so it is not timed
  // against them; more than kSmallRows rows of logits still go through Linear.
  if (vocabulary_head && compute_ == torch::kFloat32 && weight.scalar_type() == torch::kBFloat16 && cpuHasAvx512())
  {
    choice.decode = best({Kernel::F32Dot}, 1, &choice.decode_gflops);
    choice.small = best({Kernel::F32Dot}, 16, &choice.small_gflops);
    choice.prefill = Kernel::Linear;
    cache_[key] = choice;
    return choice;
  }
  if (compute_ == torch::kBFloat16)
    choice.decode = best({Kernel::Bf16Dot, Kernel::Mv, Kernel::Linear, Kernel::Onednn}, 1, &choice.decode_gflops);
  else
    choice.decode = best({Kernel::F32Dot, Kernel::Mv, Kernel::Linear, Kernel::Onednn}, 1, &choice.decode_gflops);
  if (compute_ == torch::kBFloat16)
    choice.small = best({Kernel::Bf16Dot, Kernel::Linear, Kernel::Onednn}, 16, &choice.small_gflops);
  else
    choice.small = best({Kernel::F32Dot, Kernel::Linear, Kernel::Onednn}, 16, &choice.small_gflops);
  choice.prefill = best({Kernel::Linear, Kernel::Onednn}, many, &choice.prefill_gflops);
  // The packed GEMM runs on a packed copy of this weight (transient: the caller packs the
  // real one if it wins).
  if (can_pack)
  {
    const PackedMatrix packed = packWeight(weight, compute_);
    const int64_t rows[3] = {1, 16, many};
    double log_speedup = 0.0;
    const double other[3] = {choice.decode_gflops, choice.small_gflops, choice.prefill_gflops};
    for (int i = 0; i < 3; ++i)
    {
      const torch::Tensor x = torch::randn({rows[i], in});
      choice.packed_gflops[i] = time_call([&] { packedLinear(x, packed, bias); }, rows[i]);
      log_speedup += std::log(choice.packed_gflops[i] / std::max(other[i], 1e-9));
    }
    choice.packed = options_.packing == Packing::Always || log_speedup > 0.0;
  }
  cache_[key] = choice;
  return choice;
}

std::string KernelSelector::report() const
{
  std::ostringstream os;
  for (const auto& [key, c] : cache_)
  {
    os << std::get<0>(key) << "x" << std::get<1>(key) << " " << dtypeName(c.compute) << ": decode "
       << kernelName(c.decode) << " (" << static_cast<int>(c.decode_gflops) << " GFLOPS), 16 rows "
       << kernelName(c.small) << " (" << static_cast<int>(c.small_gflops) << " GFLOPS), prefill "
       << kernelName(c.prefill) << " (" << static_cast<int>(c.prefill_gflops) << " GFLOPS)";
    if (c.packed_gflops[0] > 0.0)
      os << "; packed " << static_cast<int>(c.packed_gflops[0]) << " / " << static_cast<int>(c.packed_gflops[1])
         << " / " << static_cast<int>(c.packed_gflops[2]) << " GFLOPS" << (c.packed ? " (chosen)" : " (not chosen)");
    os << "\n";
  }
  return os.str();
}

}  // namespace nn
}  // namespace dh_vlm
