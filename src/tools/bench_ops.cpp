// bench_ops: per-call time of the fused inference ops (fused_ops.h) against the
// differentiable references they replace (ops.h), at the row counts of a decoded token, a
// second pass and a recompute, on the 0.5B shape's sizes by default. Prints one JSON line
// per row count. With --stream-mb, first the memory read rate the weight-streaming kernels
// are measured against: a plain read of a buffer of that size (far beyond the L3) on the
// compute threads, each summing its contiguous share with 256-bit loads, best of 5 passes.
// With --gemm, one JSON line per 0.5B matrix shape, weight dtype and row count instead of
// the ops: GB/s of weights and GFLOPS of the packed-panel GEMM, of oneDNN on the row-major
// weight (bf16 converted per call, as the engine does), and of the AVX2 few-row kernel.
//
//   rosrun dh_vlm bench_ops [--rows 1,11,139] [--keys 139] [--threads 2] [--stream-mb 1024] [--gemm]
#include <algorithm>
#include <chrono>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <ATen/Parallel.h>
#include <immintrin.h>

#include "cli.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/few_row_kernels.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/linear.h"
#include "dh_vlm/nn/ops.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/runtime.h"

namespace
{
// Best over 5 batches of the mean time of one call, in microseconds.
template <class F>
double microseconds(const F& f, int calls)
{
  f();
  double best = 1e30;
  for (int batch = 0; batch < 5; ++batch)
  {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < calls; ++i)
      f();
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / calls);
  }
  return best * 1e6;
}

// Sum of the 64-bit words [p, p + n) with four independent 256-bit accumulators (n a
// multiple of 16): the loads, not the additions, set the pace.
__attribute__((target("avx2"))) uint64_t readAvx2(const uint64_t* p, int64_t n)
{
  __m256i a0 = _mm256_setzero_si256(), a1 = a0, a2 = a0, a3 = a0;
  for (int64_t i = 0; i < n; i += 16)
  {
    a0 = _mm256_add_epi64(a0, _mm256_load_si256(reinterpret_cast<const __m256i*>(p + i)));
    a1 = _mm256_add_epi64(a1, _mm256_load_si256(reinterpret_cast<const __m256i*>(p + i + 4)));
    a2 = _mm256_add_epi64(a2, _mm256_load_si256(reinterpret_cast<const __m256i*>(p + i + 8)));
    a3 = _mm256_add_epi64(a3, _mm256_load_si256(reinterpret_cast<const __m256i*>(p + i + 12)));
  }
  alignas(32) uint64_t lanes[4];
  _mm256_store_si256(reinterpret_cast<__m256i*>(lanes),
                     _mm256_add_epi64(_mm256_add_epi64(a0, a1), _mm256_add_epi64(a2, a3)));
  return lanes[0] + lanes[1] + lanes[2] + lanes[3];
}

// GB/s of reading `mb` MiB once, split into one contiguous range per compute thread.
double streamGbps(int64_t mb)
{
  const int64_t words = (mb << 20) / 8 / 64 * 64;
  const torch::Tensor buf = torch::ones({words}, torch::kInt64);  // written once: pages present
  const auto* p = reinterpret_cast<const uint64_t*>(buf.data_ptr<int64_t>());
  const int threads = at::get_num_threads();
  const int64_t chunk = words / threads / 64 * 64;
  uint64_t sink = 0;
  double best = 1e30;
  for (int pass = 0; pass < 6; ++pass)
  {
    std::vector<uint64_t> part(static_cast<size_t>(threads), 0);
    const auto t0 = std::chrono::steady_clock::now();
    at::parallel_for(0, threads, 1,
                     [&](int64_t i0, int64_t i1)
                     {
                       for (int64_t i = i0; i < i1; ++i)
                         part[static_cast<size_t>(i)] =
                             readAvx2(p + i * chunk, i + 1 == threads ? words - i * chunk : chunk);
                     });
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (pass > 0)  // the first pass warms the TLB
      best = std::min(best, s);
    for (uint64_t v : part)
      sink += v;
  }
  if (sink != static_cast<uint64_t>(6 * words))  // every word is 1: the sum proves the reads happened
    throw std::runtime_error("stream read summed " + std::to_string(sink));
  return static_cast<double>(words * 8) / best / 1e9;
}

// One line per (shape, weight dtype, rows): each available kernel's rate on fresh random
// weights (the 0.5B layer matrices and its vocabulary head).
void benchGemm(const std::vector<int64_t>& rows)
{
  namespace nn = dh_vlm::nn;
  const std::vector<std::pair<int64_t, int64_t>> shapes = {
      {1152, 896}, {896, 896}, {9728, 896}, {896, 4864}, {151936, 896}};
  for (const auto& [n, k] : shapes)
    for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
    {
      const torch::Tensor w = (torch::randn({n, k}) * 0.02).to(type);
      const bool head = n > 100000;
      const nn::PackedMatrix p =
          !head && nn::packedAvailable(type, torch::kFloat32) ? nn::packWeight(w, torch::kFloat32) : nn::PackedMatrix();
      for (int64_t m : rows)
      {
        const torch::Tensor x = torch::randn({m, k});
        const double bytes = static_cast<double>(w.numel() * w.element_size());
        const double flop = 2.0 * static_cast<double>(m * n * k);
        const int calls = std::max(2, static_cast<int>(std::min(50.0, 0.05 / (flop / 20e9 + bytes / 10e9))));
        nlohmann::json j;
        j["n"] = n;
        j["k"] = k;
        j["weights"] = nn::dtypeName(type);
        j["rows"] = m;
        auto report = [&](const char* name, double us)
        {
          j[std::string(name) + "_us"] = us;
          j[std::string(name) + "_gbps"] = bytes / us / 1e3;
          j[std::string(name) + "_gflops"] = flop / us / 1e3;
        };
        if (p.defined())
          report("packed", microseconds([&] { nn::packedLinear(x, p, torch::Tensor()); }, calls));
        if (!head || m > nn::kAvx2FewRows)
        {
          nn::KernelChoice c;
          c.one_row = c.few_rows = c.many_rows = head ? nn::Kernel::Linear : nn::Kernel::Onednn;
          report(head ? "linear" : "onednn", microseconds([&] { nn::applyLinear(x, w, torch::Tensor(), c); }, calls));
        }
        if (nn::cpuHasAvx2Fma() && m <= nn::kAvx2FewRows)
          report("few_row_avx2", microseconds([&] { nn::fewRowGemmF32Avx2(x, w, torch::Tensor()); }, calls));
        std::cout << j.dump() << std::endl;
      }
    }
}

}  // namespace

int main(int argc, char** argv)
{
  namespace nn = dh_vlm::nn;
  CLI::App app(
      "Times the fused inference ops against the references they replace (0.5B shape): one JSON line per "
      "row count.",
      "bench_ops");
  dh_vlm::tools::configureApp(app);
  std::vector<long long> rows_arg = {1, 11, 139};
  int64_t keys = 139;
  long long threads = 2;
  app.add_option("--rows", rows_arg, "query row counts, comma-separated")
      ->delimiter(',')
      ->check(dh_vlm::tools::integerIn(1, 4096));
  app.add_option("--keys", keys, "keys attended to (at least the row count)")->check(dh_vlm::tools::integerIn(1));
  app.add_option("--threads", threads, "compute threads")->check(dh_vlm::tools::integerIn(1, 256));
  long long stream_mb = 0;
  bool gemm = false;
  app.add_flag("--gemm", gemm, "time the GEMM kernels on the 0.5B matrix shapes instead of the fused ops");
  app.add_option("--stream-mb", stream_mb, "first measure the read rate over a buffer of this many MiB (AVX2)")
      ->check(dh_vlm::tools::integerIn(0, 1 << 20));
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    const std::vector<int64_t> rows(rows_arg.begin(), rows_arg.end());
    torch::NoGradGuard no_grad;
    if (stream_mb > 0)
    {
      if (!nn::cpuHasAvx2Fma())
        throw std::runtime_error("the stream read uses AVX2, which this CPU lacks");
      nlohmann::json j;
      j["stream_mb"] = stream_mb;
      j["threads"] = at::get_num_threads();
      j["stream_gbps"] = streamGbps(stream_mb);
      std::cout << j.dump() << std::endl;
    }
    if (gemm)
    {
      benchGemm(rows);
      return 0;
    }
    const int64_t hidden = 896, heads = 14, kv_heads = 2, d = 64, inter = 4864;  // Qwen2.5-0.5B
    for (int64_t t : rows)
    {
      const int calls = t > 32 ? 200 : 2000;
      const torch::Tensor x = torch::randn({1, t, hidden}), w = torch::randn({hidden});
      const auto [cos, sin] = nn::ropeTables(torch::arange(t).view({1, t}), d, 1e6);
      const torch::Tensor qkv = torch::randn({1, t, (heads + 2 * kv_heads) * d});
      const torch::Tensor q = torch::randn({1, heads, t, d});
      const torch::Tensor k = torch::randn({1, kv_heads, std::max(keys, t), d});
      const torch::Tensor v = torch::randn({1, kv_heads, std::max(keys, t), d});
      const torch::Tensor allowed = torch::ones({1, t, std::max(keys, t)}, torch::kBool);
      nlohmann::json j;
      j["rows"] = t;
      j["keys"] = std::max(keys, t);
      j["rmsnorm_ref_us"] = microseconds([&] { nn::rmsNorm(x, w, 1e-6); }, calls);
      j["rmsnorm_fused_us"] = microseconds([&] { nn::rmsNormFused(x, w, 1e-6); }, calls);
      j["rope_qk_ref_us"] = microseconds(
          [&]
          {
            nn::applyRope(qkv.narrow(2, 0, heads * d).view({1, t, heads, d}).transpose(1, 2), cos, sin);
            nn::applyRope(qkv.narrow(2, heads * d, kv_heads * d).view({1, t, kv_heads, d}).transpose(1, 2), cos, sin);
          },
          calls);
      j["rope_qk_fused_us"] = microseconds(
          [&]
          {
            torch::Tensor qv = qkv.narrow(2, 0, heads * d).view({1, t, heads, d});
            torch::Tensor kv = qkv.narrow(2, heads * d, kv_heads * d).view({1, t, kv_heads, d});
            nn::ropeInPlace(qv, cos, sin);
            nn::ropeInPlace(kv, cos, sin);
          },
          calls);
      j["attention_ref_us"] = microseconds(
          [&] {
            nn::groupedAttention(q, k, v, allowed).transpose(1, 2).reshape({1, t, heads * d});
          },
          calls / 4);
      j["attention_fused_us"] = microseconds([&] { nn::attentionFused(q.transpose(1, 2), k, v, allowed); }, calls / 4);
      const torch::Tensor gu = torch::randn({1, t, 2 * inter});
      j["swiglu_us"] = microseconds([&] { nn::swiglu(gu.narrow(2, 0, inter), gu.narrow(2, inter, inter)); }, calls);
      std::cout << j.dump() << std::endl;
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_ops: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
