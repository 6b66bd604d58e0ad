// ROS wrapper of the planner (the ego model's planner head + cooperative::checkTrajectory),
// behind the dh_vlm/Planner nodelet. Built from (nh, private nh); parameters read once here
// (config/cooperative.yaml, namespace planner).
//
// Design: EgoVlm publishes the planning state (PlanningLatent) rather than waypoints, and the
// Planner runs the trajectory head on it with the same ego model folder's planner weights
// (cooperative::PlannerHeadFile: dhvlm.yaml + the planner.* tensors of heads.safetensors, no
// backbone), as issue 14 draws it: PlanningLatent -> trajectory head -> safety check. The
// `model` parameter must name the same folder as EgoVlm's (a latent of another width is
// rejected and counted).
//
// Inputs, paired by exact stamp (message_filters::TimeSynchronizer): ~planning_latent and
// ~queries (the vehicle's PerceptionQueries of the same sweep: the perceived boxes, moved at
// their over-ground velocity = agent velocity + sensor_velocity, for the collision check;
// agents below min_score are ignored). Outputs: ~trajectory (dh_vlm/Trajectory in
// vehicle_lidar at the sweep stamp: the model's waypoints, the speed-limited ones or the braking
// fallback as cooperative::planTrajectory decides, plan_kind and the lead; model_waypoints, safety outcome and reason, mode and guidance age),
// ~path (nav_msgs/Path of the same waypoints, origin first) and ~markers (the trajectory as a
// line strip, green cooperative / blue ego-only / red fallback, and a text with mode,
// guidance age and safety outcome above the ego).
// Diagnostics: rate, latency sweep stamp -> publication, fallbacks by issue, mode share.
#pragma once

#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/cooperative/planner_head_file.h"
#include "dh_vlm/cooperative/safety_check.h"
#include "dh_vlm/cooperative/speed_profile.h"

#include <dh_vlm/PerceptionQueries.h>
#include <dh_vlm/PlanningLatent.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <message_filters/subscriber.h>
#include <message_filters/time_synchronizer.h>
#include <ros/ros.h>

#include <map>
#include <memory>
#include <mutex>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
struct PlannerCounters
{
  long planned = 0;
  long cooperative = 0;
  long bad_messages = 0;
  long speed_limited = 0;
  long fallbacks = 0;
  long fallback_unsafe = 0;
  std::map<std::string, long> issues;  // by safetyIssueName
};

class PlannerRos
{
public:
  PlannerRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  PlannerRos(const PlannerRos&) = delete;
  PlannerRos& operator=(const PlannerRos&) = delete;

  PlannerCounters counters() const;

private:
  void onPair(const dh_vlm::PlanningLatent::ConstPtr& latent, const dh_vlm::PerceptionQueries::ConstPtr& queries);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);

  ros::NodeHandle nh_, pnh_;
  std::unique_ptr<cooperative::PlannerHeadFile> head_;
  cooperative::SafetyConfig safety_;
  cooperative::SpeedLimitConfig speed_limit_;
  double min_score_ = 0.0;

  message_filters::Subscriber<dh_vlm::PlanningLatent> latent_sub_;
  message_filters::Subscriber<dh_vlm::PerceptionQueries> queries_sub_;
  std::unique_ptr<message_filters::TimeSynchronizer<dh_vlm::PlanningLatent, dh_vlm::PerceptionQueries>> sync_;
  ros::Publisher trajectory_pub_, path_pub_, markers_pub_;
  diagnostic_updater::Updater updater_;
  ros::Timer diag_timer_;
  cooperative::StreamStats stats_;

  mutable std::mutex mutex_;
  PlannerCounters counters_;
};

}  // namespace rosglue
}  // namespace dh_vlm
