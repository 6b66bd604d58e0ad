// ROS wrapper of the planner head and its safety check (see include/dh_vlm/ros/planner_ros.h).
#include "dh_vlm/ros/planner_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/cooperative_conversions.h"
#include "dh_vlm/ros/params.h"

#include <nav_msgs/Path.h>
#include <visualization_msgs/MarkerArray.h>

#include <boost/make_shared.hpp>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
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
}  // namespace

PlannerRos::PlannerRos(ros::NodeHandle nh, ros::NodeHandle pnh) : ModelNodeletBase(nh, pnh, "Planner", "dh_vlm_vehicle")
{
  const std::string folder = modelFolderParam(model::Role::kEgo);
  safety_ = readSafety(pnh_);
  speed_limit_ = readSpeedLimit(pnh_);
  min_score_ = requireParam<double>(pnh_, "min_score");
  const int queue = positiveIntParam("queue_size");
  head_ = std::make_unique<cooperative::PlannerHeadFile>(folder);
  sync_ = std::make_unique<message_filters::TimeSynchronizer<dh_vlm::PlanningLatent, dh_vlm::PerceptionQueries>>(
      latent_sub_, queries_sub_, static_cast<uint32_t>(queue) * 4);
  sync_->registerCallback(&PlannerRos::onPair, this);
  trajectory_pub_ = advertiseLazy<dh_vlm::Trajectory>("trajectory", queue);
  path_pub_ = advertiseLazy<nav_msgs::Path>("path", queue);
  markers_pub_ = advertiseLazy<visualization_msgs::MarkerArray>("markers", queue);
  setLazyInputs(
      [this, queue]()
      {
        latent_sub_.subscribe(pnh_, "planning_latent", static_cast<uint32_t>(queue));
        queries_sub_.subscribe(pnh_, "queries", static_cast<uint32_t>(queue));
      },
      [this]()
      {
        latent_sub_.unsubscribe();
        queries_sub_.unsubscribe();
      });
  startDiagnostics();
  ROS_INFO_STREAM(pnh_.getNamespace() << ": planner head of " << head_->modelName() << " (" << head_->config().waypoints
                                      << " waypoints, " << head_->config().step_s << " s)");
}

PlannerRos::~PlannerRos()
{
  stopLazyInputs();
}

PlannerCounters PlannerRos::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

void PlannerRos::onPair(const dh_vlm::PlanningLatent::ConstPtr& latent,
                        const dh_vlm::PerceptionQueries::ConstPtr& queries)
{
  const std::optional<Inputs> in = inputs(*latent, *queries);
  if (!in)
  {
    return;
  }
  cooperative::PlanDecision plan;
  const auto trajectory = boost::make_shared<dh_vlm::Trajectory>(checkedTrajectory(*latent, *in, plan));
  publish(*latent, trajectory);
  countPlan(*latent, *trajectory, plan);
}

std::optional<PlannerRos::Inputs> PlannerRos::inputs(const dh_vlm::PlanningLatent& latent,
                                                     const dh_vlm::PerceptionQueries& queries)
{
  try
  {
    if (latent.num_tokens != 1 || latent.data.size() != latent.dim)
    {
      throw Error("", "PlanningLatent",
                  "num_tokens " + std::to_string(latent.num_tokens) + ", dim " + std::to_string(latent.dim) + ", " +
                      std::to_string(latent.data.size()) + " values: expected one token of dim values");
    }
    Inputs in;
    in.planned = head_->plan(latent.data);
    in.obstacles = obstaclesFromQueries(fromPerceptionQueriesMsg(queries), min_score_);
    return in;
  }
  catch (const Error& e)
  {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++counters_.bad_messages;
    }
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": frame at " << latent.header.stamp << " not planned: " << e.what());
    return std::nullopt;
  }
}

dh_vlm::Trajectory PlannerRos::checkedTrajectory(const dh_vlm::PlanningLatent& latent, const Inputs& in,
                                                 cooperative::PlanDecision& plan)
{
  const double dt = head_->config().step_s;
  plan = cooperative::planTrajectory(in.planned, dt, latent.ego_speed, in.obstacles, safety_, speed_limit_);
  return toTrajectoryMsg(latent, dt, in.planned, plan, in.obstacles);
}

void PlannerRos::publish(const dh_vlm::PlanningLatent& latent, const dh_vlm::Trajectory::ConstPtr& trajectory)
{
  trajectory_pub_.publish(trajectory);
  if (path_pub_.getNumSubscribers() > 0)
  {
    path_pub_.publish(boost::make_shared<nav_msgs::Path>(toPathMsg(*trajectory)));
  }
  if (markers_pub_.getNumSubscribers() > 0)
  {
    markers_pub_.publish(boost::make_shared<visualization_msgs::MarkerArray>(
        toPlanningMarkers(*trajectory, latent.fallback_reason, safety_.ego_length, safety_.ego_width)));
  }
}

void PlannerRos::countPlan(const dh_vlm::PlanningLatent& latent, const dh_vlm::Trajectory& trajectory,
                           const cooperative::PlanDecision& plan)
{
  const ros::Time now = ros::Time::now();
  stats_.add(now.toSec(), (now - latent.header.stamp).toSec());
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.planned;
  if (latent.mode == dh_vlm::PlanningLatent::MODE_COOPERATIVE)
  {
    ++counters_.cooperative;
  }
  counters_.speed_limited += plan.kind == cooperative::PlanKind::SpeedLimited ? 1 : 0;
  if (!plan.model_check.ok())
  {
    ++counters_.issues[cooperative::safetyIssueName(plan.model_check.issue)];
  }
  if (!trajectory.fallback)
  {
    return;
  }
  ++counters_.fallbacks;
  if (!trajectory.fallback_safe)
  {
    ++counters_.fallback_unsafe;
  }
  ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                            << ": plan at " << latent.header.stamp << " failed the safety check ("
                                            << plan.model_check.reason << "): braking fallback");
}

void PlannerRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  const PlannerCounters c = counters();
  const cooperative::StreamSummary s = stats_.summary();
  if (!diagnoseIdle(status))
  {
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
