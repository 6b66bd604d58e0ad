// ROS wrapper of the planner head and its safety check (see include/dh_vlm/ros/planner_ros.h).
#include "dh_vlm/ros/planner_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/params.h"

#include <dh_vlm/Trajectory.h>
#include <nav_msgs/Path.h>
#include <tf2/LinearMath/Quaternion.h>
#include <visualization_msgs/MarkerArray.h>

#include <boost/make_shared.hpp>

#include <cstdio>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr double kWarnPeriod = 5.0;

cooperative::SafetyConfig readSafety(const ros::NodeHandle& pnh)
{
  cooperative::SafetyConfig c;
  c.max_speed = requireParam<double>(pnh, "safety/max_speed");
  c.max_acceleration = requireParam<double>(pnh, "safety/max_acceleration");
  c.max_deceleration = requireParam<double>(pnh, "safety/max_deceleration");
  c.max_curvature = requireParam<double>(pnh, "safety/max_curvature");
  c.curvature_min_speed = requireParam<double>(pnh, "safety/curvature_min_speed");
  c.ego_length = requireParam<double>(pnh, "safety/ego_length");
  c.ego_width = requireParam<double>(pnh, "safety/ego_width");
  c.margin = requireParam<double>(pnh, "safety/margin");
  c.brake_deceleration = requireParam<double>(pnh, "safety/brake_deceleration");
  try
  {
    c.validate();
  }
  catch (const Error& e)
  {
    throw Error("", pnh.resolveName("safety"), e.what());
  }
  return c;
}

cooperative::SpeedLimitConfig readSpeedLimit(const ros::NodeHandle& pnh)
{
  cooperative::SpeedLimitConfig c;
  for (const auto& [name, field] : {std::pair<const char*, double*>{"time_gap", &c.time_gap},
                                    {"standstill_gap", &c.standstill_gap},
                                    {"max_acceleration", &c.max_acceleration},
                                    {"max_deceleration", &c.max_deceleration},
                                    {"comfort_deceleration", &c.comfort_deceleration},
                                    {"lead_deceleration", &c.lead_deceleration},
                                    {"path_step", &c.path_step}})
  {
    optionalParam(pnh, std::string("speed_limit/") + name, *field);
  }
  optionalParam(pnh, "speed_limit/enabled", c.enabled);
  try
  {
    c.validate();
  }
  catch (const Error& e)
  {
    throw Error("", pnh.resolveName("speed_limit"), e.what());
  }
  return c;
}

std_msgs::ColorRGBA rgba(float r, float g, float b, float a = 1.0f)
{
  std_msgs::ColorRGBA c;
  c.r = r;
  c.g = g;
  c.b = b;
  c.a = a;
  return c;
}
}  // namespace

PlannerRos::PlannerRos(ros::NodeHandle nh, ros::NodeHandle pnh) : nh_(nh), pnh_(pnh), updater_(nh, pnh)
{
  const std::string folder = requireParam<std::string>(pnh_, "model");
  safety_ = readSafety(pnh_);
  speed_limit_ = readSpeedLimit(pnh_);
  min_score_ = requireParam<double>(pnh_, "min_score");
  const int queue = requireParam<int>(pnh_, "queue_size");
  if (queue < 1)
  {
    throw Error("", pnh_.resolveName("queue_size"), "must be >= 1");
  }
  head_ = std::make_unique<cooperative::PlannerHeadFile>(folder.empty() ? model::defaultModelFolder(model::Role::kEgo)
                                                                        : folder);
  trajectory_pub_ = pnh_.advertise<dh_vlm::Trajectory>("trajectory", queue);
  path_pub_ = pnh_.advertise<nav_msgs::Path>("path", queue);
  markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("markers", queue);
  latent_sub_.subscribe(pnh_, "planning_latent", static_cast<uint32_t>(queue));
  queries_sub_.subscribe(pnh_, "queries", static_cast<uint32_t>(queue));
  sync_ = std::make_unique<message_filters::TimeSynchronizer<dh_vlm::PlanningLatent, dh_vlm::PerceptionQueries>>(
      latent_sub_, queries_sub_, static_cast<uint32_t>(queue) * 4);
  sync_->registerCallback(&PlannerRos::onPair, this);

  updater_.setHardwareID("dh_vlm_vehicle");
  updater_.add("Planner", this, &PlannerRos::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.force_update(); });
  ROS_INFO_STREAM(pnh_.getNamespace() << ": planner head of " << head_->modelName() << " (" << head_->config().waypoints
                                      << " waypoints, " << head_->config().step_s << " s)");
}

PlannerCounters PlannerRos::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

void PlannerRos::onPair(const dh_vlm::PlanningLatent::ConstPtr& latent,
                        const dh_vlm::PerceptionQueries::ConstPtr& queries)
{
  std::vector<Eigen::Vector2d> planned;
  std::vector<cooperative::Obstacle> obstacles;
  try
  {
    if (latent->num_tokens != 1 || latent->data.size() != latent->dim)
    {
      throw Error("", "PlanningLatent",
                  "num_tokens " + std::to_string(latent->num_tokens) + ", dim " + std::to_string(latent->dim) + ", " +
                      std::to_string(latent->data.size()) + " values: expected one token of dim values");
    }
    planned = head_->plan(latent->data);
    const PerceptionQueriesData q = fromPerceptionQueriesMsg(*queries);
    for (const perception::AgentQuery& a : q.agents)
    {
      if (a.score < min_score_)
      {
        continue;
      }
      cooperative::Obstacle o;
      o.center = a.center.head<2>();
      o.yaw = a.yaw;
      o.length = a.length;
      o.width = a.width;
      o.velocity = (a.velocity + q.sensor_velocity).head<2>();
      o.id = a.track_id;
      obstacles.push_back(o);
    }
  }
  catch (const Error& e)
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.bad_messages;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": frame at " << latent->header.stamp << " not planned: " << e.what());
    return;
  }
  const double dt = head_->config().step_s;
  const int n = static_cast<int>(planned.size());
  const cooperative::PlanDecision plan =
      cooperative::planTrajectory(planned, dt, latent->ego_speed, obstacles, safety_, speed_limit_);
  const cooperative::SafetyResult& check = plan.model_check;
  const std::vector<Eigen::Vector2d>& drive = plan.driven;
  const bool fallback_safe = plan.fallback_safe;
  const bool fallback = plan.kind == cooperative::PlanKind::BrakingFallback;

  auto traj = boost::make_shared<dh_vlm::Trajectory>();
  traj->header = latent->header;
  traj->dt = static_cast<float>(dt);
  const std::vector<double> yaw = dataset::trajectoryHeadings(drive);
  for (int k = 0; k < n; ++k)
  {
    geometry_msgs::Point p;
    p.x = drive[k].x();
    p.y = drive[k].y();
    traj->waypoints.push_back(p);
    traj->yaw.push_back(static_cast<float>(yaw[k]));
    geometry_msgs::Point m;
    m.x = planned[k].x();
    m.y = planned[k].y();
    traj->model_waypoints.push_back(m);
  }
  traj->mode = latent->mode;
  traj->guidance_age = latent->guidance_age;
  traj->guidance_sequence = latent->guidance_sequence;
  traj->safety = static_cast<uint8_t>(check.issue);
  traj->safety_reason = check.reason;
  if (plan.limited_computed && !plan.limited_check.ok())
  {
    traj->safety_reason += "; speed-limited plan: " + plan.limited_check.reason;
  }
  traj->fallback = fallback;
  traj->fallback_safe = fallback_safe;
  traj->plan_kind = static_cast<uint8_t>(plan.kind);
  traj->lead_track_id = plan.limit.lead >= 0 ? obstacles[plan.limit.lead].id : -1;
  traj->lead_distance = static_cast<float>(plan.limit.lead_distance);
  trajectory_pub_.publish(traj);

  if (path_pub_.getNumSubscribers() > 0)
  {
    auto path = boost::make_shared<nav_msgs::Path>();
    path->header = latent->header;
    geometry_msgs::PoseStamped origin;
    origin.header = latent->header;
    origin.pose.orientation.w = 1.0;
    path->poses.push_back(origin);
    for (int k = 0; k < n; ++k)
    {
      geometry_msgs::PoseStamped ps;
      ps.header.frame_id = latent->header.frame_id;
      ps.header.stamp = latent->header.stamp + ros::Duration((k + 1) * dt);
      ps.pose.position = traj->waypoints[k];
      tf2::Quaternion qt;
      qt.setRPY(0, 0, yaw[k]);
      ps.pose.orientation.x = qt.x();
      ps.pose.orientation.y = qt.y();
      ps.pose.orientation.z = qt.z();
      ps.pose.orientation.w = qt.w();
      path->poses.push_back(ps);
    }
    path_pub_.publish(path);
  }
  if (markers_pub_.getNumSubscribers() > 0)
  {
    auto markers = boost::make_shared<visualization_msgs::MarkerArray>();
    const bool coop = latent->mode == dh_vlm::PlanningLatent::MODE_COOPERATIVE;
    visualization_msgs::Marker line;
    line.header = latent->header;
    line.ns = "trajectory";
    line.id = 0;
    line.type = visualization_msgs::Marker::LINE_STRIP;
    line.action = visualization_msgs::Marker::ADD;
    line.pose.orientation.w = 1.0;
    line.scale.x = 0.4;
    line.color = traj->fallback ? rgba(0.9f, 0.1f, 0.1f) : coop ? rgba(0.1f, 0.9f, 0.2f) : rgba(0.2f, 0.5f, 1.0f);
    geometry_msgs::Point o;
    line.points.push_back(o);
    for (const auto& p : traj->waypoints)
    {
      line.points.push_back(p);
    }
    markers->markers.push_back(line);
    visualization_msgs::Marker text;
    text.header = latent->header;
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
      std::snprintf(buf, sizeof(buf), "cooperative, guidance %u age %.2f s", latent->guidance_sequence,
                    latent->guidance_age);
    }
    else
    {
      std::snprintf(buf, sizeof(buf), "ego-only (%s)", latent->fallback_reason.c_str());
    }
    text.text = buf;
    if (traj->fallback || plan.kind == cooperative::PlanKind::SpeedLimited)
    {
      text.text += std::string("\n") + cooperative::planKindName(plan.kind) + ": " + cooperative::safetyIssueName(check.issue);
    }
    markers->markers.push_back(text);
    markers_pub_.publish(markers);
  }

  const ros::Time now = ros::Time::now();
  stats_.add(now.toSec(), (now - latent->header.stamp).toSec());
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.planned;
  if (latent->mode == dh_vlm::PlanningLatent::MODE_COOPERATIVE)
  {
    ++counters_.cooperative;
  }
  counters_.speed_limited += plan.kind == cooperative::PlanKind::SpeedLimited ? 1 : 0;
  if (!check.ok())
  {
    ++counters_.issues[cooperative::safetyIssueName(check.issue)];
  }
  if (fallback)
  {
    ++counters_.fallbacks;
    if (!fallback_safe)
    {
      ++counters_.fallback_unsafe;
    }
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": plan at " << latent->header.stamp << " failed the safety check ("
                                              << check.reason << "): braking fallback");
  }
}

void PlannerRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  const PlannerCounters c = counters();
  const cooperative::StreamSummary s = stats_.summary();
  if (c.planned == 0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no trajectory planned yet");
  }
  else if (c.fallback_unsafe > 0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "planning; some fallbacks were unsafe too");
  }
  else
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, "planning");
  }
  status.add("planning rate (Hz)", s.rate_hz);
  status.add("end-to-end latency from sweep p50 (s)", s.latency_p50_s);
  status.add("latency p90 (s)", s.latency_p90_s);
  status.add("latency p99 (s)", s.latency_p99_s);
  status.add("latency max (s)", s.latency_max_s);
  status.add("planned", c.planned);
  status.add("cooperative share", c.planned > 0 ? static_cast<double>(c.cooperative) / c.planned : 0.0);
  status.add("speed-limited", c.speed_limited);
  status.add("fallbacks", c.fallbacks);
  status.add("unsafe fallbacks", c.fallback_unsafe);
  status.add("bad messages", c.bad_messages);
  for (const auto& [issue, n] : c.issues)
  {
    status.add("safety failures: " + issue, n);
  }
}

}  // namespace rosglue
}  // namespace dh_vlm
