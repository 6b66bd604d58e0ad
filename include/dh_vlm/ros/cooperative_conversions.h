// Core results of the cooperative models -> their ROS messages, and the perceived boxes -> the
// safety check's obstacles: what InfraVlmRos, EgoVlmRos and PlannerRos publish, built here rather
// than in their callbacks (the wrappers keep the scheduling, the counting and the publishing).
// The driving command conversion is in cooperative_guidance.h, the guidance and query ones in
// conversions.h.
#pragma once

#include "dh_vlm/cooperative/guidance_gate.h"
#include "dh_vlm/cooperative/safety_check.h"
#include "dh_vlm/cooperative/speed_profile.h"
#include "dh_vlm/model/activation_head.h"
#include "dh_vlm/model/infra_model.h"
#include "dh_vlm/model/scene_prompt.h"
#include "dh_vlm/ros/conversions.h"

#include <dh_vlm/InfraAdvice.h>
#include <dh_vlm/PlanningLatent.h>
#include <dh_vlm/Trajectory.h>
#include <nav_msgs/OccupancyGrid.h>
#include <nav_msgs/Path.h>
#include <visualization_msgs/MarkerArray.h>

#include <Eigen/Geometry>

#include <string>
#include <vector>

namespace dh_vlm
{
namespace rosglue
{
// EgoVlm's output: the planning state [.., dim] as one token, the mode (cooperative when the
// selection has a choice), the fallback reason, the guidance age (-1 ego-only) and sequence.
dh_vlm::PlanningLatent toPlanningLatentMsg(const std_msgs::Header& header, const torch::Tensor& planning_state,
                                           const cooperative::GuidanceSelection& selection, double ego_speed);

// The activation head's logits [1, cellsY, cellsX] (row-major by y, as OccupancyGrid) as an
// occupancy grid of 100 * sigmoid(logit) per cell, rounded, on the head's grid in header's frame.
nav_msgs::OccupancyGrid toActivationGridMsg(const std_msgs::Header& header, const model::ActivationConfig& grid,
                                            const torch::Tensor& logits);

// The ego grounding of the infrastructure prompt: the vehicle_lidar origin and heading in
// infrastructure_lidar, from that transform.
model::EgoGrounding egoGroundingFromTransform(const Eigen::Isometry3d& vehicle_to_infrastructure);

// InfraVlm's advice: header = the vehicle's (stamp and frame of the waypoints), the fused
// infrastructure sweep's stamp, the guidance sequence it follows; the parsed text and waypoints,
// or the raw text and the parse error.
dh_vlm::InfraAdvice toInfraAdviceMsg(const std_msgs::Header& header, const ros::Time& source_stamp, uint32_t sequence,
                                     const model::InfraAdviceOutput& advice);
// The advice for rviz: its text above the ego and the suggested waypoints as a line from the
// ego (deleted when there are none).
visualization_msgs::MarkerArray toAdviceMarkers(const dh_vlm::InfraAdvice& advice);

// The perceived boxes the safety check avoids: agents with score >= min_score, moving at their
// over-ground velocity (agent velocity, relative to the sensor, + sensor_velocity).
std::vector<cooperative::Obstacle> obstaclesFromQueries(const PerceptionQueriesData& queries, double min_score);

// The planner's trajectory for a latent: what `plan` drives (the model's waypoints, the
// speed-limited ones or the braking fallback) with its headings and kind, `planned` (the
// model's), the latent's mode and guidance, the safety outcome of the model's waypoints (with
// the speed-limited plan's failure appended), and the lead the speed limit kept its gap to
// (its track id from `obstacles`, which planTrajectory indexed).
dh_vlm::Trajectory toTrajectoryMsg(const dh_vlm::PlanningLatent& latent, double dt,
                                   const std::vector<Eigen::Vector2d>& planned, const cooperative::PlanDecision& plan,
                                   const std::vector<cooperative::Obstacle>& obstacles);
// The trajectory as a path: the ego origin at the stamp, then waypoint k at stamp + k dt with
// its heading.
nav_msgs::Path toPathMsg(const dh_vlm::Trajectory& trajectory);
// The trajectory for rviz: a thick line strip from the ego with its waypoints as dots, coloured
// by outcome (green cooperative, blue ego-only, red braking fallback), the ego's footprint
// (ego_length x ego_width, centred on the vehicle_lidar origin as the safety check places it)
// and a text above the ego with the mode, the guidance age or the ego-only reason, and the
// fallback's issue.
visualization_msgs::MarkerArray toPlanningMarkers(const dh_vlm::Trajectory& trajectory,
                                                  const std::string& fallback_reason, double ego_length,
                                                  double ego_width);

}  // namespace rosglue
}  // namespace dh_vlm
