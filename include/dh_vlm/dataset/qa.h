// The cooperation-oriented QA set of DH-VLM (paper §3.4), generated from a sample set's labels,
// maps and samples only, deterministically (the phrasing of each question is chosen by a hash
// of its id). Two stages, as the paper's:
//  - fundamental scene understanding: scene_description (intersection topology, lanes,
//    signals or stop control, agents by class with positions and motion trends),
//    traffic_rules, presence, counting;
//  - ego-personalised comprehension: ego_grounding (the ego's pose in the infrastructure
//    frame and its lane), in_view_masking (which agents the ego cannot see),
//    counterfactual (one candidate ego trajectory under lane constraints and traffic rules,
//    checked against the agents' ground-truth futures with the metrics core's collision rule,
//    and its safety assessment), recommendation (the maneuver to take, with waypoints).
// Positions in answers are in the ego frame (vehicle_lidar at the vehicle stamp: x forward,
// y left) unless the question asks for the infrastructure frame; distances are rounded to
// 1 m, speeds to 0.1 m/s, times to 0.5 s.
//
// The recommendation answer has exactly two lines, read by the infrastructure model's advice
// parser:
//   advice: <one sentence>
//   waypoints: (x1, y1) (x2, y2) ... (x10, y10)
// ten pairs at 0.5 s steps, metres, vehicle_lidar at the vehicle stamp, one decimal.
#pragma once

#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/dataset/sample.h"

#include <nlohmann/json.hpp>

#include <functional>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace dataset
{
class SampleSet;

// Question types, in the order the statistics list them.
const std::vector<std::string>& qaTypes();

struct QaOptions
{
  // Every stride-th sample of a sequence (1: all).
  int stride = 1;
  // Counterfactual candidates per sample (at most).
  int max_candidates = 8;
  // Agents farther than this from the ego are left out of descriptions and counts (m).
  double scene_radius = 50.0;
  // The collision rule of the counterfactuals (the evaluator's, planning_metrics.h).
  CollisionProtocol protocol = CollisionProtocol::kOriented;
  CollisionConfig collision;
  // A candidate passing an agent with less clearance than this (m) without touching it gets
  // a "close" remark.
  double close_margin = 1.0;
};

struct QaRecord
{
  std::string id;
  std::string sequence_id;
  std::string vehicle_frame;
  std::string infrastructure_frame;
  std::string scenario;
  // The scene the question is about: the sample at this position of its sequence's samples
  // (SampleSet::readSequence), -1 when the record was made outside a sample set.
  long sample_index = -1;
  std::string type;
  std::string question;
  std::string answer;
  // Structured facts the answer was built from (counts, track ids, candidate waypoints,
  // collision steps), for checks and training.
  nlohmann::json facts;
};

// One JSON line: {"id", "sequence_id", "vehicle_frame", "infrastructure_frame", "scenario",
// "sample_index", "type", "question", "answer", "facts"}.
std::string qaRecordToJson(const QaRecord& record);

// A candidate ego trajectory of the counterfactual questions.
struct Candidate
{
  std::string maneuver;             // "keep_lane", "turn_left", "turn_right", "keep_heading"
  std::string profile;              // "keep_speed", "accelerate", "slow_down", "stop", "go"
  std::string description;          // e.g. "turns left at 6.2 m/s"
  std::vector<Eigen::Vector2d> xy;  // 10 waypoints, vehicle_lidar
  bool stops_at_line = false;       // comes to rest before the stop line ahead
  bool crosses_stop_line = false;   // passes the stop line ahead within 5 s
};

// Candidate trajectories of one sample along its map lanes (keep lane, turns at the next
// junction, each with speed profiles, and a stop). Without a lane under the ego, the
// candidates follow its heading.
std::vector<Candidate> candidateTrajectories(const Sample& sample, const data::HdMap* map, int max_candidates);

// Every question of one sample. map may be nullptr (no map: no topology, lanes or candidates
// along lanes). control: "signal", "all_way_stop" or "unknown".
std::vector<QaRecord> generateSampleQa(const Sample& sample, const data::HdMap* map, const std::string& control,
                                       const QaOptions& options);

struct QaStats
{
  std::map<std::string, std::size_t> per_type;
  std::map<std::string, double> answer_chars;  // mean answer length per type
  std::size_t samples = 0;
  std::size_t records = 0;
  // Samples without a recommendation: a waypoint past the sequence end, or the expert's own
  // future collides under the rule.
  std::size_t no_recommendation = 0;
  // ... of which the expert's complete future collides under the rule (label noise, squeezes).
  std::size_t expert_collides = 0;
};

// Writes the QA set of a sample set as JSON lines (one record per line) to out_path. progress
// (optional) gets the sequences done and the total.
QaStats writeQaSet(const SampleSet& set, const std::string& out_path, const QaOptions& options,
                   const std::function<void(std::size_t, std::size_t)>& progress = {});

}  // namespace dataset
}  // namespace dh_vlm
