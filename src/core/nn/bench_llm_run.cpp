// The bench_llm tool's run (bench_llm_run.h).
#include "dh_vlm/nn/bench_llm_run.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/nn/runtime.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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
double forwardFlops(const ModelConfig& c, int64_t n, int64_t past, int64_t logit_rows)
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

ComputeOptions computeOptions(const BenchLlmOptions& o)
{
  ComputeOptions options;
  options.compute = parseDtype(o.dtype, "compute dtype");
  options.storage = o.storage.empty() ? options.compute : parseDtype(o.storage, "storage dtype");
  if (options.compute == torch::kInt8)
  {
    // "int8" as the compute dtype names the int8 weight mode: int8 storage, fp32 compute.
    if (options.storage != torch::kInt8)
      throw Error("", "storage dtype", "int8 weights are stored in int8, got " + dtypeName(options.storage));
    options.compute = torch::kFloat32;
  }
  options.tune = o.tune;
  if (o.no_packed)
    options.packing = Packing::Never;
  if (o.no_team)
    options.team_forward = TeamForward::Never;
  if (o.team)
    options.team_forward = TeamForward::Always;
  return options;
}

// The checkpoint, or seeded random weights of the named shape in the storage dtype.
std::shared_ptr<const Qwen2Plan> loadModel(const BenchLlmOptions& o, const ComputeOptions& options)
{
  LoadHeapScope load_heap;
  if (!o.model_dir.empty())
    return Qwen2Plan::fromPretrained(o.model_dir, options);
  Qwen2Weights weights(
      loadModelConfig(fs::is_regular_file(o.arch) ? o.arch : findModelConfig(o.arch + ".yaml", "architecture")),
      options.storage);
  weights.initRandom(o.seed);
  return std::make_shared<const Qwen2Plan>(std::move(weights), options);
}

struct Timings
{
  double prefill_s = 1e30, decode_s = 0.0, pass2_s = 1e30, recompute_s = 1e30;
};

// Prefill (best of reps; the first run also warms oneDNN primitives), then decode: greedy
// continuation of the prompt, one token per forward.
void timePrefillAndDecode(const Qwen2Plan& model, const BenchLlmOptions& o, int reps, Timings& t)
{
  const ModelConfig& c = model.config();
  const auto prompt = randomTokens(o.prompt_tokens, c.vocab_size, o.seed + 1);
  ForwardOptions last;
  last.logits = LogitsMode::Last;
  RunState state = model.newState();
  for (int r = 0; r < reps; ++r)
  {
    state.reset();
    const auto t0 = Clock::now();
    model.forward({Segment::fromTokens(prompt)}, state, last);
    t.prefill_s = std::min(t.prefill_s, seconds(t0));
  }
  ForwardOutput out = model.forward({Segment::fromTokens({prompt.back()})}, state, last);
  const auto t0 = Clock::now();
  for (int64_t i = 0; i < o.gen_tokens; ++i)
    out = model.forward({Segment::fromTokens({out.logits[0][0].argmax().item<int64_t>()})}, state, last);
  t.decode_s = seconds(t0);
}

// Second pass (IDLE): 128-token prefix cached by pass 1, then 1 injected embedding + 10
// planning tokens; against recomputing all 139 tokens.
constexpr int64_t kPrefixTokens = 128, kPlanTokens = 10;
void timeSecondPass(const Qwen2Plan& model, const BenchLlmOptions& o, int reps, Timings& t)
{
  const ModelConfig& c = model.config();
  const auto prefix = randomTokens(kPrefixTokens, c.vocab_size, o.seed + 2);
  const auto plan = randomTokens(kPlanTokens, c.vocab_size, o.seed + 3);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed + 4);
  const torch::Tensor latent = torch::randn({1, c.hidden_size}, gen) * 0.02;
  // The second pass feeds the planner with hidden states: no vocabulary projection.
  ForwardOptions states;
  states.logits = LogitsMode::None;
  RunState pass1 = model.newState(), recompute = model.newState();
  model.forward({Segment::fromTokens(prefix)}, pass1, states);
  for (int r = 0; r < reps; ++r)
  {
    pass1.cache.truncate(kPrefixTokens);
    auto t0 = Clock::now();
    model.forward({Segment::fromEmbeddings(latent), Segment::fromTokens(plan)}, pass1, states);
    t.pass2_s = std::min(t.pass2_s, seconds(t0));
    recompute.reset();
    t0 = Clock::now();
    model.forward({Segment::fromTokens(prefix), Segment::fromEmbeddings(latent), Segment::fromTokens(plan)}, recompute,
                  states);
    t.recompute_s = std::min(t.recompute_s, seconds(t0));
  }
}
}  // namespace

BenchLlmResult runBenchLlm(const BenchLlmOptions& o)
{
  if (o.arch.empty() && o.model_dir.empty())
    throw Error("", "architecture", "required (or a model folder)");
  if (!o.model_dir.empty() == o.random_weights)
    throw Error("", "weights", "give exactly one of random weights and a model folder");
  if (o.team && o.no_team)
    throw Error("", "team forward", "give at most one of team and no team");
  if (o.prompt_tokens < 1 || o.gen_tokens < 0)
    throw Error("", "tokens", "need at least 1 prompt token and no negative count of generated ones");
  const ComputeOptions options = computeOptions(o);
  const auto t_load = Clock::now();
  const std::shared_ptr<const Qwen2Plan> model = loadModel(o, options);
  torch::NoGradGuard no_grad;
  const double load_s = seconds(t_load);
  const double loaded_rss_mb = rssMb(), loaded_peak_mb = peakRssMb();
  const ModelConfig& c = model->config();
  BenchLlmResult result;
  result.repetitions = o.repeat > 0 ? o.repeat : c.parameterCount() > 2000000000 ? 1 : 3;
  Timings t;
  timePrefillAndDecode(*model, o, result.repetitions, t);
  timeSecondPass(*model, o, result.repetitions, t);

  nlohmann::json& j = result.json;
  j["arch"] = c.name;
  j["params"] = c.parameterCount();
  j["dtype"] = dtypeName(model->compute());
  j["storage"] = dtypeName(model->storage());
  j["cpu_bf16"] = cpuHasBf16();
  j["threads"] = o.threads;
  j["tune"] = o.tune;
  j["prompt_tokens"] = o.prompt_tokens;
  j["gen_tokens"] = o.gen_tokens;
  j["load_s"] = load_s;
  j["prefill_tps"] = static_cast<double>(o.prompt_tokens) / t.prefill_s;
  j["decode_tps"] = o.gen_tokens > 0 ? static_cast<double>(o.gen_tokens) / t.decode_s : 0.0;
  j["pass2_ms"] = t.pass2_s * 1e3;
  j["recompute_ms"] = t.recompute_s * 1e3;
  j["pass2_ratio"] = t.pass2_s / t.recompute_s;
  j["team_forward"] = model->runsInTeam(1, 1 + kPlanTokens);
  j["gflops"] = forwardFlops(c, o.prompt_tokens, 0, 1) / t.prefill_s / 1e9;
  j["decode_gflops"] = o.gen_tokens > 0 ? forwardFlops(c, 1, o.prompt_tokens + o.gen_tokens / 2, 1) *
                                              static_cast<double>(o.gen_tokens) / t.decode_s / 1e9
                                        : 0.0;
  j["gemm_peak_gflops"] = model->gemmPeakGflops();
  j["peak_rss_mb"] = peakRssMb();
  j["loaded_rss_mb"] = loaded_rss_mb;
  j["load_peak_rss_mb"] = loaded_peak_mb;
  result.kernel_report = model->kernelReport();
  return result;
}

}  // namespace nn
}  // namespace dh_vlm
