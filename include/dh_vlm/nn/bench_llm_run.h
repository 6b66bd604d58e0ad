// The bench_llm tool as a function (the tool parses its flags into BenchLlmOptions and prints
// the JSON): speed of the Qwen2 engine on seeded random weights of a named shape (generated in
// the storage dtype) or on a checkpoint. Prefill and decode tokens/s, the second pass with
// prefix reuse (1 injected embedding + 10 planning tokens after a 128-token prefix) against a
// full recompute, effective GFLOPS beside the fastest GEMM rate timed at load, and RSS.
// Errors name "architecture", "weights", "team forward", "compute dtype", "storage dtype".
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace dh_vlm
{
namespace nn
{
struct BenchLlmOptions
{
  // Exactly one: a shape (tiny | qwen2.5-0.5b | qwen2.5-7b | CONFIG.yaml) with random_weights,
  // or a Hugging Face folder / config YAML naming weights.
  std::string arch;
  std::string model_dir;
  bool random_weights = false;
  std::string dtype = "f32";  // compute: f32 | bf16 | int8 (int8 storage, f32 compute)
  std::string storage;        // f32 | f16 | bf16 | int8; "" the compute dtype
  int64_t prompt_tokens = 128;
  int64_t gen_tokens = 32;
  int threads = 2;  // reported only: the caller sets the compute threads (configureToolProcess)
  uint64_t seed = 1;
  int repeat = 0;  // timed repetitions, best kept; 0: 3 (1 above 2B parameters)
  bool tune = false;
  bool no_packed = false;
  bool team = false, no_team = false;  // at most one
};

struct BenchLlmResult
{
  // arch, params, dtype, storage, cpu_bf16, threads, tune, prompt_tokens, gen_tokens, load_s,
  // prefill_tps, decode_tps, pass2_ms, recompute_ms, pass2_ratio, team_forward, gflops,
  // decode_gflops, gemm_peak_gflops, peak_rss_mb, loaded_rss_mb, load_peak_rss_mb.
  nlohmann::json json;
  int repetitions = 0;        // timed repetitions run
  std::string kernel_report;  // the kernel chosen per shape (Qwen2Plan::kernelReport)
};

BenchLlmResult runBenchLlm(const BenchLlmOptions& options);

}  // namespace nn
}  // namespace dh_vlm
