// evaluate_planning: open-loop planning evaluation of DH-VLM (paper Tables 1-3) on the test
// split of an SPD root (samples built in a temporary folder, perception queries by default, as
// deployed) or on a build_dataset folder: L2 and collision at 1..5 s per mode, overall and per
// scenario family, bits per second of the guidance actually produced, parameters, peak memory
// and per-frame latency. The modes and their rules: include/dh_vlm/evaluation/planning_evaluator.h.
//
//   rosrun dh_vlm evaluate_planning --root SPD [--split test] [--queries perception|labels]
//   rosrun dh_vlm evaluate_planning --dataset SAMPLE_DIR [--mode cooperative,ego-only] [--ratio 5]
//       [--encoding f32|f16|int8] [--max-guidance-age 0.5] [--infra-model DIR] [--ego-model DIR]
//       [--max-samples N] [--ego-storage f32|bf16|int8] [--infra-storage f32|bf16|int8] [--json]
//       [--activation-png OUT.png] [--frames-csv OUT.csv]
// The flags fill evaluation::EvaluatePlanningOptions; the run is runEvaluatePlanning
// (include/dh_vlm/evaluation/evaluate_planning_run.h).
#include <algorithm>
#include <iostream>
#include <string>
#include <vector>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/evaluation/evaluate_planning_run.h"
#include "dh_vlm/evaluation/planning_evaluator.h"
#include "dh_vlm/evaluation/report.h"
#include "dh_vlm/nn/runtime.h"

namespace ev = dh_vlm::evaluation;

namespace
{
// The flag of each field the run's errors name (evaluate_planning_run.h).
const dh_vlm::tools::FlagOfField kFlags = {{"SPD root", "--root"},
                                           {"sample folder", "--dataset"},
                                           {"split", "--split"},
                                           {"queries", "--queries"},
                                           {"evaluation mode", "--mode"},
                                           {"guidance encoding", "--encoding"},
                                           {"ratio", "--ratio"},
                                           {"max_guidance_age_s", "--max-guidance-age"},
                                           {"infrastructure model", "--infra-model"},
                                           {"ego model", "--ego-model"},
                                           {"infrastructure storage", "--infra-storage"},
                                           {"ego storage", "--ego-storage"},
                                           {"activation figure", "--activation-png"},
                                           {"frame log", "--frames-csv"}};
}  // namespace

int main(int argc, char** argv)
{
  CLI::App app(
      "Open-loop planning evaluation of DH-VLM: L2 and collision at 1..5 s per mode (cooperative, ego-only, "
      "infra-advice, constant-velocity), overall and per scenario family, guidance bits per second, parameters, "
      "memory and latency; a markdown table (or --json).",
      "evaluate_planning");
  dh_vlm::tools::configureApp(app);
  std::string root, dataset_dir, split = "test", queries = "perception", modes_text = "all", encoding = "f32";
  std::string infra_dir, ego_dir, png, infra_storage, ego_storage;
  long long ratio = 0, max_samples = 0, threads = 1, advice_tokens = 0;
  double max_age = 0.5;
  bool json = false;
  auto* root_opt = app.add_option("--root", root, "V2X-Seq-SPD root: samples are built from its --split");
  auto* ds_opt = app.add_option("--dataset", dataset_dir, "a build_dataset folder instead of --root");
  root_opt->excludes(ds_opt);
  app.add_option("--split", split, "split to evaluate (a --dataset folder must hold it), or all")
      ->check(CLI::IsMember({"train", "val", "test", "all"}))
      ->capture_default_str();
  app.add_option("--queries", queries, "--root: perception (the LiDAR front end, as deployed) or labels")
      ->check(CLI::IsMember({"perception", "labels"}))
      ->capture_default_str();
  app.add_option("--mode", modes_text, "cooperative, ego-only, infra-advice, constant-velocity, all; comma lists")
      ->capture_default_str();
  app.add_option("--ratio", ratio,
                 "communication ratio: the roadside model runs on every N-th sweep (0: the ratio the ego model "
                 "folder was trained at)")
      ->check(dh_vlm::tools::integerIn(0, 1000))
      ->capture_default_str();
  app.add_option("--encoding", encoding, "guidance encoding: f32, f16, int8 (or float32, float16)")
      ->check(CLI::IsMember({"f32", "f16", "int8", "float32", "float16"}))
      ->capture_default_str();
  app.add_option("--max-guidance-age", max_age, "older guidance is not used: the frame plans ego-only (s)")
      ->check(CLI::Range(0.0, 1000.0))
      ->capture_default_str();
  app.add_option("--infra-model", infra_dir, "infrastructure model folder (default: the shipped models/infra-tiny)");
  app.add_option("--ego-model", ego_dir, "ego model folder (default: the shipped models/ego-tiny)");
  app.add_option("--infra-storage", infra_storage,
                 "infrastructure LLM weight storage (default: the folder's inference_storage, else f32)")
      ->check(CLI::IsMember({"f32", "bf16", "int8"}));
  app.add_option("--ego-storage", ego_storage,
                 "ego LLM weight storage (default: the folder's inference_storage, else f32); int8: per-row "
                 "quantized at load")
      ->check(CLI::IsMember({"f32", "bf16", "int8"}));
  app.add_option("--max-samples", max_samples, "at most N samples per sequence, the first ones (0: all)")
      ->check(dh_vlm::tools::integerIn(0))
      ->capture_default_str();
  app.add_option("--advice-tokens", advice_tokens, "infra-advice: tokens generated at most (0: the model's config)")
      ->check(dh_vlm::tools::integerIn(0, 100000))
      ->capture_default_str();
  app.add_option("--threads", threads,
                 "compute threads (>= 1; 1 by default: on a busy 2-core host more threads are slower)")
      ->check(dh_vlm::tools::integerIn(1, 256))
      ->capture_default_str();
  app.add_flag("--json", json, "one JSON object instead of the markdown tables");
  app.add_option("--activation-png", png,
                 "write the ego-only and cooperative activation maps of the frame with the most roadside-only "
                 "agents (PNG)");
  std::string frames_csv;
  app.add_option("--frames-csv", frames_csv,
                 "write every frame's L2 and collisions per mode, and what the plan hit (CSV, for diagnosis)");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  ev::EvaluatePlanningOptions o;
  try
  {
    o.modes = ev::parseModes(modes_text);
    o.encoding = ev::parseEncodingFlag(encoding);
  }
  catch (const dh_vlm::Error& e)
  {
    std::cerr << "evaluate_planning: error: " << dh_vlm::tools::flagMessage(e, kFlags)
              << "\nRun with --help for more information.\n";
    return dh_vlm::tools::kUsageError;
  }
  if (!png.empty() && std::find(o.modes.begin(), o.modes.end(), ev::Mode::kCooperative) == o.modes.end())
  {
    std::cerr << "evaluate_planning: error: --activation-png needs cooperative mode\nRun with --help for more "
                 "information.\n";
    return dh_vlm::tools::kUsageError;
  }
  if (root.empty() == dataset_dir.empty())
  {
    std::cerr << "evaluate_planning: error: give one of --root and --dataset\nRun with --help for more information.\n";
    return dh_vlm::tools::kUsageError;
  }
  o.root = root;
  o.sample_dir = dataset_dir;
  o.split = split;
  o.queries = queries;
  o.ratio = static_cast<int>(ratio);
  o.max_guidance_age_s = max_age;
  o.infra_model = infra_dir;
  o.ego_model = ego_dir;
  o.infra_storage = infra_storage;
  o.ego_storage = ego_storage;
  o.max_samples = max_samples;
  o.advice_tokens = static_cast<int>(advice_tokens);
  o.activation_png = png;
  o.frames_csv = frames_csv;
  dh_vlm::nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    const ev::EvaluatePlanningResult r = ev::runEvaluatePlanning(o);
    if (json)
      std::cout << ev::jsonReport(r.report, r.info).dump(2) << std::endl;
    else
      std::cout << ev::markdownReport(r.report, r.info);
  }
  catch (const std::exception& e)
  {
    std::cerr << "evaluate_planning: " << dh_vlm::tools::flagMessage(e, kFlags) << std::endl;
    return 1;
  }
  return 0;
}
