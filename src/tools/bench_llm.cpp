// bench_llm: speed of the Qwen2 engine on random weights of real shapes (seeded, generated
// in the storage dtype), so that no download is needed. Prints one JSON line: prefill and
// decode tokens/s, the second pass with prefix reuse (1 injected embedding + 10 planning
// tokens after a 128-token prefix) against a full recompute, effective GFLOPS beside the
// fastest GEMM rate timed at load, and peak RSS.
//
//   rosrun dh_vlm bench_llm --arch tiny|qwen2.5-0.5b|qwen2.5-7b|CONFIG.yaml --random-weights
//                           --dtype f32|bf16 --prompt-tokens N --gen-tokens M --json   (--help: all flags)
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/nn/runtime.h"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace
{
double seconds(Clock::time_point t0)
{
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double peakRssMb()
{
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

std::vector<int64_t> randomTokens(int64_t n, int64_t vocab, uint64_t seed)
{
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  const torch::Tensor t = torch::randint(vocab, {n}, gen, torch::kInt64);
  return std::vector<int64_t>(t.data_ptr<int64_t>(), t.data_ptr<int64_t>() + n);
}

// Useful FLOPs of a causal forward of n new tokens after `past` cached ones, with logits
// for `logit_rows` rows.
double forwardFlops(const dh_vlm::nn::ModelConfig& c, int64_t n, int64_t past, int64_t logit_rows)
{
  const double h = static_cast<double>(c.hidden_size);
  const double kv = static_cast<double>(c.num_key_value_heads * c.headDim());
  const double per_token = 2.0 * (h * h * 2 + 2 * h * kv + 3 * h * static_cast<double>(c.intermediate_size));
  double attn_pairs = 0.0;  // (query, visible key) pairs
  for (int64_t i = 0; i < n; ++i)
    attn_pairs += static_cast<double>(past + i + 1);
  const double attn = 4.0 * h * attn_pairs;  // QK^T and PV over all heads
  return static_cast<double>(c.num_hidden_layers) * (per_token * static_cast<double>(n) + attn) +
         2.0 * h * static_cast<double>(c.vocab_size) * static_cast<double>(logit_rows);
}

// Resident set now (MB), from /proc/self/statm.
double rssMb()
{
  long pages_total = 0, pages_resident = 0;
  if (FILE* f = std::fopen("/proc/self/statm", "r"))
  {
    if (std::fscanf(f, "%ld %ld", &pages_total, &pages_resident) != 2)
      pages_resident = 0;
    std::fclose(f);
  }
  return static_cast<double>(pages_resident) * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

}  // namespace

int main(int argc, char** argv)
{
  namespace nn = dh_vlm::nn;
  CLI::App app("Speed of the Qwen2 engine on random weights of real shapes, or on a checkpoint: one JSON line.",
               "bench_llm");
  dh_vlm::tools::configureApp(app);
  std::string arch, model_dir, dtype = "f32", storage;
  bool random_weights = false, json = false, kernels = false, tune = false, no_packed = false, team = false,
       no_team = false;
  long long prompt_tokens = 128, gen_tokens = 32, threads = 2, repeat = 0;
  unsigned long long seed = 1;
  app.add_option("--arch", arch, "tiny | qwen2.5-0.5b | qwen2.5-7b | CONFIG.yaml (with --random-weights)");
  app.add_option("--model", model_dir, "Hugging Face folder or config YAML naming weights (instead of --arch)");
  app.add_flag("--random-weights", random_weights, "seeded random weights of --arch, generated in the storage dtype");
  app.add_option("--dtype", dtype, "compute precision")->check(CLI::IsMember({"f32", "bf16"}));
  app.add_option("--storage", storage, "weight storage (default: the compute dtype)")
      ->check(CLI::IsMember({"f32", "f16", "bf16"}));
  app.add_option("--prompt-tokens", prompt_tokens, "prefill length (>= 1)")->check(dh_vlm::tools::integerIn(1));
  app.add_option("--gen-tokens", gen_tokens, "decoded tokens (>= 0)")->check(dh_vlm::tools::integerIn(0));
  app.add_option("--threads", threads, "compute threads (>= 1)")->check(dh_vlm::tools::integerIn(1, 256));
  app.add_option("--seed", seed, "seed of the weights and inputs");
  app.add_option("--repeat", repeat,
                 "timed repetitions of prefill and second pass, best kept (default 3; 1 above 2B "
                 "parameters)")
      ->check(dh_vlm::tools::integerIn(1));
  app.add_flag("--tune", tune, "time the kernel candidates per shape at load instead of the fixed rule");
  app.add_flag("--no-packed", no_packed, "row-major kernels only (no packed-panel GEMM), for comparison");
  app.add_flag("--team", team, "few-row passes in one thread team wherever possible");
  app.add_flag("--no-team", no_team, "few-row passes op by op");
  app.add_flag("--json", json, "one JSON line (default: indented)");
  app.add_flag("--kernels", kernels, "print the kernel chosen per shape to stderr");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    if (arch.empty() && model_dir.empty())
      throw dh_vlm::Error("", "--arch", "required (or --model DIR)");
    if (!model_dir.empty() == random_weights)
      throw dh_vlm::Error("", "--random-weights", "give exactly one of --random-weights and --model DIR");
    if (team && no_team)
      throw dh_vlm::Error("", "--team", "give at most one of --team and --no-team");
    nn::ComputeOptions options;
    options.compute = nn::parseDtype(dtype, "--dtype");
    options.storage = storage.empty() ? options.compute : nn::parseDtype(storage, "--storage");
    options.tune = tune;
    if (no_packed)
      options.packing = nn::Packing::Never;
    if (no_team)
      options.team_forward = nn::TeamForward::Never;
    if (team)
      options.team_forward = nn::TeamForward::Always;

    const auto t_load = Clock::now();
    std::shared_ptr<const nn::Qwen2Plan> model;
    {
      nn::LoadHeapScope load_heap;
      if (!model_dir.empty())
      {
        model = nn::Qwen2Plan::fromPretrained(model_dir, options);
      }
      else
      {
        nn::Qwen2Weights weights(
            nn::loadModelConfig(fs::is_regular_file(arch) ? arch : dh_vlm::findModelConfig(arch + ".yaml", "--arch")),
            options.storage);
        weights.initRandom(seed);
        model = std::make_shared<const nn::Qwen2Plan>(std::move(weights), options);
      }
    }
    torch::NoGradGuard no_grad;
    const double load_s = seconds(t_load);
    const double loaded_rss_mb = rssMb(), loaded_peak_mb = peakRssMb();
    const nn::ModelConfig& c = model->config();
    const auto prompt = randomTokens(prompt_tokens, c.vocab_size, seed + 1);
    nn::ForwardOptions last;
    last.logits = nn::LogitsMode::Last;

    // Prefill (best of 3 for small models; the first run also warms oneDNN primitives).
    const int reps = repeat > 0 ? static_cast<int>(repeat) : c.parameterCount() > 2000000000 ? 1 : 3;
    double prefill_s = 1e30;
    nn::RunState state = model->newState();
    for (int r = 0; r < reps; ++r)
    {
      state.reset();
      const auto t0 = Clock::now();
      model->forward({nn::Segment::fromTokens(prompt)}, state, last);
      prefill_s = std::min(prefill_s, seconds(t0));
    }
    // Decode: greedy continuation of the prompt, one token per forward.
    double decode_s = 0.0;
    {
      nn::ForwardOutput out = model->forward({nn::Segment::fromTokens({prompt.back()})}, state, last);
      const auto t0 = Clock::now();
      for (int64_t i = 0; i < gen_tokens; ++i)
        out = model->forward({nn::Segment::fromTokens({out.logits[0][0].argmax().item<int64_t>()})}, state, last);
      decode_s = seconds(t0);
    }
    // Second pass (IDLE): 128-token prefix cached by pass 1, then 1 injected embedding +
    // 10 planning tokens; against recomputing all 139 tokens.
    const int64_t prefix_n = 128, plan_n = 10;
    const auto prefix = randomTokens(prefix_n, c.vocab_size, seed + 2);
    const auto plan = randomTokens(plan_n, c.vocab_size, seed + 3);
    auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 4);
    const torch::Tensor latent = torch::randn({1, c.hidden_size}, gen) * 0.02;
    // The second pass feeds the planner with hidden states: no vocabulary projection.
    nn::ForwardOptions states;
    states.logits = nn::LogitsMode::None;
    nn::RunState pass1 = model->newState(), recompute = model->newState();
    model->forward({nn::Segment::fromTokens(prefix)}, pass1, states);
    double pass2_s = 1e30, recompute_s = 1e30;
    for (int r = 0; r < reps; ++r)
    {
      pass1.cache.truncate(prefix_n);
      auto t0 = Clock::now();
      model->forward({nn::Segment::fromEmbeddings(latent), nn::Segment::fromTokens(plan)}, pass1, states);
      pass2_s = std::min(pass2_s, seconds(t0));
      recompute.reset();
      t0 = Clock::now();
      model->forward(
          {nn::Segment::fromTokens(prefix), nn::Segment::fromEmbeddings(latent), nn::Segment::fromTokens(plan)},
          recompute, states);
      recompute_s = std::min(recompute_s, seconds(t0));
    }

    nlohmann::json j;
    j["arch"] = c.name;
    j["params"] = c.parameterCount();
    j["dtype"] = nn::dtypeName(model->compute());
    j["storage"] = nn::dtypeName(model->storage());
    j["cpu_bf16"] = nn::cpuHasBf16();
    j["threads"] = threads;
    j["tune"] = tune;
    j["prompt_tokens"] = prompt_tokens;
    j["gen_tokens"] = gen_tokens;
    j["load_s"] = load_s;
    j["prefill_tps"] = static_cast<double>(prompt_tokens) / prefill_s;
    j["decode_tps"] = gen_tokens > 0 ? static_cast<double>(gen_tokens) / decode_s : 0.0;
    j["pass2_ms"] = pass2_s * 1e3;
    j["recompute_ms"] = recompute_s * 1e3;
    j["pass2_ratio"] = pass2_s / recompute_s;
    j["team_forward"] = model->runsInTeam(1, 1 + plan_n);
    j["gflops"] = forwardFlops(c, prompt_tokens, 0, 1) / prefill_s / 1e9;
    j["decode_gflops"] =
        gen_tokens > 0 ? forwardFlops(c, 1, prompt_tokens + gen_tokens / 2, 1) * gen_tokens / decode_s / 1e9 : 0.0;
    j["gemm_peak_gflops"] = model->gemmPeakGflops();
    j["peak_rss_mb"] = peakRssMb();
    j["loaded_rss_mb"] = loaded_rss_mb;
    j["load_peak_rss_mb"] = loaded_peak_mb;
    if (json)
    {
      std::cout << j.dump() << std::endl;
    }
    else
    {
      std::cout << j.dump(2) << std::endl;
    }
    if (kernels)
      std::cerr << model->kernelReport();
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_llm: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
