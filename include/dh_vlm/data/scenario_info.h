// Per-sequence scenario facts that a data set may carry beside the SPD files:
// ROOT/scenario-info.json, written by the synthetic generator (the release has no such file;
// a reader then knows no family). Holds what the QA generator and the evaluator's
// per-family tables need and cannot read from the SPD files: the scenario family and the
// intersection's control (traffic signals or an all-way stop).
//
//   {"format": "dh_vlm_scenario_info", "version": 1,
//    "sequences": {"0000": {"scenario": "occluded_pedestrian", "control": "signal", "lanes": 2}, ...}}
//
// control: "signal", "all_way_stop" or "unknown"; lanes: lanes per approach (0: unknown).
#pragma once

#include <map>
#include <optional>
#include <string>

namespace dh_vlm
{
namespace data
{
struct SequenceScenario
{
  std::string scenario;  // family name (sim::scenarioName), "" when unknown
  std::string control = "unknown";
  int lanes = 0;
};

using ScenarioInfo = std::map<std::string, SequenceScenario>;  // by sequence id

constexpr const char* kScenarioInfoFileName = "scenario-info.json";

// Writes ROOT/scenario-info.json.
void writeScenarioInfo(const std::string& root, const ScenarioInfo& info);
// Reads ROOT/scenario-info.json; nothing when the file is absent. Throws dh_vlm::Error naming
// the file and the field when it is present but malformed (bad JSON, wrong format or version,
// a control other than the three values).
std::optional<ScenarioInfo> readScenarioInfo(const std::string& root);

}  // namespace data
}  // namespace dh_vlm
