// Open-loop planning evaluation of DH-VLM (issue 13, paper Tables 1-3): runs the modes below
// over the samples of a data set (dataset/sample.h), sequence by sequence in vehicle-frame
// order, and scores each with dataset::PlanningMetrics (L2 and collision at 1..5 s, overall and
// per scenario family), with the guidance bandwidth, the models' latency and the schedule's
// counters. ROS-free; the evaluate_planning tool is a thin shell over it.
//
// Modes:
//   constant-velocity  the ego's over-ground velocity (sample.ego.velocity) extrapolated:
//                      waypoint k = v (k + 1) 0.5 s; the floor every learned mode must beat.
//   ego-only           EgoModel pass 1 + the ego-only heads (= runEgoOnly).
//   cooperative        the infrastructure model runs on the scheduled sweeps only (index %
//                      ratio == 0; training::guidanceInputs names the sample whose fused queries
//                      feed sweep j), one TemporalWindow per sequence with frame = sweep index,
//                      so that G sees the true gaps. z_inf is encoded at the chosen encoding and
//                      decoded by the ego (the ego plans on the decoded latent: float16 and int8
//                      losses are real). A sample uses the guidance of its scheduled slot
//                      (dataset::scheduledGuidance: the latest scheduled sweep at or before its
//                      own sweep) when that sweep produced guidance, the guidance was accepted and
//                      slot.age_s <= max_guidance_age_s; otherwise it plans ego-only and counts
//                      as a fallback. pass 1 + refine + pass 2 + heads (= runCooperative).
//   infra-advice       the same scheduled steps, InfraModel::advise (greedy) parsed into
//                      waypoints (vehicle_lidar of the feeding sample at its vehicle stamp). Every
//                      sample scheduled on that sweep scores them re-expressed for itself
//                      (retimeAdvice): moved through the world into its vehicle_lidar frame
//                      (vehicle_lidar_to_world of both samples) and shifted along the trajectory
//                      by its time after the feeding sample (linear interpolation, see below).
//                      Samples whose advice failed to parse, and samples without usable guidance
//                      (the cooperative fallbacks), plan with constant velocity and are counted.
//
// Bits per second: total bits of the guidance messages actually produced (their ROS
// serialisation, model::guidanceSerializedBytes) over the evaluated vehicle time (vehicle frames
// / vehicle_hz); BandwidthMeter's nominal figure (mean message bytes at vehicle_hz / ratio) is
// given beside it. infra-advice counts the UTF-8 bytes of the generated text the same way.
#pragma once

#include <array>
#include <cstddef>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/model/ego_model.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/model/infra_model.h"

namespace dh_vlm
{
namespace evaluation
{
enum class Mode
{
  kCooperative = 0,
  kEgoOnly = 1,
  kInfraAdvice = 2,
  kConstantVelocity = 3
};
constexpr int kNumModes = 4;
// "cooperative", "ego-only", "infra-advice", "constant-velocity".
const char* modeName(Mode mode);
// "all" or a comma list of mode names (each once); the result in enum order (the table's rows).
// Throws dh_vlm::Error naming "evaluation mode" for an unknown or repeated name or an empty list.
std::vector<Mode> parseModes(const std::string& text);
// f32 | f16 | int8, or model::parseEncoding's float32 | float16 | int8; error naming "guidance encoding".
model::GuidanceEncoding parseEncodingFlag(const std::string& text);

// Constant-velocity plan of a sample (dataset/planning_metrics.h).
using dataset::constantVelocityPlan;

// ---------------------------------------------------------------- the schedule of a sequence
enum class GuidanceUse
{
  kGuidance = 0,     // the slot's sweep produced guidance, young enough
  kNoSweep = 1,      // no scheduled sweep at or before the sample's infrastructure sweep
  kSweepUnused = 2,  // the scheduled sweep fed no sample (training::guidanceInputs): no guidance
  kTooOld = 3,       // slot.age_s > max_guidance_age_s
};
const char* guidanceUseName(GuidanceUse use);

struct SequenceSchedule
{
  std::map<int, std::size_t> inputs;         // scheduled sweep -> sample feeding it (guidanceInputs)
  std::vector<dataset::GuidanceSlot> slots;  // per sample
  std::vector<GuidanceUse> use;              // per sample
};
// Throws dh_vlm::Error naming "ratio" or "max_guidance_age_s" for ratio < 1 or a negative or
// non-finite age limit. A slot whose feeding sample comes after the sample itself (never with
// monotone infrastructure indices) is kSweepUnused: guidance is never taken from the future.
SequenceSchedule scheduleSequence(const std::vector<dataset::Sample>& samples, const dataset::SequenceInfo& sequence,
                                  int ratio, double max_guidance_age_s);

// ---------------------------------------------------------------- advice re-expressed for a later sample
// advice: the advised waypoints, point i at (i + 1) dt after the feeding sample's stamp, in its
// vehicle_lidar frame (the trajectory starts at its origin at time 0). Returns `steps` points
// at shift_s + (k + 1) step_s on that trajectory (linear interpolation between neighbouring
// points; past the last point, the last segment's velocity continues), moved into the target's
// vehicle_lidar frame: p_target = target_to_world^-1 source_to_world p (z = 0 in the source
// frame, the result's x, y). Throws dh_vlm::Error for fewer than 2 points, dt <= 0 or shift_s < 0.
std::vector<Eigen::Vector2d> retimeAdvice(const std::vector<Eigen::Vector2d>& advice, double dt,
                                          const Eigen::Isometry3d& source_to_world,
                                          const Eigen::Isometry3d& target_to_world, double shift_s,
                                          int steps = dataset::kFutureSteps, double step_s = dataset::kStepSeconds);

// ---------------------------------------------------------------- bandwidth and latency
struct BandwidthSummary
{
  std::size_t messages = 0;
  std::size_t bytes = 0;           // all messages
  std::size_t vehicle_frames = 0;  // the evaluated vehicle time, in frames
  double seconds = 0.0;            // vehicle_frames / vehicle_hz
  double bits_per_second = 0.0;    // 8 bytes / seconds (the headline)
  double bytes_per_second = 0.0;   // bytes / seconds (what the paper's "BPS" figures are)
  double mean_message_bytes = 0.0;
  double nominal_bits_per_second = 0.0;  // BandwidthMeter: mean bytes at vehicle_hz / ratio, x 8
};
// Throws dh_vlm::Error naming "vehicle_hz" or "ratio" for a non-positive value.
BandwidthSummary summarizeBandwidth(const std::vector<std::size_t>& message_bytes, std::size_t vehicle_frames,
                                    double vehicle_hz, int ratio);

struct LatencyStats
{
  std::size_t count = 0;
  double median_ms = 0.0;  // the middle value, the mean of the two middle ones for an even count
  double p90_ms = 0.0;     // nearest rank: the ceil(0.9 n)-th smallest
  double mean_ms = 0.0;
};
LatencyStats latencyStats(std::vector<double> ms);  // all zero for an empty list

// ---------------------------------------------------------------- activation maps
// The activation grid of an ego model as a dataset::BevGridConfig (same cell convention).
dataset::BevGridConfig activationGrid(const model::ActivationConfig& config);
// Agents labelled by the roadside only (seen_by == kSeenByInfrastructure) whose centre lies in the grid.
std::vector<dataset::GtAgent> roadsideOnlyAgents(const dataset::Sample& sample, const dataset::BevGridConfig& grid);

struct ActivationMass
{
  std::size_t cells = 0;  // grid cells the roadside-only agents occupy (rasterizeOccupancy)
  double share = 0.0;     // sum of sigmoid on those cells / sum over the grid
  double mean_on = 0.0;   // mean sigmoid on those cells
  double mean_off = 0.0;  // mean sigmoid on the other cells
};
// probabilities [cellsY, cellsX] (sigmoid of the logits), agents in vehicle_lidar.
ActivationMass activationMass(const torch::Tensor& probabilities, const std::vector<dataset::GtAgent>& agents,
                              const dataset::BevGridConfig& grid);

// The sample picked for the figure (cooperative frames only) and its two maps.
struct ActivationExample
{
  bool found = false;
  dataset::Sample sample;
  torch::Tensor ego_only;     // sigmoid [cellsY, cellsX]
  torch::Tensor cooperative;  // sigmoid [cellsY, cellsX]
  std::size_t roadside_only_agents = 0;
  ActivationMass mass_ego_only, mass_cooperative;
};

// ---------------------------------------------------------------- the evaluator
struct EvaluatorOptions
{
  std::vector<Mode> modes = {Mode::kCooperative, Mode::kEgoOnly, Mode::kInfraAdvice, Mode::kConstantVelocity};
  int ratio = 5;
  model::GuidanceEncoding encoding = model::GuidanceEncoding::Float32;
  double max_guidance_age_s = 0.5;
  double vehicle_hz = 10.0;
  dataset::CollisionConfig collision;
  int advice_max_tokens = 0;  // 0: the infrastructure config's advice_max_tokens
  // Keep the activation example (and the mass over every cooperative frame with a roadside-only
  // agent in the grid); costs one ego-only activation head per cooperative frame.
  bool track_activation = false;
  // Keep every frame's scores (ModeResult::frame_log), for per-frame diagnosis.
  bool keep_frames = false;
};

// One evaluated frame of one mode (EvaluatorOptions::keep_frames).
struct FrameRecord
{
  std::string sequence_id, vehicle_frame, family;
  bool guided = false;  // cooperative: planned on guidance; infra-advice: on parsed advice
  // Agents at the vehicle stamp that only the roadside labelled (seen_by == kSeenByInfrastructure).
  std::size_t roadside_only = 0;
  dataset::FrameScore score;
  // The agent of the first counted collision under each protocol ("" / kUnknown / 0: none),
  // with its labels at the vehicle stamp when it is labelled then (seen_by 0 otherwise).
  std::array<std::string, dataset::kNumProtocols> hit_track;
  std::array<data::ObjectClass, dataset::kNumProtocols> hit_type{};
  std::array<std::uint8_t, dataset::kNumProtocols> hit_seen_by{};
};

struct ModeResult
{
  Mode mode = Mode::kConstantVelocity;
  dataset::PlanningMetrics metrics;
  std::size_t frames = 0;
  // cooperative: frames planned on guidance, and the fallbacks to ego-only by reason
  // (GuidanceUse, plus "rejected" for guidance the ego refused to decode);
  // infra-advice: frames planned on advice, fallbacks to constant velocity by reason
  // (GuidanceUse, plus "parse_failed").
  std::size_t guided_frames = 0;
  std::map<std::string, std::size_t> fallbacks;
  BandwidthSummary bandwidth;          // cooperative: guidance messages; infra-advice: advice text
  std::vector<FrameRecord> frame_log;  // EvaluatorOptions::keep_frames
  explicit ModeResult(Mode m, const dataset::CollisionConfig& c) : mode(m), metrics(c) {}
};

// The frame log as CSV: a header, then a row per record of each mode (mode, sequence, frame,
// family, guided, roadside_only, l2_1s..l2_5s in m (empty: not counted), then per protocol
// col_1s..col_5s (1 collision, 0 none, x the true trajectory collides too, empty: not counted)
// and the first hit's track, class and seen_by).
std::string frameLogCsv(const std::vector<ModeResult>& modes);

struct EvaluationReport
{
  std::vector<ModeResult> modes;  // in EvaluatorOptions::modes order
  std::size_t sequences = 0;
  std::size_t samples = 0;
  // Guidance of the scheduled sweeps (cooperative), advice (infra-advice).
  std::size_t guidance_messages = 0;
  std::map<std::string, std::size_t> rejections;  // rejectionName -> count
  std::size_t advice_generated = 0;
  std::size_t advice_parse_failures = 0;
  std::vector<std::string> advice_errors;       // the first few parser messages
  std::map<std::string, LatencyStats> latency;  // stage name -> stats (ms per frame)
  ActivationExample activation;
  // Mean over cooperative frames with roadside-only agents in the grid (track_activation).
  std::size_t activation_frames = 0;
  ActivationMass activation_mean_ego_only, activation_mean_cooperative;
};

class PlanningEvaluator
{
public:
  // infra / ego may be null when no chosen mode needs them (errors naming "infrastructure model" /
  // "ego model" otherwise; "evaluation mode", "ratio", "max_guidance_age_s" for bad options).
  // Both need their inference plans (buildPlan). For cooperative mode the ego must accept the
  // infrastructure's guidance: equal width and M, and its recorded guidance fingerprint that of
  // `infra` (an error naming both otherwise).
  PlanningEvaluator(EvaluatorOptions options, const model::InfraModel* infra, const model::EgoModel* ego);

  // One sequence's samples in vehicle-frame order (all of one sequence_id).
  void addSequence(const std::vector<dataset::Sample>& samples, const dataset::SequenceInfo& sequence);

  EvaluationReport report() const;

private:
  struct SweepResult;
  ModeResult* result(Mode mode);
  // The steps of addSequence. The infrastructure side: the roadside model on every scheduled
  // sweep that a sample feeds, in sweep order, with the guidance it sends (cooperative) and the
  // advice it writes (infra-advice).
  std::map<int, SweepResult> runInfrastructure(const std::vector<dataset::Sample>& samples,
                                               const dataset::SequenceInfo& sequence, const SequenceSchedule& schedule);
  // Encodes, signs and verifies one sweep's z_inf as on the link.
  void sendGuidance(const torch::Tensor& z_inf, double sweep_stamp, SweepResult& sweep);
  // Generates and parses one sweep's advice; `where` names the feeding sample in parser errors.
  void generateAdvice(const model::InfraStep& step, nn::RunState& state, const std::string& where, SweepResult& sweep);
  // The vehicle side of one sample: ego-only and cooperative plans (sweep: the guidance the
  // sample's slot gives, null when it has none).
  void planEgoModes(const dataset::Sample& s, GuidanceUse use, const SweepResult* sweep, nn::RunState& ego_state,
                    const dataset::BevGridConfig& grid);
  // The activation mass on a guided frame's roadside-only agents (`hidden`), ego-only against
  // cooperative (logits [1, cy, cx]), and the frame with the most of them.
  void trackActivation(const dataset::Sample& s, const std::vector<dataset::GtAgent>& hidden,
                       const dataset::BevGridConfig& grid, const torch::Tensor& ego_only,
                       const torch::Tensor& cooperative);
  // infra-advice on sample i: the advice of its scheduled sweep re-expressed for it, or constant velocity.
  void planInfraAdvice(const std::vector<dataset::Sample>& samples, std::size_t i, const SequenceSchedule& schedule,
                       const SweepResult* sweep);
  // Scores one plan of `r`'s mode into its metrics (and its frame log).
  void score(ModeResult& r, const dataset::Sample& s, const std::vector<Eigen::Vector2d>& planned, bool guided);
  void timed(const std::string& stage, double ms);

  EvaluatorOptions options_;
  const model::InfraModel* infra_;
  const model::EgoModel* ego_;
  // Guidance is signed and verified as on the link (HMAC-SHA256 with an evaluation-only key,
  // the receiver's GuidanceVerifier with its replay window, reset per sequence), so that the
  // bytes counted are those of authenticated messages and a refusal is the deployed one.
  model::GuidanceKey key_;
  std::unique_ptr<model::GuidanceVerifier> verifier_;
  bool want_[kNumModes] = {false, false, false, false};
  std::vector<ModeResult> results_;
  std::size_t sequences_ = 0, samples_ = 0;
  std::vector<std::size_t> guidance_bytes_, advice_bytes_;
  std::size_t guidance_messages_ = 0;
  std::map<std::string, std::size_t> rejections_;
  std::size_t advice_generated_ = 0, advice_failures_ = 0;
  std::vector<std::string> advice_errors_;
  std::map<std::string, std::vector<double>> latency_;
  ActivationExample activation_;
  std::size_t activation_frames_ = 0;
  ActivationMass activation_sum_ego_, activation_sum_coop_;
  uint32_t message_sequence_ = 0;
};

}  // namespace evaluation
}  // namespace dh_vlm
