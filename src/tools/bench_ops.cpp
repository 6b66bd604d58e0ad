// bench_ops: per-call time of the fused inference ops (fused_ops.h) against the
// differentiable references they replace (ops.h), at the row counts of a decoded token, a
// second pass and a recompute, on the 0.5B shape's sizes by default. Prints one JSON line
// per row count.
//
//   rosrun dh_vlm bench_ops [--rows 1,11,139] [--keys 139] [--threads 2]
#include <algorithm>
#include <chrono>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/ops.h"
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
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    const std::vector<int64_t> rows(rows_arg.begin(), rows_arg.end());
    torch::NoGradGuard no_grad;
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
