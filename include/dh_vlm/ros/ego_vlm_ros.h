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
//
// First-sweep rule: a sweep whose ego speed is unknown (PerceptionQueries.sensor_velocity_known
// false: the first vehicle sweep of a stream, which has no earlier pose to difference) is not
// planned: no PlanningLatent, so the Planner publishes no trajectory for it. Planning it with
// speed 0 made the first plan of a real bag fail the safety check (28 m/s^2 to reach the driven
// speed); it is counted as "not planned: ego_state_unknown". Its heading still feeds the yaw
// rate, its zero speed never an acceleration difference (EgoStateEstimator).
//
// Lazy: ~queries is subscribed only while ~planning_latent or ~activation_map has a subscriber
// (nothing else uses the model's work); ~guidance and ~command are cheap and kept subscribed,
// so the first frame after a (re)connect can be cooperative. A disconnect resets the ego
// state (the next sweep does not difference across the gap).
// Diagnostics: planning rate, latency sweep stamp -> publication (p50/p90/p99), model time,
// drops, mode share, sweeps not planned by reason, guidance rejections by reason, ego-only
// frames by reason.
#pragma once

#include "dh_vlm/cooperative/ego_state.h"
#include "dh_vlm/cooperative/guidance_gate.h"
#include "dh_vlm/cooperative/latest_worker.h"
#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/model/ego_model.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/model_nodelet_base.h"

#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/PerceptionQueries.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <atomic>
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
  long ego_state_unknown = 0;  // sweeps not planned: sensor velocity unknown (first-sweep rule)
  long model_errors = 0;
  long published = 0;
  long cooperative = 0;
};

class EgoVlmRos : public ModelNodeletBase
{
public:
  EgoVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~EgoVlmRos() override;

  EgoVlmCounters counters() const;
  cooperative::GuidanceGateCounters guidanceCounters() const
  {
    return gate_->counters();
  }

private:
  void onQueries(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  void onGuidance(const dh_vlm::LatentGuidance::ConstPtr& msg);
  // The worker's steps, per sweep: the scene (nullopt: not planned, counted), the model, the
  // outputs.
  void run(dh_vlm::PerceptionQueries::ConstPtr& msg);
  std::optional<model::SceneInput> scene(const dh_vlm::PerceptionQueries& msg);
  std::optional<Eigen::Isometry3d> sensorPose(const std_msgs::Header& header);
  model::EgoOutput plan(const model::SceneInput& scene, double stamp, cooperative::GuidanceSelection& selection);
  void publish(const std_msgs::Header& header, const model::EgoOutput& out,
               const cooperative::GuidanceSelection& selection, double ego_speed);
  void count(long EgoVlmCounters::*field);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) override;

  std::string model_folder_;
  std::string fixed_frame_;
  double tf_timeout_s_ = 0.02;

  std::unique_ptr<model::EgoModel> model_;
  std::optional<nn::RunState> state_;         // worker thread only
  cooperative::EgoStateEstimator ego_state_;  // worker thread only
  std::atomic<bool> reset_ego_state_{false};  // set on a lazy disconnect, read by the worker
  std::unique_ptr<cooperative::GuidanceGate> gate_;

  tf2_ros::Buffer buffer_;
  tf2_ros::TransformListener listener_;
  ros::Subscriber queries_sub_, guidance_sub_;
  ros::Publisher latent_pub_, activation_pub_;
  cooperative::StreamStats plan_stats_;
  cooperative::StreamStats model_time_;

  mutable std::mutex mutex_;
  EgoVlmCounters counters_;
  std::unique_ptr<cooperative::LatestWorker<dh_vlm::PerceptionQueries::ConstPtr>> worker_;  // last
};

}  // namespace rosglue
}  // namespace dh_vlm
