// ROS wrapper of the infrastructure model (see include/dh_vlm/ros/infra_vlm_ros.h).
#include "dh_vlm/ros/infra_vlm_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/cooperative_conversions.h"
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
InfraVlmRos::InfraVlmRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : ModelNodeletBase(nh, pnh, "InfraVlm", "dh_vlm_infrastructure"),
      schedule_(positiveIntParam("ratio"), sweepPeriodParam()),
      buffer_(),
      listener_(buffer_, nh_)
{
  model_folder_ = modelFolderParam(model::Role::kInfrastructure);
  fixed_frame_ = requireParam<std::string>(pnh_, "fixed_frame");
  infrastructure_frame_ = requireParam<std::string>(pnh_, "infrastructure_frame");
  ratio_ = schedule_.ratio();
  encoding_ = model::parseEncoding(requireParam<std::string>(pnh_, "encoding"));
  tf_timeout_s_ = nonNegativeParam("tf_timeout");
  advice_ = requireParam<bool>(pnh_, "generate_advice");
  advice_every_ = positiveIntParam("advice_every");
  advice_max_tokens_ = requireParam<int>(pnh_, "advice_max_tokens");
  key_ = loadGuidanceKeyParam(pnh_);
  const int threads = positiveIntParam("threads");
  const int queue = positiveIntParam("queue_size");
  subscribeCommand();
  configureModelProcess(pnh_.getNamespace(), threads);
  model_ = loadModel(
      [&]()
      {
        auto m = model::loadInfraModel(model_folder_);
        m->buildPlan(m->inferenceOptions(), /*keep_weights=*/false);  // the folder's inference_storage
        return m;
      });
  fingerprint_ = model_->fingerprint();
  state_.emplace(model_->plan().newState());
  window_.emplace(model_->newWindow());
  ROS_INFO_STREAM(pnh_.getNamespace() << ": infrastructure model " << model_->config().name << " from " << model_folder_
                                      << " (fingerprint " << fingerprint_.substr(0, 12) << "...), guidance on 1 in "
                                      << ratio_ << " sweeps, " << model::encodingName(encoding_));

  guidance_pub_ = pnh_.advertise<dh_vlm::LatentGuidance>("guidance", queue);
  advice_pub_ = pnh_.advertise<dh_vlm::InfraAdvice>("advice", queue);
  advice_markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("advice_markers", queue);
  worker_ = makeWorker<Job>([this](Job& job) { run(job); });
  // Eager (header comment): the sweep count and the temporal window run from start-up.
  sweep_sub_ = pnh_.subscribe("infrastructure_queries", 20, &InfraVlmRos::onSweep, this);
  fused_sub_ = pnh_.subscribe("fused_queries", static_cast<uint32_t>(queue), &InfraVlmRos::onFused, this);
  startDiagnostics();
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
  c.model_errors = modelErrors();
  return c;
}

void InfraVlmRos::count(long InfraVlmCounters::*field)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++(counters_.*field);
}

double InfraVlmRos::sweepPeriodParam() const
{
  double period = 0.1;
  optionalParam(pnh_, "sweep_period", period);
  if (!(period >= 0.0) || !std::isfinite(period))
  {
    throw Error("", pnh_.resolveName("sweep_period"), "must be a finite number >= 0 s, got " + std::to_string(period));
  }
  return period;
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
  counters_.missed_sweeps += tick.missed;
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
  if (job.tick.restarted)
  {
    window_->clear();
    ego_state_.reset();
  }
  const std::optional<model::SceneInput> in = scene(msg);
  if (!in)
  {
    return;
  }
  const ros::Time ti = msg.infrastructure_stamp.isZero() ? msg.header.stamp : msg.infrastructure_stamp;
  torch::NoGradGuard no_grad;
  const model::InfraStep step = model_->step(*in, job.tick.index, *state_, *window_);
  const uint32_t sequence = publishGuidance(step, ti);
  const ros::Time sent = ros::Time::now();
  guidance_stats_.add(sent.toSec(), (sent - ti).toSec());
  model_ms_.add(sent.toSec(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  count(&InfraVlmCounters::guidance);
  if (adviceDue(sequence))
  {
    publishAdvice(step, msg.header, ti, sequence);
  }
}

std::optional<model::EgoGrounding> InfraVlmRos::grounding(const std_msgs::Header& vehicle,
                                                          const ros::Time& infrastructure)
{
  try
  {
    // vehicle_lidar (vehicle stamp) in infrastructure_lidar (infrastructure stamp).
    return egoGroundingFromTransform(
        fromTransformMsg(buffer_
                             .lookupTransform(infrastructure_frame_, infrastructure, vehicle.frame_id, vehicle.stamp,
                                              fixed_frame_, ros::Duration(tf_timeout_s_))
                             .transform));
  }
  catch (const tf2::TransformException& e)
  {
    count(&InfraVlmCounters::missing_tf);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": scheduled sweep at " << infrastructure
                                                              << " skipped: no ego grounding " << infrastructure_frame_
                                                              << " <- " << vehicle.frame_id << ": " << e.what());
    return std::nullopt;
  }
}

std::optional<model::SceneInput> InfraVlmRos::scene(const dh_vlm::PerceptionQueries& msg)
{
  PerceptionQueriesData q;
  try
  {
    q = fromPerceptionQueriesMsg(msg);
  }
  catch (const Error& e)
  {
    count(&InfraVlmCounters::bad_messages);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": fused queries dropped: " << e.what());
    return std::nullopt;
  }
  const ros::Time tv = msg.header.stamp;
  const ros::Time ti = msg.infrastructure_stamp.isZero() ? tv : msg.infrastructure_stamp;
  model::SceneInput scene;
  const std::optional<model::EgoGrounding> g = grounding(msg.header, ti);
  if (!g)
  {
    return std::nullopt;
  }
  scene.grounding = *g;
  std::optional<Eigen::Isometry3d> pose;
  try
  {
    pose = fromTransformMsg(buffer_.lookupTransform(fixed_frame_, msg.header.frame_id, tv).transform);
  }
  catch (const tf2::TransformException&)
  {
    // No yaw rate for this sweep (EgoStateEstimator): the grounding above is what matters.
  }
  if (!q.sensor_velocity_known)
  {
    count(&InfraVlmCounters::ego_state_unknown);
  }
  scene.ego = ego_state_.update(
      tv.toSec(), q.sensor_velocity_known ? std::optional<double>(q.sensor_velocity.head<2>().norm()) : std::nullopt,
      pose);
  bool missing_command = false;
  scene.command = commandAt(tv, &missing_command);
  if (missing_command)
  {
    count(&InfraVlmCounters::missing_command);
  }
  scene.agents = std::move(q.agents);
  scene.lanes = std::move(q.lanes);
  return scene;
}

uint32_t InfraVlmRos::publishGuidance(const model::InfraStep& step, const ros::Time& infrastructure_stamp)
{
  model::GuidanceMeta meta;
  const ros::Time sent = ros::Time::now();
  meta.stamp = model::GuidanceStamp{sent.sec, sent.nsec};
  meta.frame_id = infrastructure_frame_;
  meta.sequence = ++sequence_;
  meta.source_stamp = model::GuidanceStamp{infrastructure_stamp.sec, infrastructure_stamp.nsec};
  meta.model_fingerprint = fingerprint_;
  meta.layer_indices = model_->config().hla.layers;
  // The tag covers the header stamp too: nothing of the message changes after signing.
  const model::LatentGuidance g = model::encodeGuidance(step.z_inf, encoding_, meta, key_);
  guidance_pub_.publish(boost::make_shared<dh_vlm::LatentGuidance>(toLatentGuidanceMsg(g)));
  return meta.sequence;
}

bool InfraVlmRos::adviceDue(uint32_t sequence) const
{
  // Advice runs on the same worker after the guidance is out (it continues the step's KV
  // cache), so it delays the next scheduled sweep: only every advice_every-th guidance, and only
  // for a subscriber.
  return advice_ && (sequence - 1) % static_cast<uint32_t>(advice_every_) == 0 &&
         (advice_pub_.getNumSubscribers() > 0 || advice_markers_pub_.getNumSubscribers() > 0);
}

void InfraVlmRos::publishAdvice(const model::InfraStep& step, const std_msgs::Header& vehicle,
                                const ros::Time& infrastructure_stamp, uint32_t sequence)
{
  nn::GenerationOptions go;
  go.max_new_tokens = advice_max_tokens_;
  const model::InfraAdviceOutput adv = model_->advise(step, *state_, go);
  auto a = boost::make_shared<dh_vlm::InfraAdvice>(toInfraAdviceMsg(vehicle, infrastructure_stamp, sequence, adv));
  if (!a->parsed)
  {
    count(&InfraVlmCounters::advice_unparsed);
  }
  advice_pub_.publish(a);
  count(&InfraVlmCounters::advice);
  if (advice_markers_pub_.getNumSubscribers() > 0)
  {
    advice_markers_pub_.publish(boost::make_shared<visualization_msgs::MarkerArray>(toAdviceMarkers(*a)));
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
  status.add("ego speed unknown (speed 0 in the prompt)", c.ego_state_unknown);
  status.add("bad messages", c.bad_messages);
  status.add("model errors", c.model_errors);
  status.add("restarts", c.restarts);
  status.add("sweeps missed before this nodelet", c.missed_sweeps);
  status.add("guidance published", c.guidance);
  status.add("advice published", c.advice);
  status.add("advice unparsed", c.advice_unparsed);
}

}  // namespace rosglue
}  // namespace dh_vlm
