// ROS wrapper of the ego model (see include/dh_vlm/ros/ego_vlm_ros.h).
#include "dh_vlm/ros/ego_vlm_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/cooperative_guidance.h"
#include "dh_vlm/ros/guidance_params.h"
#include "dh_vlm/ros/params.h"

#include <dh_vlm/PlanningLatent.h>
#include <nav_msgs/OccupancyGrid.h>

#include <boost/make_shared.hpp>

#include <chrono>
#include <cmath>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr double kWarnPeriod = 5.0;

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
    : nh_(nh),
      pnh_(pnh),
      commands_(requireParam<double>(pnh, "command_max_age")),
      buffer_(),
      listener_(buffer_, nh_),
      updater_(nh, pnh)
{
  const std::string folder = requireParam<std::string>(pnh_, "model");
  model_folder_ = folder.empty() ? model::defaultModelFolder(model::Role::kEgo) : folder;
  fixed_frame_ = requireParam<std::string>(pnh_, "fixed_frame");
  tf_timeout_s_ = requireParam<double>(pnh_, "tf_timeout");
  const int threads = requireParam<int>(pnh_, "threads");
  const int queue = requireParam<int>(pnh_, "queue_size");
  const cooperative::GuidanceGateConfig gate_config = gateConfig(pnh_);
  model::GuidanceKey key = loadGuidanceKeyParam(pnh_);
  const model::ReplayWindowConfig replay = readReplayWindowParams(pnh_);
  if (threads < 1 || queue < 1)
  {
    throw Error("", pnh_.resolveName(threads < 1 ? "threads" : "queue_size"), "must be >= 1");
  }
  if (!(tf_timeout_s_ >= 0.0))
  {
    throw Error("", pnh_.resolveName("tf_timeout"), "must be >= 0 s");
  }
  if (const std::string w = nn::openblasThreadsWarning(); !w.empty())
  {
    ROS_WARN_STREAM(pnh_.getNamespace() << ": " << w);
  }
  nn::setComputeThreads(threads);
  {
    nn::LoadHeapScope load_heap;
    model_ = model::loadEgoModel(model_folder_);
    model_->buildPlan(model_->inferenceOptions(), /*keep_weights=*/false);  // the folder's inference_storage
  }
  nn::useInferenceHeap();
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

  latent_pub_ = pnh_.advertise<dh_vlm::PlanningLatent>("planning_latent", queue);
  activation_pub_ = pnh_.advertise<nav_msgs::OccupancyGrid>("activation_map", queue);
  worker_ = std::make_unique<cooperative::LatestWorker<dh_vlm::PerceptionQueries::ConstPtr>>(
      [this](dh_vlm::PerceptionQueries::ConstPtr& msg) { run(msg); },
      [this](const std::exception& e)
      {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          ++counters_.model_errors;
        }
        ROS_ERROR_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": frame failed: " << e.what());
      });
  command_sub_ = pnh_.subscribe("command", 10, &EgoVlmRos::onCommand, this);
  guidance_sub_ = pnh_.subscribe("guidance", 10, &EgoVlmRos::onGuidance, this);
  queries_sub_ = pnh_.subscribe("queries", static_cast<uint32_t>(queue), &EgoVlmRos::onQueries, this);

  updater_.setHardwareID("dh_vlm_vehicle");
  updater_.add("EgoVlm", this, &EgoVlmRos::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.force_update(); });
}

EgoVlmRos::~EgoVlmRos()
{
  queries_sub_.shutdown();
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
  return c;
}

void EgoVlmRos::onCommand(const dh_vlm::DrivingCommand::ConstPtr& msg)
{
  try
  {
    commands_.add(msg->header.stamp.toSec(), fromDrivingCommandMsg(*msg));
  }
  catch (const Error& e)
  {
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": command dropped: " << e.what());
  }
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
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++counters_.messages;
  }
  worker_->submit(msg);
}

void EgoVlmRos::run(dh_vlm::PerceptionQueries::ConstPtr& msg_ptr)
{
  const auto t0 = std::chrono::steady_clock::now();
  const dh_vlm::PerceptionQueries& msg = *msg_ptr;
  const auto count = [this](long EgoVlmCounters::*field)
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++(counters_.*field);
  };
  PerceptionQueriesData q;
  try
  {
    q = fromPerceptionQueriesMsg(msg);
  }
  catch (const Error& e)
  {
    count(&EgoVlmCounters::bad_messages);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": vehicle queries dropped: " << e.what());
    return;
  }
  const ros::Time stamp = msg.header.stamp;
  std::optional<Eigen::Isometry3d> pose;
  try
  {
    pose = fromTransformMsg(
        buffer_.lookupTransform(fixed_frame_, msg.header.frame_id, stamp, ros::Duration(tf_timeout_s_)).transform);
  }
  catch (const tf2::TransformException& e)
  {
    count(&EgoVlmCounters::missing_pose);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": no pose of " << msg.header.frame_id << " in " << fixed_frame_
                                              << " at " << stamp << " (yaw rate 0): " << e.what());
  }
  model::SceneInput scene;
  scene.ego = ego_state_.update(stamp.toSec(), q.sensor_velocity.head<2>().norm(), pose);
  if (const auto cmd = commands_.at(stamp.toSec()))
  {
    scene.command = *cmd;
  }
  else
  {
    count(&EgoVlmCounters::missing_command);
    scene.command = data::DrivingCommand::kStraight;
  }
  scene.agents = std::move(q.agents);
  scene.lanes = std::move(q.lanes);

  torch::NoGradGuard no_grad;
  const model::EgoPass1 p1 = model_->pass1(scene, *state_);
  // The freshest guidance is chosen after pass 1, so that one arriving meanwhile still counts.
  const cooperative::GuidanceSelection sel = gate_->select(stamp.toSec());
  model::EgoOutput out;
  if (sel.choice)
  {
    const model::IdleOutput refined = model_->refine(p1, sel.choice->z);
    out = model_->headsCooperative(p1, model_->pass2(p1, refined.refined[0], *state_));
  }
  else
  {
    out = model_->headsEgoOnly(p1);
  }

  auto latent = boost::make_shared<dh_vlm::PlanningLatent>();
  latent->header = msg.header;
  const torch::Tensor s = out.planning_state.to(torch::kFloat32).contiguous().view({-1});
  latent->num_tokens = 1;
  latent->dim = static_cast<uint32_t>(s.numel());
  latent->data.assign(s.data_ptr<float>(), s.data_ptr<float>() + s.numel());
  latent->mode = sel.choice ? dh_vlm::PlanningLatent::MODE_COOPERATIVE : dh_vlm::PlanningLatent::MODE_EGO_ONLY;
  latent->fallback_reason = sel.choice ? "" : cooperative::fallbackReasonName(sel.reason);
  latent->guidance_age = sel.choice ? static_cast<float>(sel.choice->age_s) : -1.0f;
  latent->guidance_sequence = sel.choice ? sel.choice->sequence : 0;
  latent->ego_speed = static_cast<float>(scene.ego.speed);
  latent_pub_.publish(latent);

  if (activation_pub_.getNumSubscribers() > 0)
  {
    const model::ActivationConfig& ac = model_->activation().config();
    auto grid = boost::make_shared<nav_msgs::OccupancyGrid>();
    grid->header = msg.header;
    grid->info.map_load_time = stamp;
    grid->info.resolution = static_cast<float>(ac.resolution_m);
    grid->info.width = static_cast<uint32_t>(ac.cellsX());
    grid->info.height = static_cast<uint32_t>(ac.cellsY());
    grid->info.origin.position.x = ac.x_min_m;
    grid->info.origin.position.y = ac.y_min_m;
    grid->info.origin.orientation.w = 1.0;
    // [1, cellsY, cellsX] logits, row-major by y as OccupancyGrid.
    const torch::Tensor p = torch::sigmoid(out.activation[0].to(torch::kFloat32)).mul(100.0).round().contiguous();
    const float* v = p.data_ptr<float>();
    grid->data.resize(static_cast<std::size_t>(p.numel()));
    for (std::size_t i = 0; i < grid->data.size(); ++i)
    {
      grid->data[i] = static_cast<int8_t>(std::clamp(v[i], 0.0f, 100.0f));
    }
    activation_pub_.publish(grid);
  }
  const ros::Time now = ros::Time::now();
  plan_stats_.add(now.toSec(), (now - stamp).toSec());
  model_time_.add(now.toSec(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.published;
  if (sel.choice)
  {
    ++counters_.cooperative;
  }
}

void EgoVlmRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  const EgoVlmCounters c = counters();
  const cooperative::GuidanceGateCounters g = gate_->counters();
  const cooperative::StreamSummary p = plan_stats_.summary();
  const cooperative::StreamSummary m = model_time_.summary();
  if (c.published == 0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no planning latent published yet");
  }
  else
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::OK,
                   c.cooperative == c.published ? "planning (cooperative)" : "planning (ego-only frames present)");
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
