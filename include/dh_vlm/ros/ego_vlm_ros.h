// ROS wrapper of the ego model (model::EgoModel), behind the dh_vlm/EgoVlm nodelet. Built from
// (nh, private nh); parameters read once here (config/cooperative.yaml, namespace ego_vlm).
//
// Inputs: ~queries (the vehicle's own dh_vlm/PerceptionQueries, vehicle_lidar at the sweep
// stamp), ~guidance (dh_vlm/LatentGuidance as received over V2X), ~command
// (dh_vlm/DrivingCommand), tf2 (the vehicle_lidar pose in fixed_frame for the yaw rate).
//
// Guidance acceptance lives in one place, cooperative::GuidanceGate: each message is verified
// on arrival (HMAC-SHA256 tag with the key of guidance_key_file, fingerprint and layers the ego
// model was trained with, size, encoding, values, replay window: ros/guidance_params.h) and
// kept; a frame uses the freshest accepted one with source_stamp <= the sweep stamp and age
// (sweep stamp - source_stamp) <= max_guidance_age. A guidance that describes a later instant
// than the frame is never used for it.
//
// Per vehicle sweep, on a LatestWorker thread (the newest pending sweep only; a replaced one
// is dropped and counted): scene (own agents and lanes, the command that applied at the stamp,
// the ego state: speed from sensor_velocity, acceleration and yaw rate by backward differences,
// EgoStateEstimator) -> pass 1 -> GuidanceGate::select -> cooperative: IDLE + pass 2 + heads,
// ego-only: the pass-1 heads. Outputs: ~planning_latent (dh_vlm/PlanningLatent: the planning
// state the planner head reads, mode, fallback reason, guidance age and sequence, ego speed)
// and ~activation_map (nav_msgs/OccupancyGrid in vehicle_lidar at the sweep stamp:
// 100 * sigmoid(logit) per cell, rounded; origin and resolution of the model's activation head).
// Diagnostics: planning rate, latency sweep stamp -> publication (p50/p90/p99), model time,
// drops, mode share, guidance rejections by reason, ego-only frames by reason.
#pragma once

#include "dh_vlm/cooperative/ego_state.h"
#include "dh_vlm/cooperative/guidance_gate.h"
#include "dh_vlm/cooperative/latest_worker.h"
#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/model/ego_model.h"

#include <dh_vlm/DrivingCommand.h>
#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/PerceptionQueries.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
struct EgoVlmCounters
{
  long messages = 0;
  long bad_messages = 0;
  long dropped = 0;
  long missing_pose = 0;
  long missing_command = 0;
  long model_errors = 0;
  long published = 0;
  long cooperative = 0;
};

class EgoVlmRos
{
public:
  EgoVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~EgoVlmRos();
  EgoVlmRos(const EgoVlmRos&) = delete;
  EgoVlmRos& operator=(const EgoVlmRos&) = delete;

  EgoVlmCounters counters() const;
  cooperative::GuidanceGateCounters guidanceCounters() const
  {
    return gate_->counters();
  }

private:
  void onQueries(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  void onGuidance(const dh_vlm::LatentGuidance::ConstPtr& msg);
  void onCommand(const dh_vlm::DrivingCommand::ConstPtr& msg);
  void run(dh_vlm::PerceptionQueries::ConstPtr& msg);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);

  ros::NodeHandle nh_, pnh_;
  std::string model_folder_;
  std::string fixed_frame_;
  double tf_timeout_s_ = 0.02;

  std::unique_ptr<model::EgoModel> model_;
  std::optional<nn::RunState> state_;         // worker thread only
  cooperative::EgoStateEstimator ego_state_;  // worker thread only
  cooperative::CommandHistory commands_;
  std::unique_ptr<cooperative::GuidanceGate> gate_;

  tf2_ros::Buffer buffer_;
  tf2_ros::TransformListener listener_;
  ros::Subscriber queries_sub_, guidance_sub_, command_sub_;
  ros::Publisher latent_pub_, activation_pub_;
  diagnostic_updater::Updater updater_;
  ros::Timer diag_timer_;
  cooperative::StreamStats plan_stats_;
  cooperative::StreamStats model_time_;

  mutable std::mutex mutex_;
  EgoVlmCounters counters_;
  std::unique_ptr<cooperative::LatestWorker<dh_vlm::PerceptionQueries::ConstPtr>> worker_;  // last
};

}  // namespace rosglue
}  // namespace dh_vlm
