// ROS wrapper of the infrastructure model (see include/dh_vlm/ros/infra_vlm_ros.h).
#include "dh_vlm/ros/infra_vlm_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/cooperative_guidance.h"
#include "dh_vlm/ros/guidance_params.h"
#include "dh_vlm/ros/params.h"

#include <dh_vlm/InfraAdvice.h>
#include <dh_vlm/LatentGuidance.h>
#include <visualization_msgs/MarkerArray.h>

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

std::string modelFolderParam(const ros::NodeHandle& pnh, model::Role role)
{
  const std::string folder = requireParam<std::string>(pnh, "model");
  return folder.empty() ? model::defaultModelFolder(role) : folder;
}

int positiveInt(const ros::NodeHandle& pnh, const std::string& name)
{
  const int v = requireParam<int>(pnh, name);
  if (v < 1)
  {
    throw Error("", pnh.resolveName(name), "must be >= 1, got " + std::to_string(v));
  }
  return v;
}
}  // namespace

InfraVlmRos::InfraVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : nh_(nh),
      pnh_(pnh),
      commands_(requireParam<double>(pnh, "command_max_age")),
      schedule_(positiveInt(pnh, "ratio")),
      buffer_(),
      listener_(buffer_, nh_),
      updater_(nh, pnh)
{
  model_folder_ = modelFolderParam(pnh_, model::Role::kInfrastructure);
  fixed_frame_ = requireParam<std::string>(pnh_, "fixed_frame");
  infrastructure_frame_ = requireParam<std::string>(pnh_, "infrastructure_frame");
  ratio_ = schedule_.ratio();
  encoding_ = model::parseEncoding(requireParam<std::string>(pnh_, "encoding"));
  tf_timeout_s_ = requireParam<double>(pnh_, "tf_timeout");
  advice_ = requireParam<bool>(pnh_, "generate_advice");
  advice_every_ = positiveInt(pnh_, "advice_every");
  advice_max_tokens_ = requireParam<int>(pnh_, "advice_max_tokens");
  key_ = loadGuidanceKeyParam(pnh_);
  const int threads = positiveInt(pnh_, "threads");
  const int queue = positiveInt(pnh_, "queue_size");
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
    model_ = model::loadInfraModel(model_folder_);
    model_->buildPlan(model_->inferenceOptions(), /*keep_weights=*/false);  // the folder's inference_storage
  }
  nn::useInferenceHeap();
  fingerprint_ = model_->fingerprint();
  state_.emplace(model_->plan().newState());
  window_.emplace(model_->newWindow());
  ROS_INFO_STREAM(pnh_.getNamespace() << ": infrastructure model " << model_->config().name << " from " << model_folder_
                                      << " (fingerprint " << fingerprint_.substr(0, 12) << "...), guidance on 1 in "
                                      << ratio_ << " sweeps, " << model::encodingName(encoding_));

  guidance_pub_ = pnh_.advertise<dh_vlm::LatentGuidance>("guidance", queue);
  advice_pub_ = pnh_.advertise<dh_vlm::InfraAdvice>("advice", queue);
  advice_markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("advice_markers", queue);
  worker_ = std::make_unique<cooperative::LatestWorker<Job>>(
      [this](Job& job) { run(job); },
      [this](const std::exception& e)
      {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          ++counters_.model_errors;
        }
        ROS_ERROR_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": frame failed: " << e.what());
      });
  command_sub_ = pnh_.subscribe("command", 10, &InfraVlmRos::onCommand, this);
  sweep_sub_ = pnh_.subscribe("infrastructure_queries", 20, &InfraVlmRos::onSweep, this);
  fused_sub_ = pnh_.subscribe("fused_queries", static_cast<uint32_t>(queue), &InfraVlmRos::onFused, this);

  updater_.setHardwareID("dh_vlm_infrastructure");
  updater_.add("InfraVlm", this, &InfraVlmRos::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.force_update(); });
}

InfraVlmRos::~InfraVlmRos()
{
  fused_sub_.shutdown();
  if (worker_)
  {
    worker_->stop();
  }
}

InfraVlmCounters InfraVlmRos::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  InfraVlmCounters c = counters_;
  c.dropped = worker_ ? worker_->dropped() : 0;
  return c;
}

void InfraVlmRos::onCommand(const dh_vlm::DrivingCommand::ConstPtr& msg)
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

void InfraVlmRos::onSweep(const dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.sweeps;
  const cooperative::SweepSchedule::Tick tick = schedule_.next(msg->header.stamp.toSec());
  if (tick.restarted)
  {
    ++counters_.restarts;
    ticks_.clear();
  }
  ticks_[msg->header.stamp] = tick;
  while (ticks_.size() > 64)
  {
    ticks_.erase(ticks_.begin());
  }
}

void InfraVlmRos::onFused(const dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.messages;
  // The sweep the fused queries hold (infrastructure_stamp; an infrastructure-only output
  // carries it too; an old producer without it: the header stamp).
  const ros::Time ti = msg->infrastructure_stamp.isZero() ? msg->header.stamp : msg->infrastructure_stamp;
  const auto it = ticks_.find(ti);
  if (it == ticks_.end())
  {
    ++counters_.unknown_sweep;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": fused queries of sweep " << ti
                                                              << " not counted on ~infrastructure_queries: skipped");
    return;
  }
  const cooperative::SweepSchedule::Tick tick = it->second;
  if (!tick.scheduled)
  {
    return;
  }
  ++counters_.scheduled;
  worker_->submit(Job{msg, tick});
}

void InfraVlmRos::run(Job& job)
{
  const auto t0 = std::chrono::steady_clock::now();
  const dh_vlm::PerceptionQueries& msg = *job.msg;
  const auto count = [this](long InfraVlmCounters::*field)
  {
    std::lock_guard<std::mutex> lock(mutex_);
    ++(counters_.*field);
  };
  if (job.tick.restarted)
  {
    window_->clear();
    ego_state_.reset();
  }
  PerceptionQueriesData q;
  try
  {
    q = fromPerceptionQueriesMsg(msg);
  }
  catch (const Error& e)
  {
    count(&InfraVlmCounters::bad_messages);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": fused queries dropped: " << e.what());
    return;
  }
  const ros::Time tv = msg.header.stamp;
  const ros::Time ti = msg.infrastructure_stamp.isZero() ? tv : msg.infrastructure_stamp;
  const std::string& vehicle_frame = msg.header.frame_id;

  model::SceneInput scene;
  try
  {
    // Ego grounding: vehicle_lidar (vehicle stamp) in infrastructure_lidar (infrastructure stamp).
    const Eigen::Isometry3d vehicle_to_infra = fromTransformMsg(
        buffer_
            .lookupTransform(infrastructure_frame_, ti, vehicle_frame, tv, fixed_frame_, ros::Duration(tf_timeout_s_))
            .transform);
    const Eigen::Vector3d x_axis = vehicle_to_infra.linear() * Eigen::Vector3d::UnitX();
    scene.grounding = model::EgoGrounding{vehicle_to_infra.translation().x(), vehicle_to_infra.translation().y(),
                                          std::atan2(x_axis.y(), x_axis.x())};
  }
  catch (const tf2::TransformException& e)
  {
    count(&InfraVlmCounters::missing_tf);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": scheduled sweep at " << ti << " skipped: no ego grounding "
                                              << infrastructure_frame_ << " <- " << vehicle_frame << ": " << e.what());
    return;
  }
  std::optional<Eigen::Isometry3d> pose;
  try
  {
    pose = fromTransformMsg(buffer_.lookupTransform(fixed_frame_, vehicle_frame, tv).transform);
  }
  catch (const tf2::TransformException&)
  {
  }
  scene.ego = ego_state_.update(tv.toSec(), q.sensor_velocity.head<2>().norm(), pose);
  if (const auto cmd = commands_.at(tv.toSec()))
  {
    scene.command = *cmd;
  }
  else
  {
    count(&InfraVlmCounters::missing_command);
    scene.command = data::DrivingCommand::kStraight;
  }
  scene.agents = std::move(q.agents);
  scene.lanes = std::move(q.lanes);

  torch::NoGradGuard no_grad;
  const model::InfraStep step = model_->step(scene, job.tick.index, *state_, *window_);
  model::GuidanceMeta meta;
  const ros::Time sent = ros::Time::now();
  meta.stamp = model::GuidanceStamp{sent.sec, sent.nsec};
  meta.frame_id = infrastructure_frame_;
  meta.sequence = ++sequence_;
  meta.source_stamp = model::GuidanceStamp{ti.sec, ti.nsec};
  meta.model_fingerprint = fingerprint_;
  meta.layer_indices = model_->config().hla.layers;
  // The tag covers the header stamp too: nothing of the message changes after signing.
  const model::LatentGuidance g = model::encodeGuidance(step.z_inf, encoding_, meta, key_);
  auto out = boost::make_shared<dh_vlm::LatentGuidance>(toLatentGuidanceMsg(g));
  guidance_pub_.publish(out);
  const double model_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  guidance_stats_.add(out->header.stamp.toSec(), (out->header.stamp - ti).toSec());
  model_ms_.add(out->header.stamp.toSec(), model_s);
  count(&InfraVlmCounters::guidance);

  // Advice runs on the same worker after the guidance is out (it continues the step's KV
  // cache), so it delays the next scheduled sweep: only every advice_every-th guidance.
  if (!advice_ || (meta.sequence - 1) % static_cast<uint32_t>(advice_every_) != 0 ||
      (advice_pub_.getNumSubscribers() == 0 && advice_markers_pub_.getNumSubscribers() == 0))
  {
    return;
  }
  nn::GenerationOptions go;
  go.max_new_tokens = advice_max_tokens_;
  const model::InfraAdviceOutput adv = model_->advise(step, *state_, go);
  auto a = boost::make_shared<dh_vlm::InfraAdvice>();
  a->header.stamp = tv;
  a->header.frame_id = vehicle_frame;
  a->source_stamp = ti;
  a->sequence = meta.sequence;
  a->parsed = adv.parsed.ok;
  a->suggested_dt = static_cast<float>(model::kAdviceDt);
  if (adv.parsed.ok)
  {
    a->text = adv.parsed.advice.text;
    for (const Eigen::Vector2d& w : adv.parsed.advice.waypoints)
    {
      geometry_msgs::Point p;
      p.x = w.x();
      p.y = w.y();
      a->suggested_waypoints.push_back(p);
    }
  }
  else
  {
    a->text = adv.text;
    a->parse_error = adv.parsed.error;
    count(&InfraVlmCounters::advice_unparsed);
  }
  advice_pub_.publish(a);
  count(&InfraVlmCounters::advice);
  if (advice_markers_pub_.getNumSubscribers() > 0)
  {
    auto markers = boost::make_shared<visualization_msgs::MarkerArray>();
    visualization_msgs::Marker text;
    text.header = a->header;
    text.ns = "advice_text";
    text.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
    text.action = visualization_msgs::Marker::ADD;
    text.pose.position.z = 7.0;
    text.pose.orientation.w = 1.0;
    text.scale.z = 1.2;
    text.color.r = 1.0f;
    text.color.g = 0.7f;
    text.color.b = 0.2f;
    text.color.a = 1.0f;
    text.text = "roadside advice " + std::to_string(a->sequence) + ": " +
                (a->parsed ? a->text : "(unparsed: " + a->parse_error + ")");
    markers->markers.push_back(text);
    visualization_msgs::Marker line = text;
    line.ns = "advice_waypoints";
    line.type = visualization_msgs::Marker::LINE_STRIP;
    line.pose.position.z = 0.2;
    line.scale.x = 0.25;
    line.text.clear();
    line.points.push_back(geometry_msgs::Point());
    for (const auto& p : a->suggested_waypoints)
    {
      line.points.push_back(p);
    }
    if (line.points.size() < 2)
    {
      line.action = visualization_msgs::Marker::DELETE;
      line.points.clear();
    }
    markers->markers.push_back(line);
    advice_markers_pub_.publish(markers);
  }
}

void InfraVlmRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  const InfraVlmCounters c = counters();
  const cooperative::StreamSummary g = guidance_stats_.summary();
  const cooperative::StreamSummary m = model_ms_.summary();
  if (c.guidance == 0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no guidance published yet");
  }
  else if (c.model_errors > 0 || c.missing_tf > 0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "publishing guidance; some sweeps skipped");
  }
  else
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, "publishing guidance");
  }
  status.add("model", model_->config().name);
  status.add("ratio", ratio_);
  status.add("guidance rate (Hz)", g.rate_hz);
  status.add("latency from infrastructure sweep p50 (s)", g.latency_p50_s);
  status.add("latency p90 (s)", g.latency_p90_s);
  status.add("latency p99 (s)", g.latency_p99_s);
  status.add("model time p50 (s)", m.latency_p50_s);
  status.add("model time p90 (s)", m.latency_p90_s);
  status.add("infrastructure sweeps", c.sweeps);
  status.add("fused messages", c.messages);
  status.add("fused of uncounted sweeps", c.unknown_sweep);
  status.add("scheduled sweeps", c.scheduled);
  status.add("dropped (worker busy)", c.dropped);
  status.add("missing tf", c.missing_tf);
  status.add("missing command", c.missing_command);
  status.add("bad messages", c.bad_messages);
  status.add("model errors", c.model_errors);
  status.add("restarts", c.restarts);
  status.add("guidance published", c.guidance);
  status.add("advice published", c.advice);
  status.add("advice unparsed", c.advice_unparsed);
}

}  // namespace rosglue
}  // namespace dh_vlm
