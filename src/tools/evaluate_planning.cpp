// evaluate_planning: open-loop planning evaluation of DH-VLM (paper Tables 1-3) on the test
// split of an SPD root (samples built in a temporary folder, perception queries by default, as
// deployed) or on a build_dataset folder: L2 and collision at 1..5 s per mode, overall and per
// scenario family, bits per second of the guidance actually produced, parameters, peak memory
// and per-frame latency. The modes and their rules: include/dh_vlm/evaluation/planning_evaluator.h.
//
//   rosrun dh_vlm evaluate_planning --root SPD [--split test] [--queries perception|labels]
//   rosrun dh_vlm evaluate_planning --dataset SAMPLE_DIR [--mode cooperative,ego-only] [--ratio 5]
//       [--encoding f32|f16|int8] [--max-guidance-age 0.5] [--infra-model DIR] [--ego-model DIR]
//       [--max-samples N] [--json] [--activation-png OUT.png] [--frames-csv OUT.csv]
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/evaluation/activation_figure.h"
#include "dh_vlm/evaluation/planning_evaluator.h"
#include "dh_vlm/evaluation/report.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"

namespace fs = std::filesystem;
namespace ev = dh_vlm::evaluation;
namespace model = dh_vlm::model;
namespace dataset = dh_vlm::dataset;
using Clock = std::chrono::steady_clock;

namespace
{
double peakRssMb()
{
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

double secondsSince(Clock::time_point t0)
{
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// A temporary folder removed on scope exit (the samples built from --root).
struct TempDir
{
  fs::path path;
  TempDir()
  {
    std::string tmpl = (fs::temp_directory_path() / "evaluate_planning_XXXXXX").string();
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    if (::mkdtemp(buf.data()) == nullptr)
      throw dh_vlm::Error(tmpl, "", "cannot create a temporary folder");
    path = buf.data();
  }
  ~TempDir()
  {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

std::string modelFolder(const std::string& given, model::Role role, const std::string& flag)
{
  if (given.empty())
  {
    try
    {
      return model::defaultModelFolder(role);
    }
    catch (const dh_vlm::Error& e)
    {
      throw dh_vlm::Error("", flag, std::string("no model given and no shipped default: ") + e.what());
    }
  }
  if (!fs::is_directory(given))
    throw dh_vlm::Error(given, flag, "no such model folder");
  if (!fs::exists(fs::path(given) / "dhvlm.yaml"))
    throw dh_vlm::Error(given, flag, "not a DH-VLM model folder (no dhvlm.yaml)");
  return given;
}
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
  std::string infra_dir, ego_dir, png;
  long long ratio = 5, max_samples = 0, threads = 1, advice_tokens = 0;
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
  app.add_option("--ratio", ratio, "communication ratio: the roadside model runs on every N-th sweep (>= 1)")
      ->check(dh_vlm::tools::integerIn(1, 1000))
      ->capture_default_str();
  app.add_option("--encoding", encoding, "guidance encoding: f32, f16, int8 (or float32, float16)")
      ->check(CLI::IsMember({"f32", "f16", "int8", "float32", "float16"}))
      ->capture_default_str();
  app.add_option("--max-guidance-age", max_age, "older guidance is not used: the frame plans ego-only (s)")
      ->check(CLI::Range(0.0, 1000.0))
      ->capture_default_str();
  app.add_option("--infra-model", infra_dir, "infrastructure model folder (default: the shipped models/infra-tiny)");
  app.add_option("--ego-model", ego_dir, "ego model folder (default: the shipped models/ego-tiny)");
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
  std::vector<ev::Mode> modes;
  model::GuidanceEncoding enc{};
  try
  {
    modes = ev::parseModes(modes_text);
    enc = ev::parseEncodingFlag(encoding);
  }
  catch (const dh_vlm::Error& e)
  {
    std::cerr << "evaluate_planning: error: " << e.what() << "\nRun with --help for more information.\n";
    return dh_vlm::tools::kUsageError;
  }
  if (!png.empty() && std::find(modes.begin(), modes.end(), ev::Mode::kCooperative) == modes.end())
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
  dh_vlm::nn::configureToolProcess(argv, static_cast<int>(threads));
  const auto t_start = Clock::now();
  try
  {
    auto wants = [&](ev::Mode m) { return std::find(modes.begin(), modes.end(), m) != modes.end(); };
    const bool need_ego = wants(ev::Mode::kCooperative) || wants(ev::Mode::kEgoOnly);
    const bool need_infra = wants(ev::Mode::kCooperative) || wants(ev::Mode::kInfraAdvice);

    // ---- samples
    ev::RunInfo info;
    std::unique_ptr<TempDir> temp;
    std::string sample_dir = dataset_dir;
    if (!root.empty())
    {
      if (!fs::is_directory(root))
        throw dh_vlm::Error(root, "--root", "no such folder");
      temp = std::make_unique<TempDir>();
      dataset::BuildOptions o;
      o.root = root;
      o.out_dir = (temp->path / "samples").string();
      o.split = split;
      o.queries = dataset::parseQueryMode(queries);
      o.max_samples_per_sequence = static_cast<int>(max_samples);
      const auto t0 = Clock::now();
      int last = -1;
      const auto s = dataset::buildDataset(o,
                                           [&](std::size_t done, std::size_t total)
                                           {
                                             const int pct = total ? static_cast<int>(100 * done / total) : 100;
                                             if (pct == last)
                                               return;
                                             last = pct;
                                             std::fprintf(stderr, "\rbuilding samples: %3d%% (%zu / %zu sweeps)", pct,
                                                          done, total);
                                             if (done >= total)
                                               std::fprintf(stderr, "\n");
                                           });
      info.build_seconds = secondsSince(t0);
      std::fprintf(stderr, "built %zu samples from %zu sequences in %.1f s\n", s.samples, s.sequences,
                   info.build_seconds);
      sample_dir = o.out_dir;
      info.source = root;
    }
    else
    {
      if (!fs::is_directory(dataset_dir))
        throw dh_vlm::Error(dataset_dir, "--dataset", "no such folder");
      info.source = dataset_dir;
    }
    const dataset::SampleSet set(sample_dir);
    const dataset::DatasetHeader& header = set.header();
    if (!dataset_dir.empty() && split != "all" && header.split != split)
      throw dh_vlm::Error(dataset_dir + "/dataset.json", "split",
                          "the folder holds split '" + header.split + "', not '" + split +
                              "' (build it with build_dataset --split " + split + ", or pass --split all)");
    if (header.num_samples == 0)
      throw dh_vlm::Error(info.source, "--split", "no samples in split '" + split + "'");
    info.split = header.split;
    info.queries = header.queries;
    info.ratio = static_cast<int>(ratio);
    info.encoding = model::encodingName(enc);
    info.max_guidance_age_s = max_age;

    // ---- models
    std::unique_ptr<model::InfraModel> infra;
    std::unique_ptr<model::EgoModel> ego;
    dh_vlm::nn::ComputeOptions compute;
    if (need_infra)
    {
      info.infra_model = modelFolder(infra_dir, model::Role::kInfrastructure, "--infra-model");
      dh_vlm::nn::LoadHeapScope heap;
      infra = model::loadInfraModel(info.infra_model);
      infra->buildPlan(compute, /*keep_weights=*/false);
    }
    if (need_ego)
    {
      info.ego_model = modelFolder(ego_dir, model::Role::kEgo, "--ego-model");
      dh_vlm::nn::LoadHeapScope heap;
      ego = model::loadEgoModel(info.ego_model);
      ego->buildPlan(compute, /*keep_weights=*/false);
    }
    if (infra && ego && wants(ev::Mode::kCooperative) && ego->config().guidance_fingerprint.empty())
    {
      // A fresh ego (dhvlm_new_model, before stage 3) records no guidance source: accept this
      // infrastructure model's, as stage 3 would record it.
      std::fprintf(stderr,
                   "evaluate_planning: warning: %s records no guidance source (not trained in stage 3); accepting "
                   "the guidance of %s\n",
                   info.ego_model.c_str(), info.infra_model.c_str());
      ego->setGuidanceSource(infra->fingerprint(), infra->config().hla.layers);
    }
    info.params = ev::parameterCounts(infra.get(), ego.get());

    // ---- evaluation
    ev::EvaluatorOptions eo;
    eo.modes = modes;
    eo.ratio = static_cast<int>(ratio);
    eo.encoding = enc;
    eo.max_guidance_age_s = max_age;
    eo.advice_max_tokens = static_cast<int>(advice_tokens);
    eo.track_activation = wants(ev::Mode::kCooperative);
    eo.keep_frames = !frames_csv.empty();
    ev::PlanningEvaluator evaluator(eo, infra.get(), ego.get());
    std::size_t done = 0;
    for (std::size_t q = 0; q < header.sequences.size(); ++q)
    {
      std::vector<dataset::Sample> samples = set.readSequence(q);
      if (max_samples > 0 && samples.size() > static_cast<std::size_t>(max_samples))
        samples.resize(static_cast<std::size_t>(max_samples));
      evaluator.addSequence(samples, header.sequences[q]);
      done += samples.size();
      std::fprintf(stderr, "\revaluated %zu samples, %zu / %zu sequences", done, q + 1, header.sequences.size());
    }
    std::fprintf(stderr, "\n");
    const ev::EvaluationReport report = evaluator.report();
    if (!png.empty())
    {
      if (!report.activation.found)
        throw dh_vlm::Error(png, "--activation-png",
                            "no cooperative frame has an agent that only the roadside labelled inside the grid");
      ev::writeActivationFigure(report.activation, ev::activationGrid(ego->config().activation), png);
      info.activation_png = png;
    }
    if (!frames_csv.empty())
    {
      std::ofstream out(frames_csv);
      out << ev::frameLogCsv(report.modes);
      if (!out)
        throw dh_vlm::Error(frames_csv, "--frames-csv", "cannot write the file");
    }
    info.peak_rss_mb = peakRssMb();
    info.seconds = secondsSince(t_start);
    if (json)
      std::cout << ev::jsonReport(report, info).dump(2) << std::endl;
    else
      std::cout << ev::markdownReport(report, info);
  }
  catch (const std::exception& e)
  {
    std::cerr << "evaluate_planning: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
