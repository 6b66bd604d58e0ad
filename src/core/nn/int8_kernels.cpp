// int8 weight quantization and the int8 GEMM kernels with their references (see int8_kernels.h).
#include "dh_vlm/nn/int8_kernels.h"

#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/few_row_kernels.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
// Rows quantized per task, and the converted fp32 block each task holds (a bf16 embedding of
// 136M weights is never converted to fp32 as a whole).
constexpr int64_t kQuantizeBlockRows = 256;
// fp32 panel per thread of the many-row kernel: about 256 KB, so that it stays in L2 while
// every input row passes over it.
constexpr int64_t kPanelFloats = int64_t{64} << 10;

// One row: scale = max |w| / 127, q = round(w / scale) clamped; false on a non-finite weight.
bool quantizeRow(const float* w, int64_t k, int8_t* q, float* scale)
{
  float max_abs = 0.0f;
  for (int64_t j = 0; j < k; ++j)
  {
    if (!std::isfinite(w[j]))
      return false;
    max_abs = std::max(max_abs, std::fabs(w[j]));
  }
  const float s = max_abs / 127.0f;
  *scale = s;
  if (s == 0.0f)
  {
    std::fill(q, q + k, int8_t{0});
    return true;
  }
  for (int64_t j = 0; j < k; ++j)
    q[j] = static_cast<int8_t>(std::clamp(std::round(w[j] / s), -127.0f, 127.0f));
  return true;
}

void checkOperands(const char* kernel, const torch::Tensor& x, const Int8Matrix& w)
{
  if (!w.defined() || w.q.scalar_type() != torch::kInt8 || w.q.dim() != 2 || !w.q.is_contiguous() ||
      !w.scale.defined() || w.scale.scalar_type() != torch::kFloat32 || w.scale.numel() != w.q.size(0) ||
      !w.scale.is_contiguous() || x.dim() != 2 || x.size(1) != w.q.size(1))
    throw c10::Error({kernel, __FILE__, __LINE__},
                     std::string(kernel) + " needs a contiguous int8 q [n, k], fp32 scales [n] and x [m, k]");
}

torch::Tensor addBias(torch::Tensor y, const torch::Tensor& b)
{
  if (b.defined())
    y += b.to(torch::kFloat32);
  return y;
}

// Weight rows per parallel task: about 16K weights (16 KB of int8), so that two threads share
// the rows evenly and a task is long against the scheduling cost.
int64_t rowGrain(int64_t k)
{
  return std::max<int64_t>(1, (int64_t{16} << 10) / std::max<int64_t>(k, 1));
}

__attribute__((target("avx2,fma"), always_inline)) inline float hsum(__m256 v)
{
  const __m128 h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  const __m128 q = _mm_add_ps(h, _mm_movehl_ps(h, h));
  return _mm_cvtss_f32(_mm_add_ss(q, _mm_shuffle_ps(q, q, 1)));
}

__attribute__((target("avx2"), always_inline)) inline int32_t hsumEpi32(__m256i v)
{
  const __m128i h = _mm_add_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
  const __m128i q = _mm_add_epi32(h, _mm_shuffle_epi32(h, _MM_SHUFFLE(1, 0, 3, 2)));
  return _mm_cvtsi128_si32(_mm_add_epi32(q, _mm_shuffle_epi32(q, _MM_SHUFFLE(2, 3, 0, 1))));
}

// y[r, n] = scale[n] dot(q[n, :], x[r, :]) for R input rows and weight rows [n0, n1): 16 weights
// per step widened to two fp32 vectors, each dotted with the R rows while in registers. Up to
// 4 rows keep two accumulators each (the FMA latency chain would bound one row otherwise).
template <int R>
__attribute__((target("avx2,fma"))) void widenRows(const int8_t* q, const float* scale, const float* x, float* y,
                                                   int64_t k, int64_t y_stride, int64_t n0, int64_t n1)
{
  constexpr int A = R <= 4 ? 2 : 1;
  const int64_t k16 = k / 16 * 16;
  for (int64_t n = n0; n < n1; ++n)
  {
    const int8_t* wr = q + n * k;
    __m256 acc[R][A];
    for (int r = 0; r < R; ++r)
      for (int a = 0; a < A; ++a)
        acc[r][a] = _mm256_setzero_ps();
    for (int64_t i = 0; i < k16; i += 16)
    {
      const __m128i w16 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(wr + i));
      const __m256 lo = _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(w16));
      const __m256 hi = _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_srli_si128(w16, 8)));
      for (int r = 0; r < R; ++r)
      {
        const float* xr = x + r * k + i;
        acc[r][0] = _mm256_fmadd_ps(lo, _mm256_loadu_ps(xr), acc[r][0]);
        acc[r][A - 1] = _mm256_fmadd_ps(hi, _mm256_loadu_ps(xr + 8), acc[r][A - 1]);
      }
    }
    for (int r = 0; r < R; ++r)
    {
      float s = hsum(A == 2 ? _mm256_add_ps(acc[r][0], acc[r][A - 1]) : acc[r][0]);
      for (int64_t i = k16; i < k; ++i)
        s += static_cast<float>(wr[i]) * x[r * k + i];
      y[r * y_stride + n] = s * scale[n];
    }
  }
}

// Integer counterpart: 32 weights per step; |q| times q's sign moved onto x (vpsignb) gives the
// unsigned x signed operands vpmaddubsw needs, pairs summed to int16 (at most 2 * 127^2 =
// 32258: no saturation), then to int32 with vpmaddwd.
template <int R>
__attribute__((target("avx2"))) void dotRows(const int8_t* q, const float* scale, const int8_t* xq, const float* sx,
                                             float* y, int64_t k, int64_t y_stride, int64_t n0, int64_t n1)
{
  const int64_t k32 = k / 32 * 32;
  const __m256i ones = _mm256_set1_epi16(1);
  for (int64_t n = n0; n < n1; ++n)
  {
    const int8_t* wr = q + n * k;
    __m256i acc[R];
    for (int r = 0; r < R; ++r)
      acc[r] = _mm256_setzero_si256();
    for (int64_t i = 0; i < k32; i += 32)
    {
      const __m256i w = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(wr + i));
      const __m256i aw = _mm256_sign_epi8(w, w);
      for (int r = 0; r < R; ++r)
      {
        const __m256i xv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(xq + r * k + i));
        const __m256i p = _mm256_madd_epi16(_mm256_maddubs_epi16(aw, _mm256_sign_epi8(xv, w)), ones);
        acc[r] = _mm256_add_epi32(acc[r], p);
      }
    }
    for (int r = 0; r < R; ++r)
    {
      int32_t s = hsumEpi32(acc[r]);
      for (int64_t i = k32; i < k; ++i)
        s += static_cast<int32_t>(wr[i]) * static_cast<int32_t>(xq[r * k + i]);
      y[r * y_stride + n] = static_cast<float>(s) * sx[r] * scale[n];
    }
  }
}

// Runs fn<R>(row offset) over the input rows in groups of up to 8.
template <template <int> class F, typename... Args>
void forRowGroups(int64_t m, Args&&... args)
{
  for (int64_t r0 = 0; r0 < m; r0 += 8)
  {
    switch (std::min<int64_t>(8, m - r0))
    {
      case 1:
        F<1>::run(r0, args...);
        break;
      case 2:
        F<2>::run(r0, args...);
        break;
      case 3:
        F<3>::run(r0, args...);
        break;
      case 4:
        F<4>::run(r0, args...);
        break;
      case 5:
        F<5>::run(r0, args...);
        break;
      case 6:
        F<6>::run(r0, args...);
        break;
      case 7:
        F<7>::run(r0, args...);
        break;
      default:
        F<8>::run(r0, args...);
        break;
    }
  }
}

template <int R>
struct WidenGroup
{
  static void run(int64_t r0, const Int8Matrix& w, const float* x, float* y)
  {
    const int64_t n = w.rows(), k = w.cols();
    const int8_t* q = w.q.data_ptr<int8_t>();
    const float* scale = w.scale.data_ptr<float>();
    at::parallel_for(0, n, rowGrain(k),
                     [&](int64_t a, int64_t e) { widenRows<R>(q, scale, x + r0 * k, y + r0 * n, k, n, a, e); });
  }
};

template <int R>
struct DotGroup
{
  static void run(int64_t r0, const Int8Matrix& w, const Int8Matrix& xq, float* y)
  {
    const int64_t n = w.rows(), k = w.cols();
    const int8_t* q = w.q.data_ptr<int8_t>();
    const float* scale = w.scale.data_ptr<float>();
    const int8_t* xp = xq.q.data_ptr<int8_t>() + r0 * k;
    const float* sx = xq.scale.data_ptr<float>() + r0;
    at::parallel_for(0, n, rowGrain(k),
                     [&](int64_t a, int64_t e) { dotRows<R>(q, scale, xp, sx, y + r0 * n, k, n, a, e); });
  }
};
}  // namespace

Int8Matrix quantizeRows(const torch::Tensor& weight, const std::string& name)
{
  if (weight.dim() != 2 || !(weight.is_floating_point()))
    throw Error("", name, "int8 quantization needs a 2-D float matrix");
  const torch::Tensor src = weight.detach();
  const int64_t n = src.size(0), k = src.size(1);
  Int8Matrix m;
  m.q = torch::empty({n, k}, torch::kInt8);
  m.scale = torch::empty({n}, torch::kFloat32);
  int8_t* q = m.q.data_ptr<int8_t>();
  float* scale = m.scale.data_ptr<float>();
  std::atomic<int64_t> bad_row{std::numeric_limits<int64_t>::max()};
  at::parallel_for(0, (n + kQuantizeBlockRows - 1) / kQuantizeBlockRows, 1,
                   [&](int64_t b0, int64_t b1)
                   {
                     for (int64_t b = b0; b < b1; ++b)
                     {
                       const int64_t r0 = b * kQuantizeBlockRows, rows = std::min(kQuantizeBlockRows, n - r0);
                       const torch::Tensor block = src.narrow(0, r0, rows).to(torch::kFloat32).contiguous();
                       const float* wp = block.data_ptr<float>();
                       for (int64_t r = 0; r < rows; ++r)
                         if (!quantizeRow(wp + r * k, k, q + (r0 + r) * k, scale + r0 + r))
                         {
                           int64_t seen = bad_row.load();
                           while (r0 + r < seen && !bad_row.compare_exchange_weak(seen, r0 + r))
                           {
                           }
                         }
                     }
                   });
  if (bad_row.load() != std::numeric_limits<int64_t>::max())
    throw Error("", name,
                "non-finite weight in row " + std::to_string(bad_row.load()) + " (cannot be quantized to int8)");
  return m;
}

torch::Tensor dequantizeRows(const Int8Matrix& m)
{
  return m.q.to(torch::kFloat32) * m.scale.unsqueeze(1);
}

torch::Tensor int8GemmReference(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b)
{
  checkOperands(__func__, x, w);
  const torch::Tensor xf = x.to(torch::kFloat32).contiguous();
  const int64_t m = xf.size(0), n = w.rows(), k = w.cols();
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const float* xp = xf.data_ptr<float>();
  const int8_t* q = w.q.data_ptr<int8_t>();
  const float* scale = w.scale.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  for (int64_t i = 0; i < m; ++i)
    for (int64_t r = 0; r < n; ++r)
    {
      double s = 0.0;
      for (int64_t j = 0; j < k; ++j)
        s += static_cast<double>(q[r * k + j]) * static_cast<double>(xp[i * k + j]);
      yp[i * n + r] = static_cast<float>(s * static_cast<double>(scale[r]));
    }
  return addBias(y, b);
}

torch::Tensor int8GemmWidenAvx2(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b)
{
  checkOperands(__func__, x, w);
  if (!cpuHasAvx2Fma())
    throw c10::Error({__func__, __FILE__, __LINE__}, "int8_widen_avx2 needs AVX2 + FMA");
  const torch::Tensor xf = x.to(torch::kFloat32).contiguous();
  torch::Tensor y = torch::empty({xf.size(0), w.rows()}, torch::kFloat32);
  forRowGroups<WidenGroup>(xf.size(0), w, xf.data_ptr<float>(), y.data_ptr<float>());
  return addBias(y, b);
}

Int8Matrix quantizeActivationRows(const torch::Tensor& x)
{
  const torch::Tensor xf = x.to(torch::kFloat32).contiguous();
  const int64_t m = xf.size(0), k = xf.size(1);
  Int8Matrix out;
  out.q = torch::empty({m, k}, torch::kInt8);
  out.scale = torch::empty({m}, torch::kFloat32);
  const float* xp = xf.data_ptr<float>();
  for (int64_t i = 0; i < m; ++i)
    if (!quantizeRow(xp + i * k, k, out.q.data_ptr<int8_t>() + i * k, out.scale.data_ptr<float>() + i))
      throw Error("", "activations", "non-finite value in row " + std::to_string(i));
  return out;
}

torch::Tensor int8GemmDotReference(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b)
{
  checkOperands(__func__, x, w);
  const Int8Matrix xq = quantizeActivationRows(x);
  const int64_t m = xq.rows(), n = w.rows(), k = w.cols();
  torch::Tensor y = torch::empty({m, n}, torch::kFloat32);
  const int8_t* xp = xq.q.data_ptr<int8_t>();
  const float* sx = xq.scale.data_ptr<float>();
  const int8_t* q = w.q.data_ptr<int8_t>();
  const float* scale = w.scale.data_ptr<float>();
  float* yp = y.data_ptr<float>();
  for (int64_t i = 0; i < m; ++i)
    for (int64_t r = 0; r < n; ++r)
    {
      int64_t s = 0;
      for (int64_t j = 0; j < k; ++j)
        s += static_cast<int64_t>(q[r * k + j]) * static_cast<int64_t>(xp[i * k + j]);
      yp[i * n + r] = static_cast<float>(s) * sx[i] * scale[r];
    }
  return addBias(y, b);
}

torch::Tensor int8GemmDotAvx2(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b)
{
  checkOperands(__func__, x, w);
  if (!cpuHasAvx2Fma() || w.cols() >= std::numeric_limits<int32_t>::max() / (127 * 127))
    throw c10::Error({__func__, __FILE__, __LINE__}, "int8_dot_avx2 needs AVX2 and k below 133,000");
  const Int8Matrix xq = quantizeActivationRows(x);
  torch::Tensor y = torch::empty({xq.rows(), w.rows()}, torch::kFloat32);
  forRowGroups<DotGroup>(xq.rows(), w, xq, y.data_ptr<float>());
  return addBias(y, b);
}

torch::Tensor int8GemmPanel(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b)
{
  checkOperands(__func__, x, w);
  const torch::Tensor xf = x.to(torch::kFloat32).contiguous();
  const int64_t n = w.rows(), k = w.cols();
  torch::Tensor y = torch::empty({xf.size(0), n}, torch::kFloat32);
  const int64_t block = std::max<int64_t>(16, kPanelFloats / std::max<int64_t>(k, 1) / 16 * 16);
  const int8_t* q = w.q.data_ptr<int8_t>();
  const float* scale = w.scale.data_ptr<float>();
  at::parallel_for(0, (n + block - 1) / block, 1,
                   [&](int64_t b0, int64_t b1)
                   {
                     torch::Tensor panel = torch::empty({block, k}, torch::kFloat32);
                     float* p = panel.data_ptr<float>();
                     for (int64_t bi = b0; bi < b1; ++bi)
                     {
                       const int64_t r0 = bi * block, rows = std::min(block, n - r0);
                       for (int64_t r = 0; r < rows; ++r)
                       {
                         const int8_t* qr = q + (r0 + r) * k;
                         const float s = scale[r0 + r];
                         float* pr = p + r * k;
                         for (int64_t j = 0; j < k; ++j)
                           pr[j] = static_cast<float>(qr[j]) * s;
                       }
                       // Written straight into y's columns (BLAS takes the row stride n).
                       torch::Tensor out = y.narrow(1, r0, rows);
                       at::mm_out(out, xf, panel.narrow(0, 0, rows).t());
                     }
                   });
  return addBias(y, b);
}

torch::Tensor int8Linear(const torch::Tensor& x, const Int8Matrix& w, const torch::Tensor& b,
                         const KernelChoice& choice)
{
  const int64_t k = w.cols(), n = w.rows();
  const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
  const torch::Tensor x2 = x.reshape({-1, k});
  const int64_t rows = x2.size(0);
  Kernel kernel = rows == 1 ? choice.one_row : rows <= kFewRows ? choice.few_rows : choice.many_rows;
  if ((kernel == Kernel::Int8WidenAvx2 || kernel == Kernel::Int8DotAvx2) && rows > kInt8FewRows)
    kernel = Kernel::Int8Panel;
  torch::Tensor y;
  switch (kernel)
  {
    case Kernel::Int8WidenAvx2:
      y = int8GemmWidenAvx2(x2, w, b);
      break;
    case Kernel::Int8DotAvx2:
      y = int8GemmDotAvx2(x2, w, b);
      break;
    case Kernel::Int8Panel:
      y = int8GemmPanel(x2, w, b);
      break;
    default:
      throw c10::Error({__func__, __FILE__, __LINE__},
                       std::string("int8 weights run int8 kernels, not ") + kernelName(kernel));
  }
  auto shape = lead;
  shape.push_back(n);
  return y.view(shape);
}

}  // namespace nn
}  // namespace dh_vlm
