// bench_llm: speed of the Qwen2 engine on random weights of real shapes (seeded, generated
// in the storage dtype), so that no download is needed. Prints one JSON line: prefill and
// decode tokens/s, the second pass with prefix reuse (1 injected embedding + 10 planning
// tokens after a 128-token prefix) against a full recompute, effective GFLOPS beside the
// fastest GEMM rate timed at load, and peak RSS.
//
//   rosrun dh_vlm bench_llm --arch tiny|qwen2.5-0.5b|qwen2.5-7b|CONFIG.yaml --random-weights
//                           --dtype f32|bf16|int8 --prompt-tokens N --gen-tokens M --json   (--help: all flags)
// The flags fill nn::BenchLlmOptions; the run is runBenchLlm (include/dh_vlm/nn/bench_llm_run.h).
#include <iostream>
#include <string>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/bench_llm_run.h"
#include "dh_vlm/nn/runtime.h"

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
  app.add_option("--dtype", dtype, "compute precision; int8: int8 weights (per-row scales), f32 compute")
      ->check(CLI::IsMember({"f32", "bf16", "int8"}));
  app.add_option("--storage", storage, "weight storage (default: the compute dtype)")
      ->check(CLI::IsMember({"f32", "f16", "bf16", "int8"}));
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
    nn::BenchLlmOptions o;
    o.arch = arch;
    o.model_dir = model_dir;
    o.random_weights = random_weights;
    o.dtype = dtype;
    o.storage = storage;
    o.prompt_tokens = prompt_tokens;
    o.gen_tokens = gen_tokens;
    o.threads = static_cast<int>(threads);
    o.seed = seed;
    o.repeat = static_cast<int>(repeat);
    o.tune = tune;
    o.no_packed = no_packed;
    o.team = team;
    o.no_team = no_team;
    const nn::BenchLlmResult r = nn::runBenchLlm(o);
    std::cout << (json ? r.json.dump() : r.json.dump(2)) << std::endl;
    if (kernels)
      std::cerr << r.kernel_report;
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_llm: "
              << dh_vlm::tools::flagMessage(
                     e, {{"architecture", "--arch"}, {"compute dtype", "--dtype"}, {"storage dtype", "--storage"}})
              << "\n";
    return 1;
  }
  return 0;
}
