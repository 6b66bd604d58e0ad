// ROS wrapper of the ego model (see include/dh_vlm/ros/ego_vlm_ros.h).
#include "dh_vlm/ros/ego_vlm_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/cooperative_conversions.h"
#include "dh_vlm/ros/guidance_params.h"
#include "dh_vlm/ros/params.h"

#include <dh_vlm/PlanningLatent.h>
#include <nav_msgs/OccupancyGrid.h>

#include <boost/make_shared.hpp>

#include <chrono>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
cooperative::GuidanceGateConfig gateConfig(const ros::NodeHandle& pnh)
{
  cooperative::GuidanceGateConfig c;
  c.max_age_s = requireParam<double>(pnh, "max_guidance_age");
  if (!(c.max_age_s >= 0.0))
  {
    throw Error("", pnh.resolveName("max_guidance_age"), "must be >= 0 s");
  }
  int history = static_cast<int>(c.history);
  optionalParam(pnh, "guidance_history", history);
  if (history < 1)
  {
    throw Error("", pnh.resolveName("guidance_history"), "must be >= 1");
  }
  c.history = static_cast<std::size_t>(history);
  return c;
}
}  // namespace

EgoVlmRos::EgoVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : ModelNodeletBase(nh, pnh, "EgoVlm", "dh_vlm_vehicle"), buffer_(), listener_(buffer_, nh_)
{
  model_folder_ = modelFolderParam(model::Role::kEgo);
  fixed_frame_ = requireParam<std::string>(pnh_, "fixed_frame");
  tf_timeout_s_ = nonNegativeParam("tf_timeout");
  const int threads = positiveIntParam("threads");
  const int queue = positiveIntParam("queue_size");
  const cooperative::GuidanceGateConfig gate_config = gateConfig(pnh_);
  model::GuidanceKey key = loadGuidanceKeyParam(pnh_);
  const model::ReplayWindowConfig replay = readReplayWindowParams(pnh_);
  subscribeCommand();
  configureModelProcess(pnh_.getNamespace(), threads);
  model_ = loadModel(
      [&]()
      {
        auto m = model::loadEgoModel(model_folder_);
        m->buildPlan(m->inferenceOptions(), /*keep_weights=*/false);  // the folder's inference_storage
        return m;
      });
  state_.emplace(model_->plan().newState());
  const model::GuidanceExpectation expected = model_->guidanceExpectation();
  if (expected.model_fingerprint.empty())
  {
    ROS_WARN_STREAM(pnh_.getNamespace() << ": ego model " << model_folder_
                                        << " names no infrastructure model (guidance_fingerprint empty): every "
                                           "guidance will be rejected, planning is ego-only");
  }
  ROS_INFO_STREAM(pnh_.getNamespace() << ": guidance key " << key.id);
  gate_ = std::make_unique<cooperative::GuidanceGate>(std::move(key), expected, gate_config, replay);
  ROS_INFO_STREAM(pnh_.getNamespace() << ": ego model " << model_->config().name << " from " << model_folder_
                                      << ", accepts guidance of " << expected.model_fingerprint.substr(0, 12)
                                      << "... up to " << gate_config.max_age_s << " s old");

  worker_ =
      makeWorker<dh_vlm::PerceptionQueries::ConstPtr>([this](dh_vlm::PerceptionQueries::ConstPtr& msg) { run(msg); });
  guidance_sub_ = pnh_.subscribe("guidance", 10, &EgoVlmRos::onGuidance, this);
  latent_pub_ = advertiseLazy<dh_vlm::PlanningLatent>("planning_latent", queue);
  activation_pub_ = advertiseLazy<nav_msgs::OccupancyGrid>("activation_map", queue);
  setLazyInputs(
      [this, queue]()
      { queries_sub_ = pnh_.subscribe("queries", static_cast<uint32_t>(queue), &EgoVlmRos::onQueries, this); },
      [this]()
      {
        queries_sub_.shutdown();
        reset_ego_state_ = true;
      });
  startDiagnostics();
}

EgoVlmRos::~EgoVlmRos()
{
  stopLazyInputs();
  if (worker_)
  {
    worker_->stop();
  }
}

EgoVlmCounters EgoVlmRos::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  EgoVlmCounters c = counters_;
  c.dropped = worker_ ? worker_->dropped() : 0;
  c.model_errors = modelErrors();
  return c;
}

void EgoVlmRos::count(long EgoVlmCounters::*field)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++(counters_.*field);
}

void EgoVlmRos::onGuidance(const dh_vlm::LatentGuidance::ConstPtr& msg)
{
  model::LatentGuidance g;
  try
  {
    g = fromLatentGuidanceMsg(*msg);
  }
  catch (const Error& e)
  {
    gate_->countMalformed("malformed");
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": guidance dropped: " << e.what());
    return;
  }
  const model::GuidanceDecodeResult r = gate_->offer(g);
  if (!r.ok())
  {
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": guidance " << msg->sequence << " rejected: " << r.reason);
  }
}

void EgoVlmRos::onQueries(const dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  count(&EgoVlmCounters::messages);
  worker_->submit(msg);
}

void EgoVlmRos::run(dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  const auto t0 = std::chrono::steady_clock::now();
  if (reset_ego_state_.exchange(false))
  {
    ego_state_.reset();
  }
  const std::optional<model::SceneInput> in = scene(*msg);
  if (!in)
  {
    return;
  }
  cooperative::GuidanceSelection selection;
  const model::EgoOutput out = plan(*in, msg->header.stamp.toSec(), selection);
  publish(msg->header, out, selection, in->ego.speed);

  const ros::Time now = ros::Time::now();
  plan_stats_.add(now.toSec(), (now - msg->header.stamp).toSec());
  model_time_.add(now.toSec(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.published;
  if (selection.choice)
  {
    ++counters_.cooperative;
  }
}

std::optional<Eigen::Isometry3d> EgoVlmRos::sensorPose(const std_msgs::Header& header)
{
  try
  {
    return fromTransformMsg(
        buffer_.lookupTransform(fixed_frame_, header.frame_id, header.stamp, ros::Duration(tf_timeout_s_)).transform);
  }
  catch (const tf2::TransformException& e)
  {
    count(&EgoVlmCounters::missing_pose);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": no pose of " << header.frame_id << " in " << fixed_frame_ << " at "
                                              << header.stamp << " (yaw rate 0): " << e.what());
    return std::nullopt;
  }
}

std::optional<model::SceneInput> EgoVlmRos::scene(const dh_vlm::PerceptionQueries& msg)
{
  PerceptionQueriesData q;
  try
  {
    q = fromPerceptionQueriesMsg(msg);
  }
  catch (const Error& e)
  {
    count(&EgoVlmCounters::bad_messages);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": vehicle queries dropped: " << e.what());
    return std::nullopt;
  }
  const std::optional<Eigen::Isometry3d> pose = sensorPose(msg.header);
  const std::optional<double> speed =
      q.sensor_velocity_known ? std::optional<double>(q.sensor_velocity.head<2>().norm()) : std::nullopt;
  model::SceneInput scene;
  scene.ego = ego_state_.update(msg.header.stamp.toSec(), speed, pose);
  if (!speed)
  {
    // The first-sweep rule (header comment): no plan without the ego's speed.
    count(&EgoVlmCounters::ego_state_unknown);
    ROS_INFO_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": sweep at " << msg.header.stamp
                                                              << " not planned: the ego's speed is unknown "
                                                                 "(first sweep of the stream)");
    return std::nullopt;
  }
  bool missing_command = false;
  scene.command = commandAt(msg.header.stamp, &missing_command);
  if (missing_command)
  {
    count(&EgoVlmCounters::missing_command);
  }
  scene.agents = std::move(q.agents);
  scene.lanes = std::move(q.lanes);
  return scene;
}

model::EgoOutput EgoVlmRos::plan(const model::SceneInput& scene, double stamp,
                                 cooperative::GuidanceSelection& selection)
{
  torch::NoGradGuard no_grad;
  const model::EgoPass1 p1 = model_->pass1(scene, *state_);
  // The freshest guidance is chosen after pass 1, so that one arriving meanwhile still counts.
  selection = gate_->select(stamp);
  if (!selection.choice)
  {
    return model_->headsEgoOnly(p1);
  }
  const model::IdleOutput refined = model_->refine(p1, selection.choice->z);
  return model_->headsCooperative(p1, model_->pass2(p1, refined.refined[0], *state_));
}

void EgoVlmRos::publish(const std_msgs::Header& header, const model::EgoOutput& out,
                        const cooperative::GuidanceSelection& selection, double ego_speed)
{
  latent_pub_.publish(boost::make_shared<dh_vlm::PlanningLatent>(
      toPlanningLatentMsg(header, out.planning_state, selection, ego_speed)));
  if (activation_pub_.getNumSubscribers() > 0)
  {
    activation_pub_.publish(boost::make_shared<nav_msgs::OccupancyGrid>(
        toActivationGridMsg(header, model_->activation().config(), out.activation[0])));
  }
}

void EgoVlmRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  const EgoVlmCounters c = counters();
  const cooperative::GuidanceGateCounters g = gate_->counters();
  const cooperative::StreamSummary p = plan_stats_.summary();
  const cooperative::StreamSummary m = model_time_.summary();
  if (!diagnoseIdle(status))
  {
    if (c.published == 0)
    {
      status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no planning latent published yet");
    }
    else
    {
      status.summary(diagnostic_msgs::DiagnosticStatus::OK,
                     c.cooperative == c.published ? "planning (cooperative)" : "planning (ego-only frames present)");
    }
  }
  status.add("model", model_->config().name);
  status.add("planning rate (Hz)", p.rate_hz);
  status.add("latency from sweep p50 (s)", p.latency_p50_s);
  status.add("latency p90 (s)", p.latency_p90_s);
  status.add("latency p99 (s)", p.latency_p99_s);
  status.add("model time p50 (s)", m.latency_p50_s);
  status.add("model time p90 (s)", m.latency_p90_s);
  status.add("queries received", c.messages);
  status.add("dropped (worker busy)", c.dropped);
  status.add("published", c.published);
  status.add("cooperative share", c.published > 0 ? static_cast<double>(c.cooperative) / c.published : 0.0);
  status.add("bad messages", c.bad_messages);
  status.add("missing pose", c.missing_pose);
  status.add("missing command", c.missing_command);
  status.add("not planned: ego_state_unknown", c.ego_state_unknown);
  status.add("model errors", c.model_errors);
  status.add("guidance received", g.received);
  status.add("guidance accepted", g.accepted);
  for (const auto& [reason, n] : g.rejected)
  {
    status.add("guidance rejected: " + reason, n);
  }
  for (const auto& [reason, n] : g.frames_ego_only)
  {
    status.add("ego-only frames: " + reason, n);
  }
}

}  // namespace rosglue
}  // namespace dh_vlm
