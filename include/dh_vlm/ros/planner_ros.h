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
// fallback as cooperative::planTrajectory decides, plan_kind and the lead; model_waypoints, safety outcome and reason,
// mode and guidance age), ~path (nav_msgs/Path of the same waypoints, origin first) and ~markers (the trajectory as a
// line strip, green cooperative / blue ego-only / red fallback, and a text with mode,
// guidance age and safety outcome above the ego).
// EgoVlm publishes no latent for a sweep whose ego speed is unknown (its first-sweep rule), so
// such a sweep gets no trajectory either.
// Lazy: ~planning_latent and ~queries are subscribed only while ~trajectory, ~path or ~markers
// has a subscriber (the plan has no other use); with EgoVlm lazy too, nothing upstream of an
// unwatched planner runs its model.
// Diagnostics: rate, latency sweep stamp -> publication, fallbacks by issue, mode share.
#pragma once

#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/cooperative/planner_head_file.h"
#include "dh_vlm/cooperative/safety_check.h"
#include "dh_vlm/cooperative/speed_profile.h"
#include "dh_vlm/ros/model_nodelet_base.h"

#include <dh_vlm/PerceptionQueries.h>
#include <dh_vlm/PlanningLatent.h>
#include <dh_vlm/Trajectory.h>
#include <message_filters/subscriber.h>
#include <message_filters/time_synchronizer.h>
#include <ros/ros.h>

#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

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

class PlannerRos : public ModelNodeletBase
{
public:
  PlannerRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~PlannerRos() override;

  PlannerCounters counters() const;

private:
  // The model's plan and the obstacles of one sweep.
  struct Inputs
  {
    std::vector<Eigen::Vector2d> planned;
    std::vector<cooperative::Obstacle> obstacles;
  };
  // One paired sweep: inputs (nullopt: a bad message, counted) -> speed limit, safety check and fallback ->
  // trajectory, path, markers -> counters.
  void onPair(const dh_vlm::PlanningLatent::ConstPtr& latent, const dh_vlm::PerceptionQueries::ConstPtr& queries);
  std::optional<Inputs> inputs(const dh_vlm::PlanningLatent& latent, const dh_vlm::PerceptionQueries& queries);
  dh_vlm::Trajectory checkedTrajectory(const dh_vlm::PlanningLatent& latent, const Inputs& in,
                                       cooperative::PlanDecision& plan);
  void publish(const dh_vlm::PlanningLatent& latent, const dh_vlm::Trajectory::ConstPtr& trajectory);
  void countPlan(const dh_vlm::PlanningLatent& latent, const dh_vlm::Trajectory& trajectory,
                 const cooperative::PlanDecision& plan);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) override;

  std::unique_ptr<cooperative::PlannerHeadFile> head_;
  cooperative::SafetyConfig safety_;
  cooperative::SpeedLimitConfig speed_limit_;
  double min_score_ = 0.0;

  message_filters::Subscriber<dh_vlm::PlanningLatent> latent_sub_;
  message_filters::Subscriber<dh_vlm::PerceptionQueries> queries_sub_;
  std::unique_ptr<message_filters::TimeSynchronizer<dh_vlm::PlanningLatent, dh_vlm::PerceptionQueries>> sync_;
  ros::Publisher trajectory_pub_, path_pub_, markers_pub_;
  cooperative::StreamStats stats_;

  mutable std::mutex mutex_;
  PlannerCounters counters_;
};

}  // namespace rosglue
}  // namespace dh_vlm
