// Output of the planning evaluation (planning_evaluator.h): the markdown tables in the paper's
// layout (Table 1: one row per mode, L2 at 1..5 s and its average, collision rate at 1..5 s and
// its average, bits per second), the per-family table, parameters, memory and latency, and the
// same content as one JSON object.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dh_vlm/evaluation/planning_evaluator.h"

namespace dh_vlm
{
namespace evaluation
{
struct ParameterCount
{
  std::string model;  // "infrastructure" or "ego"
  std::string part;   // backbone, projectors, hla, temporal, idle, planner, activation, plan_query
  int64_t count = 0;
};
// Per model (either may be null) and part, from the config (backbone) and the head registry.
std::vector<ParameterCount> parameterCounts(const model::InfraModel* infra, const model::EgoModel* ego);

// What the run was, for the report's header.
struct RunInfo
{
  std::string source;                      // the SPD root or the sample folder
  std::string split;                       // test, ...
  std::string queries;                     // labels | perception
  std::string infra_model, ego_model;      // folders ("" when not loaded)
  std::string infra_storage, ego_storage;  // their plans' weight storage: f32 | bf16 | int8 ("" not loaded)
  // What each folder is (model::variantSummary of its config; "" when not loaded).
  std::string infra_variant, ego_variant;
  int ratio = 5;
  std::string encoding;  // float32 | float16 | int8
  double max_guidance_age_s = 0.5;
  std::vector<ParameterCount> params;
  double peak_rss_mb = 0.0;    // getrusage max RSS of the process
  double seconds = 0.0;        // wall time of the whole run (loading included)
  double build_seconds = 0.0;  // of that, building the samples (--root)
  std::string activation_png;  // written figure, "" if none
};

std::string markdownReport(const EvaluationReport& report, const RunInfo& info);
nlohmann::json jsonReport(const EvaluationReport& report, const RunInfo& info);

}  // namespace evaluation
}  // namespace dh_vlm
