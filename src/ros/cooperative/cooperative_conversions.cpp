// Cooperative model outputs -> ROS messages (see include/dh_vlm/ros/cooperative_conversions.h).
#include "dh_vlm/ros/cooperative_conversions.h"

#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/model/infra_advice.h"

#include <tf2/LinearMath/Quaternion.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
std_msgs::ColorRGBA rgba(float r, float g, float b, float a = 1.0f)
{
  std_msgs::ColorRGBA c;
  c.r = r;
  c.g = g;
  c.b = b;
  c.a = a;
  return c;
}

geometry_msgs::Point point(const Eigen::Vector2d& p)
{
  geometry_msgs::Point out;
  out.x = p.x();
  out.y = p.y();
  return out;
}
}  // namespace

dh_vlm::PlanningLatent toPlanningLatentMsg(const std_msgs::Header& header, const torch::Tensor& planning_state,
                                           const cooperative::GuidanceSelection& selection, double ego_speed)
{
  dh_vlm::PlanningLatent latent;
  latent.header = header;
  const torch::Tensor s = planning_state.to(torch::kFloat32).contiguous().view({-1});
  latent.num_tokens = 1;
  latent.dim = static_cast<uint32_t>(s.numel());
  latent.data.assign(s.data_ptr<float>(), s.data_ptr<float>() + s.numel());
  const bool coop = selection.choice.has_value();
  latent.mode = coop ? dh_vlm::PlanningLatent::MODE_COOPERATIVE : dh_vlm::PlanningLatent::MODE_EGO_ONLY;
  latent.fallback_reason = coop ? "" : cooperative::fallbackReasonName(selection.reason);
  latent.guidance_age = coop ? static_cast<float>(selection.choice->age_s) : -1.0f;
  latent.guidance_sequence = coop ? selection.choice->sequence : 0;
  latent.ego_speed = static_cast<float>(ego_speed);
  return latent;
}

nav_msgs::OccupancyGrid toActivationGridMsg(const std_msgs::Header& header, const model::ActivationConfig& grid,
                                            const torch::Tensor& logits)
{
  nav_msgs::OccupancyGrid out;
  out.header = header;
  out.info.map_load_time = header.stamp;
  out.info.resolution = static_cast<float>(grid.resolution_m);
  out.info.width = static_cast<uint32_t>(grid.cellsX());
  out.info.height = static_cast<uint32_t>(grid.cellsY());
  out.info.origin.position.x = grid.x_min_m;
  out.info.origin.position.y = grid.y_min_m;
  out.info.origin.orientation.w = 1.0;
  const torch::Tensor p = torch::sigmoid(logits.to(torch::kFloat32)).mul(100.0).round().contiguous();
  const float* v = p.data_ptr<float>();
  out.data.resize(static_cast<std::size_t>(p.numel()));
  for (std::size_t i = 0; i < out.data.size(); ++i)
  {
    out.data[i] = static_cast<int8_t>(std::clamp(v[i], 0.0f, 100.0f));
  }
  return out;
}

model::EgoGrounding egoGroundingFromTransform(const Eigen::Isometry3d& vehicle_to_infrastructure)
{
  const Eigen::Vector3d x_axis = vehicle_to_infrastructure.linear() * Eigen::Vector3d::UnitX();
  return model::EgoGrounding{vehicle_to_infrastructure.translation().x(), vehicle_to_infrastructure.translation().y(),
                             std::atan2(x_axis.y(), x_axis.x())};
}

dh_vlm::InfraAdvice toInfraAdviceMsg(const std_msgs::Header& header, const ros::Time& source_stamp, uint32_t sequence,
                                     const model::InfraAdviceOutput& advice)
{
  dh_vlm::InfraAdvice a;
  a.header = header;
  a.source_stamp = source_stamp;
  a.sequence = sequence;
  a.parsed = advice.parsed.ok;
  a.suggested_dt = static_cast<float>(model::kAdviceDt);
  if (advice.parsed.ok)
  {
    a.text = advice.parsed.advice.text;
    for (const Eigen::Vector2d& w : advice.parsed.advice.waypoints)
    {
      a.suggested_waypoints.push_back(point(w));
    }
  }
  else
  {
    a.text = advice.text;
    a.parse_error = advice.parsed.error;
  }
  return a;
}

visualization_msgs::MarkerArray toAdviceMarkers(const dh_vlm::InfraAdvice& advice)
{
  visualization_msgs::MarkerArray markers;
  visualization_msgs::Marker text;
  text.header = advice.header;
  text.ns = "advice_text";
  text.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
  text.action = visualization_msgs::Marker::ADD;
  text.pose.position.z = 7.0;
  text.pose.orientation.w = 1.0;
  text.scale.z = 1.2;
  text.color = rgba(1.0f, 0.7f, 0.2f);
  text.text = "roadside advice " + std::to_string(advice.sequence) + ": " +
              (advice.parsed ? advice.text : "(unparsed: " + advice.parse_error + ")");
  markers.markers.push_back(text);
  visualization_msgs::Marker line = text;
  line.ns = "advice_waypoints";
  line.type = visualization_msgs::Marker::LINE_STRIP;
  line.pose.position.z = 0.2;
  line.scale.x = 0.25;
  line.text.clear();
  line.points.push_back(geometry_msgs::Point());
  for (const auto& p : advice.suggested_waypoints)
  {
    line.points.push_back(p);
  }
  if (line.points.size() < 2)
  {
    line.action = visualization_msgs::Marker::DELETE;
    line.points.clear();
  }
  markers.markers.push_back(line);
  return markers;
}

std::vector<cooperative::Obstacle> obstaclesFromQueries(const PerceptionQueriesData& queries, double min_score)
{
  std::vector<cooperative::Obstacle> obstacles;
  for (const perception::AgentQuery& a : queries.agents)
  {
    if (a.score < min_score)
    {
      continue;
    }
    cooperative::Obstacle o;
    o.center = a.center.head<2>();
    o.yaw = a.yaw;
    o.length = a.length;
    o.width = a.width;
    o.velocity = (a.velocity + queries.sensor_velocity).head<2>();
    o.id = a.track_id;
    obstacles.push_back(o);
  }
  return obstacles;
}

dh_vlm::Trajectory toTrajectoryMsg(const dh_vlm::PlanningLatent& latent, double dt,
                                   const std::vector<Eigen::Vector2d>& planned, const cooperative::PlanDecision& plan,
                                   const std::vector<cooperative::Obstacle>& obstacles)
{
  dh_vlm::Trajectory traj;
  traj.header = latent.header;
  traj.dt = static_cast<float>(dt);
  const std::vector<double> yaw = dataset::trajectoryHeadings(plan.driven);
  for (std::size_t k = 0; k < plan.driven.size(); ++k)
  {
    traj.waypoints.push_back(point(plan.driven[k]));
    traj.yaw.push_back(static_cast<float>(yaw[k]));
  }
  for (const Eigen::Vector2d& p : planned)
  {
    traj.model_waypoints.push_back(point(p));
  }
  traj.mode = latent.mode;
  traj.guidance_age = latent.guidance_age;
  traj.guidance_sequence = latent.guidance_sequence;
  traj.safety = static_cast<uint8_t>(plan.model_check.issue);
  traj.safety_reason = plan.model_check.reason;
  if (plan.limited_computed && !plan.limited_check.ok())
  {
    traj.safety_reason += "; speed-limited plan: " + plan.limited_check.reason;
  }
  traj.fallback = plan.kind == cooperative::PlanKind::BrakingFallback;
  traj.fallback_safe = plan.fallback_safe;
  traj.plan_kind = static_cast<uint8_t>(plan.kind);
  const bool has_lead = plan.limit.lead >= 0 && static_cast<std::size_t>(plan.limit.lead) < obstacles.size();
  traj.lead_track_id = has_lead ? obstacles[static_cast<std::size_t>(plan.limit.lead)].id : -1;
  traj.lead_distance = static_cast<float>(plan.limit.lead_distance);
  return traj;
}

nav_msgs::Path toPathMsg(const dh_vlm::Trajectory& trajectory)
{
  nav_msgs::Path path;
  path.header = trajectory.header;
  geometry_msgs::PoseStamped origin;
  origin.header = trajectory.header;
  origin.pose.orientation.w = 1.0;
  path.poses.push_back(origin);
  for (std::size_t k = 0; k < trajectory.waypoints.size(); ++k)
  {
    geometry_msgs::PoseStamped ps;
    ps.header.frame_id = trajectory.header.frame_id;
    ps.header.stamp = trajectory.header.stamp + ros::Duration(static_cast<double>(k + 1) * trajectory.dt);
    ps.pose.position = trajectory.waypoints[k];
    tf2::Quaternion qt;
    qt.setRPY(0, 0, k < trajectory.yaw.size() ? trajectory.yaw[k] : 0.0);
    ps.pose.orientation.x = qt.x();
    ps.pose.orientation.y = qt.y();
    ps.pose.orientation.z = qt.z();
    ps.pose.orientation.w = qt.w();
    path.poses.push_back(ps);
  }
  return path;
}

visualization_msgs::MarkerArray toPlanningMarkers(const dh_vlm::Trajectory& trajectory,
                                                  const std::string& fallback_reason, double ego_length,
                                                  double ego_width)
{
  visualization_msgs::MarkerArray markers;
  const bool coop = trajectory.mode == dh_vlm::Trajectory::MODE_COOPERATIVE;
  visualization_msgs::Marker line;
  line.header = trajectory.header;
  line.ns = "trajectory";
  line.id = 0;
  line.type = visualization_msgs::Marker::LINE_STRIP;
  line.action = visualization_msgs::Marker::ADD;
  line.pose.position.z = 0.3;  // above the activation map
  line.pose.orientation.w = 1.0;
  line.scale.x = 0.8;  // m: readable in a picture of the whole scene
  line.color = trajectory.fallback ? rgba(0.9f, 0.1f, 0.1f) : coop ? rgba(0.1f, 0.9f, 0.2f) : rgba(0.2f, 0.5f, 1.0f);
  line.points.push_back(geometry_msgs::Point());
  for (const auto& p : trajectory.waypoints)
  {
    line.points.push_back(p);
  }
  markers.markers.push_back(line);
  // The waypoints themselves (0.5 s apart): the spacing shows the planned speed.
  visualization_msgs::Marker dots = line;
  dots.ns = "waypoints";
  dots.type = visualization_msgs::Marker::SPHERE_LIST;
  dots.scale.x = dots.scale.y = dots.scale.z = 1.2;
  dots.points.assign(trajectory.waypoints.begin(), trajectory.waypoints.end());
  markers.markers.push_back(dots);
  visualization_msgs::Marker ego = line;
  ego.ns = "ego";
  ego.type = visualization_msgs::Marker::CUBE;
  ego.points.clear();
  ego.pose.position.z = -1.05;  // on the ground (vehicle_lidar is about 1.8 m above it)
  ego.scale.x = ego_length;
  ego.scale.y = ego_width;
  ego.scale.z = 1.5;
  ego.color = rgba(0.95f, 0.95f, 0.95f, 0.9f);
  markers.markers.push_back(ego);
  visualization_msgs::Marker text;
  text.header = trajectory.header;
  text.ns = "mode";
  text.id = 0;
  text.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
  text.action = visualization_msgs::Marker::ADD;
  text.pose.position.z = 4.0;
  text.pose.orientation.w = 1.0;
  text.scale.z = 1.5;
  text.color = line.color;
  char buf[160];
  if (coop)
  {
    std::snprintf(buf, sizeof(buf), "cooperative, guidance %u age %.2f s", trajectory.guidance_sequence,
                  trajectory.guidance_age);
  }
  else
  {
    std::snprintf(buf, sizeof(buf), "ego-only (%s)", fallback_reason.c_str());
  }
  text.text = buf;
  const auto kind = static_cast<cooperative::PlanKind>(trajectory.plan_kind);
  if (trajectory.fallback || kind == cooperative::PlanKind::SpeedLimited)
  {
    text.text += std::string("\n") + cooperative::planKindName(kind) + ": " +
                 cooperative::safetyIssueName(static_cast<cooperative::SafetyIssue>(trajectory.safety));
  }
  markers.markers.push_back(text);
  return markers;
}

}  // namespace rosglue
}  // namespace dh_vlm
