// The evaluate_planning tool's run (evaluate_planning_run.h).
#include "dh_vlm/evaluation/evaluate_planning_run.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/evaluation/activation_figure.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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

// A temporary folder removed on scope exit (the samples built from the SPD root).
struct TempDir
{
  fs::path path;
  TempDir()
  {
    std::string tmpl = (fs::temp_directory_path() / "evaluate_planning_XXXXXX").string();
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    if (::mkdtemp(buf.data()) == nullptr)
      throw Error(tmpl, "", "cannot create a temporary folder");
    path = buf.data();
  }
  ~TempDir()
  {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

// The given model folder, checked, or the shipped default of the role; `field` names it in errors.
std::string modelFolder(const std::string& given, model::Role role, const std::string& field)
{
  if (given.empty())
  {
    try
    {
      return model::defaultModelFolder(role);
    }
    catch (const Error& e)
    {
      throw Error("", field, std::string("no model given and no shipped default: ") + e.what());
    }
  }
  if (!fs::is_directory(given))
    throw Error(given, field, "no such model folder");
  if (!fs::exists(fs::path(given) / "dhvlm.yaml"))
    throw Error(given, field, "not a DH-VLM model folder (no dhvlm.yaml)");
  return given;
}

bool wants(const EvaluatePlanningOptions& o, Mode m)
{
  return std::find(o.modes.begin(), o.modes.end(), m) != o.modes.end();
}

// The samples' folder: the given one, or the samples built from the SPD root into `temp`.
std::string sampleFolder(const EvaluatePlanningOptions& o, std::unique_ptr<TempDir>& temp, RunInfo& info)
{
  if (o.root.empty())
  {
    if (!fs::is_directory(o.sample_dir))
      throw Error(o.sample_dir, "sample folder", "no such folder");
    info.source = o.sample_dir;
    return o.sample_dir;
  }
  if (!fs::is_directory(o.root))
    throw Error(o.root, "SPD root", "no such folder");
  temp = std::make_unique<TempDir>();
  dataset::BuildOptions b;
  b.root = o.root;
  b.out_dir = (temp->path / "samples").string();
  b.split = o.split;
  b.queries = dataset::parseQueryMode(o.queries);
  b.max_samples_per_sequence = static_cast<int>(o.max_samples);
  const auto t0 = Clock::now();
  int last = -1;
  const auto s =
      dataset::buildDataset(b,
                            [&](std::size_t done, std::size_t total)
                            {
                              const int pct = total ? static_cast<int>(100 * done / total) : 100;
                              if (pct == last || !o.progress)
                                return;
                              last = pct;
                              std::fprintf(stderr, "\rbuilding samples: %3d%% (%zu / %zu sweeps)", pct, done, total);
                              if (done >= total)
                                std::fprintf(stderr, "\n");
                            });
  info.build_seconds = secondsSince(t0);
  if (o.progress)
    std::fprintf(stderr, "built %zu samples from %zu sequences in %.1f s\n", s.samples, s.sequences,
                 info.build_seconds);
  info.source = o.root;
  return b.out_dir;
}

struct Models
{
  std::unique_ptr<model::InfraModel> infra;
  std::unique_ptr<model::EgoModel> ego;
};

// The models the modes need, with their inference plans.
Models loadModels(const EvaluatePlanningOptions& o, RunInfo& info)
{
  Models m;
  // The folder's options, the storage replaced where one is asked for.
  auto options = [](const model::DhVlmModel& model, const std::string& storage, const std::string& field)
  {
    nn::ComputeOptions c = model.inferenceOptions();
    if (!storage.empty())
      c.storage = nn::parseDtype(storage, field);
    return c;
  };
  if (wants(o, Mode::kCooperative) || wants(o, Mode::kInfraAdvice))
  {
    info.infra_model = modelFolder(o.infra_model, model::Role::kInfrastructure, "infrastructure model");
    nn::LoadHeapScope heap;
    m.infra = model::loadInfraModel(info.infra_model);
    m.infra->buildPlan(options(*m.infra, o.infra_storage, "infrastructure storage"), /*keep_weights=*/false);
    info.infra_storage = nn::dtypeName(m.infra->plan().storage());
  }
  if (wants(o, Mode::kCooperative) || wants(o, Mode::kEgoOnly))
  {
    info.ego_model = modelFolder(o.ego_model, model::Role::kEgo, "ego model");
    nn::LoadHeapScope heap;
    m.ego = model::loadEgoModel(info.ego_model);
    m.ego->buildPlan(options(*m.ego, o.ego_storage, "ego storage"), /*keep_weights=*/false);
    info.ego_storage = nn::dtypeName(m.ego->plan().storage());
  }
  if (m.infra && m.ego && wants(o, Mode::kCooperative) && m.ego->config().guidance_fingerprint.empty())
  {
    // A fresh ego (dhvlm_new_model, before stage 3) records no guidance source: accept this
    // infrastructure model's, as stage 3 would record it.
    std::fprintf(stderr,
                 "evaluate_planning: warning: %s records no guidance source (not trained in stage 3); accepting "
                 "the guidance of %s\n",
                 info.ego_model.c_str(), info.infra_model.c_str());
    m.ego->setGuidanceSource(m.infra->fingerprint(), m.infra->config().hla.layers);
  }
  info.params = parameterCounts(m.infra.get(), m.ego.get());
  if (m.infra)
    info.infra_variant = model::variantSummary(m.infra->config());
  if (m.ego)
    info.ego_variant = model::variantSummary(m.ego->config());
  return m;
}

// The figure and the frame log, when asked for.
void writeOutputs(const EvaluatePlanningOptions& o, const EvaluationReport& report, const model::EgoModel* ego,
                  RunInfo& info)
{
  if (!o.activation_png.empty())
  {
    if (!report.activation.found)
      throw Error(o.activation_png, "activation figure",
                  "no cooperative frame has an agent that only the roadside labelled inside the grid");
    writeActivationFigure(report.activation, activationGrid(ego->config().activation), o.activation_png);
    info.activation_png = o.activation_png;
  }
  if (!o.frames_csv.empty())
  {
    std::ofstream out(o.frames_csv);
    out << frameLogCsv(report.modes);
    if (!out)
      throw Error(o.frames_csv, "frame log", "cannot write the file");
  }
}
}  // namespace

EvaluatePlanningResult runEvaluatePlanning(const EvaluatePlanningOptions& o)
{
  const auto t_start = Clock::now();
  if (o.root.empty() == o.sample_dir.empty())
    throw Error("", "samples", "give one of an SPD root and a sample folder");
  if (o.modes.empty())
    throw Error("", "evaluation mode", "no mode given");
  if (!o.activation_png.empty() && !wants(o, Mode::kCooperative))
    throw Error(o.activation_png, "activation figure", "needs cooperative mode");
  if (o.ratio < 0)
    throw Error("", "ratio", "must be at least 1, or 0 for the ego model's own, got " + std::to_string(o.ratio));
  EvaluatePlanningResult result;
  RunInfo& info = result.info;

  // ---- samples
  std::unique_ptr<TempDir> temp;
  const dataset::SampleSet set(sampleFolder(o, temp, info));
  const dataset::DatasetHeader& header = set.header();
  if (!o.sample_dir.empty() && o.split != "all" && header.split != o.split)
    throw Error(o.sample_dir + "/dataset.json", "split",
                "the folder holds split '" + header.split + "', not '" + o.split + "' (build it for split " + o.split +
                    ", or evaluate split all)");
  if (header.num_samples == 0)
    throw Error(info.source, "split", "no samples in split '" + o.split + "'");
  info.split = header.split;
  info.queries = header.queries;
  info.encoding = model::encodingName(o.encoding);
  info.max_guidance_age_s = o.max_guidance_age_s;

  // ---- models
  const Models m = loadModels(o, info);
  // Ratio 0: the ratio the ego folder was trained at (its variant; 5 for a folder without one).
  const int ratio = o.ratio > 0 ? o.ratio : (m.ego ? m.ego->config().variant.ratio : 5);
  info.ratio = ratio;

  // ---- evaluation
  EvaluatorOptions eo;
  eo.modes = o.modes;
  eo.ratio = ratio;
  eo.encoding = o.encoding;
  eo.max_guidance_age_s = o.max_guidance_age_s;
  eo.advice_max_tokens = o.advice_tokens;
  eo.track_activation = wants(o, Mode::kCooperative);
  eo.keep_frames = !o.frames_csv.empty();
  PlanningEvaluator evaluator(eo, m.infra.get(), m.ego.get());
  std::size_t done = 0;
  for (std::size_t q = 0; q < header.sequences.size(); ++q)
  {
    std::vector<dataset::Sample> samples = set.readSequence(q);
    if (o.max_samples > 0 && samples.size() > static_cast<std::size_t>(o.max_samples))
      samples.resize(static_cast<std::size_t>(o.max_samples));
    evaluator.addSequence(samples, header.sequences[q]);
    done += samples.size();
    if (o.progress)
      std::fprintf(stderr, "\revaluated %zu samples, %zu / %zu sequences", done, q + 1, header.sequences.size());
  }
  if (o.progress)
    std::fprintf(stderr, "\n");
  result.report = evaluator.report();
  writeOutputs(o, result.report, m.ego.get(), info);
  info.peak_rss_mb = peakRssMb();
  info.seconds = secondsSince(t_start);
  return result;
}

}  // namespace evaluation
}  // namespace dh_vlm
