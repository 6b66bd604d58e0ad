// ROS wrapper of the infrastructure model (model::InfraModel), behind the dh_vlm/InfraVlm
// nodelet. Built from (nh, private nh); parameters read once here (config/cooperative.yaml,
// namespace infra_vlm; a missing one is a start-up error naming it).
//
// Inputs: ~fused_queries (dh_vlm/PerceptionQueries from QueryFusion: vehicle_lidar at the
// vehicle stamp, infrastructure_stamp = the fused infrastructure sweep),
// ~infrastructure_queries (the roadside Perception's output, only counted: one per sweep),
// ~command
// (dh_vlm/DrivingCommand: the vehicle's route command, which the vehicle shares with its
// queries; in a converted bag /vehicle/command), and tf2.
//
// Schedule: SweepSchedule counts the infrastructure sweeps on ~infrastructure_queries from
// start-up (a stamp going backwards, a bag loop, restarts the count and the temporal window),
// and the model runs on the fused queries of sweep index % ratio == 0, the rule of
// dataset::scheduledGuidance (1 in 5 sweeps, 2 Hz for 10 Hz sweeps). The sweeps are counted
// where they are produced, not on the fused output, because fusion loses some (the first
// sweeps, before the vehicle's tf exists), which would shift the count; a fused message of a
// sweep not counted is skipped and counted (unknown_sweep). The temporal window is keyed by the sweep index itself,
// as training and evaluate_planning key it (ages 0, 5, 10, ... at 5:1; the shipped model's
// temporal.max_age is 20, so k = 5 scheduled sweeps fit); a dropped sweep (missing tf, model
// busy) leaves a gap of ages, not a shifted slot.
//
// Scene (as training::infraScene builds it): the fused agents and lanes; the command that
// applied at the vehicle stamp (CommandHistory; STRAIGHT and counted when none within
// command_max_age); the ego state from the queries' sensor_velocity and the vehicle_lidar
// pose in fixed_frame at consecutive stamps (EgoStateEstimator; fused queries whose
// sensor_velocity_known is false, the vehicle's first sweep, give speed 0 and acceleration 0 and
// are no base for the next acceleration difference: counted as ego_state_unknown, the guidance
// still goes out, the roadside view does not depend on the ego's speed); the ego grounding: the
// vehicle_lidar origin and heading at the vehicle stamp in infrastructure_lidar at the
// infrastructure stamp, from tf2 (frame skipped and counted as missing_tf without it).
//
// Work: the scheduled messages go to a LatestWorker (the model never runs in the manager's
// callback queue; an input still pending when the next arrives is dropped and counted). Per
// run: InfraModel::step -> encodeGuidance (encoding, HMAC-SHA256 with the key of
// guidance_key_file) -> ~guidance (dh_vlm/LatentGuidance,
// header.stamp = publication time, source_stamp = the infrastructure sweep stamp, sequence
// counting from 1), then, when advice is on, on every advice_every-th guidance (generation continues the
// step's KV cache on the same worker, so it delays the next sweep), InfraModel::advise -> ~advice (dh_vlm/InfraAdvice,
// waypoints in vehicle_lidar at the vehicle stamp, as the model writes them) and
// ~advice_markers (the text above the ego and the suggested waypoints as a line, for rviz).
// Diagnostics (diagnostic_updater, 1 Hz): guidance rate, latency from the infrastructure stamp
// to publication (p50/p90/p99), model time, drops and every skip counter.
//
// Not lazy, on purpose: InfraVlm subscribes at start-up whoever listens. Its sweep count (the
// schedule, and the sweep indices that key the temporal window) runs from start-up, and the
// temporal window needs the earlier scheduled sweeps: a model started only when a vehicle
// subscribes would send its first guidance without its temporal context and on a count that
// depends on when that happened. And its output is a broadcast: on a roadside unit the radio
// sends it to vehicles that are no subscribers of this ROS master (V2xChannel, lazy itself,
// stands in for the radio here).
#pragma once

#include "dh_vlm/cooperative/ego_state.h"
#include "dh_vlm/cooperative/latest_worker.h"
#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/model/infra_model.h"
#include "dh_vlm/ros/model_nodelet_base.h"

#include <dh_vlm/PerceptionQueries.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
struct InfraVlmCounters
{
  long sweeps = 0;             // infrastructure sweeps counted
  long messages = 0;           // fused messages received
  long unknown_sweep = 0;      // fused messages of sweeps not counted
  long bad_messages = 0;       // failed validation
  long scheduled = 0;          // sweeps with index % ratio == 0
  long dropped = 0;            // scheduled inputs replaced before the worker took them
  long missing_tf = 0;         // no grounding transform
  long missing_command = 0;    // planned with STRAIGHT
  long ego_state_unknown = 0;  // fused queries without the vehicle's speed (its first sweep)
  long restarts = 0;           // time went backwards
  long missed_sweeps = 0;      // sweeps the schedule counted as lost before this nodelet (stamp gaps)
  long model_errors = 0;
  long guidance = 0;  // published
  long advice = 0;
  long advice_unparsed = 0;
};

class InfraVlmRos : public ModelNodeletBase
{
public:
  InfraVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~InfraVlmRos() override;

  InfraVlmCounters counters() const;

private:
  struct Job
  {
    dh_vlm::PerceptionQueries::ConstPtr msg;
    cooperative::SweepSchedule::Tick tick;
  };
  // ~sweep_period (optional, default 0.1 s, >= 0): the schedule's sweep period.
  double sweepPeriodParam() const;
  void onFused(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  void onSweep(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  // The worker's steps, per scheduled sweep: the scene (nullopt: skipped, counted), the step,
  // the guidance (returns its sequence), the advice when due.
  void run(Job& job);
  std::optional<model::SceneInput> scene(const dh_vlm::PerceptionQueries& msg);
  std::optional<model::EgoGrounding> grounding(const std_msgs::Header& vehicle, const ros::Time& infrastructure);
  uint32_t publishGuidance(const model::InfraStep& step, const ros::Time& infrastructure_stamp);
  bool adviceDue(uint32_t sequence) const;
  void publishAdvice(const model::InfraStep& step, const std_msgs::Header& vehicle,
                     const ros::Time& infrastructure_stamp, uint32_t sequence);
  void count(long InfraVlmCounters::*field);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) override;

  // Parameters.
  std::string model_folder_;
  std::string fixed_frame_, infrastructure_frame_;
  int ratio_ = 5;
  model::GuidanceEncoding encoding_ = model::GuidanceEncoding::Float16;
  double tf_timeout_s_ = 0.05;
  bool advice_ = true;
  int advice_max_tokens_ = 0;
  int advice_every_ = 4;

  std::unique_ptr<model::InfraModel> model_;
  std::string fingerprint_;
  model::GuidanceKey key_;                       // guidance_key_file (ros/guidance_params.h)
  std::optional<nn::RunState> state_;            // worker thread only
  std::optional<model::TemporalWindow> window_;  // worker thread only
  cooperative::EgoStateEstimator ego_state_;     // worker thread only
  cooperative::SweepSchedule schedule_;          // callback only
  uint32_t sequence_ = 0;                        // worker thread only

  tf2_ros::Buffer buffer_;
  tf2_ros::TransformListener listener_;
  ros::Subscriber fused_sub_, sweep_sub_;
  std::map<ros::Time, cooperative::SweepSchedule::Tick> ticks_;  // by sweep stamp, guarded by mutex_
  ros::Publisher guidance_pub_, advice_pub_, advice_markers_pub_;
  cooperative::StreamStats guidance_stats_;
  cooperative::StreamStats model_ms_;  // "latency" = model wall time (s)

  mutable std::mutex mutex_;  // counters_
  InfraVlmCounters counters_;
  std::unique_ptr<cooperative::LatestWorker<Job>> worker_;  // last: stopped first
};

}  // namespace rosglue
}  // namespace dh_vlm
