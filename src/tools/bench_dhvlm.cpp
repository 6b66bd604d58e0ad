// bench_dhvlm: speed and memory of the DH-VLM models (infrastructure and ego) on random
// weights of real shapes (or model folders), on a synthetic scene of N agents and M lanes.
// Prints one JSON line: infrastructure frame ms (forward + HLA + G), advice generation ms,
// ego frame ms split into pass 1, IDLE, pass 2, planner + activation, the ego-only frame,
// guidance bytes per encoding, parameter counts per part, the ego process RSS (measured
// before the infrastructure model is loaded) and the peak RSS. Times: best of --repeat runs.
//
//   rosrun dh_vlm bench_dhvlm --infra-arch tiny|qwen2.5-7b --ego-arch tiny|qwen2.5-0.5b --random-weights
//                             --agents N --lanes M --json      (--help: all flags)
// The flags fill model::BenchDhvlmOptions; the run is runBenchDhvlm
// (include/dh_vlm/model/bench_dhvlm_run.h).
#include <iostream>
#include <string>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/model/bench_dhvlm_run.h"
#include "dh_vlm/nn/runtime.h"

namespace model = dh_vlm::model;
namespace nn = dh_vlm::nn;

int main(int argc, char** argv)
{
  CLI::App app("Speed and memory of the DH-VLM infrastructure and ego models: one JSON line.", "bench_dhvlm");
  dh_vlm::tools::configureApp(app);
  std::string infra_arch, ego_arch, infra_model, ego_model, dtype = "f32", infra_storage, ego_storage;
  bool random_weights = false, json = false;
  long long agents = 32, lanes = 16, threads = 2, repeat = 0, gen_tokens = 32;
  unsigned long long seed = 1;
  app.add_option("--infra-arch", infra_arch, "tiny | qwen2.5-7b | DHVLM.yaml (with --random-weights)");
  app.add_option("--ego-arch", ego_arch, "tiny | qwen2.5-0.5b | DHVLM.yaml (with --random-weights)");
  app.add_option("--infra-model", infra_model, "infrastructure model folder (instead of --infra-arch)");
  app.add_option("--ego-model", ego_model, "ego model folder (instead of --ego-arch)");
  app.add_flag("--random-weights", random_weights, "seeded random backbones and heads of the given archs");
  app.add_option("--agents", agents, "agents in the synthetic scene (>= 0)")->check(dh_vlm::tools::integerIn(0, 4096));
  app.add_option("--lanes", lanes, "lanes in the synthetic scene (>= 0)")->check(dh_vlm::tools::integerIn(0, 4096));
  app.add_option("--gen-tokens", gen_tokens, "advice tokens generated at most (>= 1)")
      ->check(dh_vlm::tools::integerIn(1, 4096));
  app.add_option("--dtype", dtype, "compute precision; int8: both LLMs' weights int8 (per-row scales), f32 compute")
      ->check(CLI::IsMember({"f32", "bf16", "int8"}));
  app.add_option("--infra-storage", infra_storage,
                 "infrastructure weight storage (default: the folder's inference_storage, else f32; bf16 above 2B)")
      ->check(CLI::IsMember({"f32", "f16", "bf16", "int8"}));
  app.add_option("--ego-storage", ego_storage,
                 "ego weight storage (default: the folder's inference_storage, else f32; bf16 above 2B)")
      ->check(CLI::IsMember({"f32", "f16", "bf16", "int8"}));
  app.add_option("--threads", threads, "compute threads (>= 1)")->check(dh_vlm::tools::integerIn(1, 256));
  app.add_option("--repeat", repeat, "timed repetitions, best kept (default 5; 1 above 2B parameters)")
      ->check(dh_vlm::tools::integerIn(1));
  app.add_option("--seed", seed, "seed of the weights and the scene");
  app.add_flag("--json", json, "one JSON line (default: indented)");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    if (infra_arch.empty() == infra_model.empty())
      throw dh_vlm::Error("", "--infra-arch", "give exactly one of --infra-arch and --infra-model");
    if (ego_arch.empty() == ego_model.empty())
      throw dh_vlm::Error("", "--ego-arch", "give exactly one of --ego-arch and --ego-model");
    if (random_weights != (!infra_arch.empty() || !ego_arch.empty()))
      throw dh_vlm::Error("", "--random-weights", "needed with --infra-arch / --ego-arch, and only with them");
    model::BenchDhvlmOptions o;
    o.infra_arch = infra_arch;
    o.ego_arch = ego_arch;
    o.infra_model = infra_model;
    o.ego_model = ego_model;
    o.random_weights = random_weights;
    o.agents = static_cast<int>(agents);
    o.lanes = static_cast<int>(lanes);
    o.gen_tokens = static_cast<int>(gen_tokens);
    o.dtype = dtype;
    o.infra_storage = infra_storage;
    o.ego_storage = ego_storage;
    o.threads = static_cast<int>(threads);
    o.repeat = static_cast<int>(repeat);
    o.seed = seed;
    const nlohmann::json j = model::runBenchDhvlm(o);
    std::cout << (json ? j.dump() : j.dump(2)) << std::endl;
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_dhvlm: "
              << dh_vlm::tools::flagMessage(e, {{"compute dtype", "--dtype"},
                                                {"infrastructure architecture", "--infra-arch"},
                                                {"ego architecture", "--ego-arch"},
                                                {"infrastructure storage", "--infra-storage"},
                                                {"ego storage", "--ego-storage"}})
              << "\n";
    return 1;
  }
  return 0;
}
