// The evaluate_planning tool as a function (the tool parses its flags into
// EvaluatePlanningOptions and prints the result): samples built from an SPD root in a temporary
// folder (or read from a build_dataset folder), the models loaded (the shipped defaults when no
// folder is given), PlanningEvaluator over every sequence, and the activation figure and frame
// log written when asked for. Errors name what is wrong in this library's terms: "SPD root",
// "sample folder", "split", "infrastructure model", "ego model", "activation figure",
// "frame log", and PlanningEvaluator's own ("evaluation mode", "ratio", "max_guidance_age_s").
#pragma once

#include <string>
#include <vector>

#include "dh_vlm/evaluation/planning_evaluator.h"
#include "dh_vlm/evaluation/report.h"

namespace dh_vlm
{
namespace evaluation
{
struct EvaluatePlanningOptions
{
  // Exactly one: an SPD root (samples are built from its `split` with `queries`) or a
  // build_dataset folder (it must hold `split`, unless split is "all").
  std::string root;
  std::string sample_dir;
  std::string split = "test";          // train | val | test | all
  std::string queries = "perception";  // root only: perception | labels
  std::vector<Mode> modes = {Mode::kCooperative, Mode::kEgoOnly, Mode::kInfraAdvice, Mode::kConstantVelocity};
  model::GuidanceEncoding encoding = model::GuidanceEncoding::Float32;
  int ratio = 0;  // N:1; 0: the ratio the ego folder was trained at (its config's variant.ratio)
  double max_guidance_age_s = 0.5;
  // Model folders, "" for the shipped default of the role; loaded only when a mode needs them.
  std::string infra_model, ego_model;
  // Weight storage of their inference plans (f32 | bf16 | int8); "": the folder's
  // inference_storage (f32 when it names none).
  std::string infra_storage, ego_storage;
  long long max_samples = 0;   // per sequence, the first ones (0: all)
  int advice_tokens = 0;       // infra-advice: tokens generated at most (0: the model's config)
  std::string activation_png;  // needs cooperative mode; "" none
  std::string frames_csv;      // the frame log (frameLogCsv); "" none
  bool progress = true;        // progress lines on stderr
};

struct EvaluatePlanningResult
{
  EvaluationReport report;
  RunInfo info;  // its seconds and peak_rss_mb measured at the end of the run
};

EvaluatePlanningResult runEvaluatePlanning(const EvaluatePlanningOptions& options);

}  // namespace evaluation
}  // namespace dh_vlm
