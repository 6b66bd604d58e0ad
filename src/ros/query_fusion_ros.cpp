// ROS wrapper of the V2X query fusion (see include/dh_vlm/ros/query_fusion_ros.h).
#include "dh_vlm/ros/query_fusion_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/params.h"

#include <visualization_msgs/MarkerArray.h>

#include <boost/make_shared.hpp>

#include <cmath>
#include <sstream>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
// Seconds between two throttled warnings of one kind.
constexpr double kWarnPeriod = 5.0;

fusion::FusionConfig readFusionConfig(const ros::NodeHandle& pnh)
{
  fusion::FusionConfig c;
  optionalParam(pnh, "fusion/vehicle_gate", c.vehicle_gate);
  optionalParam(pnh, "fusion/large_vehicle_gate", c.large_vehicle_gate);
  optionalParam(pnh, "fusion/pedestrian_gate", c.pedestrian_gate);
  optionalParam(pnh, "fusion/rider_gate", c.rider_gate);
  optionalParam(pnh, "fusion/static_gate", c.static_gate);
  optionalParam(pnh, "fusion/min_gate", c.min_gate);
  optionalParam(pnh, "fusion/require_same_group", c.require_same_group);
  optionalParam(pnh, "fusion/max_transform_age_s", c.max_transform_age_s);
  optionalParam(pnh, "fusion/max_compensation_s", c.max_compensation_s);
  optionalParam(pnh, "fusion/ego_length", c.ego_length);
  optionalParam(pnh, "fusion/ego_width", c.ego_width);
  optionalParam(pnh, "fusion/ego_center_x", c.ego_center_x);
  optionalParam(pnh, "fusion/ego_margin", c.ego_margin);
  optionalParam(pnh, "fusion/infrastructure_id_offset", c.infrastructure_id_offset);
  return c;
}

const char* filterFailureName(tf2_ros::filter_failure_reasons::FilterFailureReason reason)
{
  switch (reason)
  {
    case tf2_ros::filter_failure_reasons::OutTheBack:
      return "older than the tf cache";
    case tf2_ros::filter_failure_reasons::EmptyFrameID:
      return "empty frame_id";
    default:
      return "transform not available (pushed out of the tf filter queue)";
  }
}

}  // namespace

QueryFusionRos::QueryFusionRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : nh_(nh), pnh_(pnh), buffer_(), listener_(buffer_, nh_), fusion_(readFusionConfig(pnh))
{
  fixed_frame_ = requireParam<std::string>(pnh_, "fixed_frame");
  vehicle_frame_ = requireParam<std::string>(pnh_, "vehicle_frame");
  queue_size_ = requireParam<int>(pnh_, "queue_size");
  max_vehicle_age_s_ = requireParam<double>(pnh_, "max_vehicle_age_s");
  const std::string fusion_time = requireParam<std::string>(pnh_, "fusion_time");
  if (fusion_time == "vehicle")
  {
    fusion_time_ = FusionTime::kVehicle;
  }
  else if (fusion_time == "infrastructure")
  {
    fusion_time_ = FusionTime::kInfrastructure;
  }
  else
  {
    throw Error("", pnh_.resolveName("fusion_time"), "'" + fusion_time + "': expected vehicle or infrastructure");
  }
  if (fixed_frame_.empty() || vehicle_frame_.empty())
  {
    throw Error("", pnh_.resolveName(fixed_frame_.empty() ? "fixed_frame" : "vehicle_frame"), "empty frame id");
  }
  if (queue_size_ < 1)
  {
    throw Error("", pnh_.resolveName("queue_size"), "must be >= 1, got " + std::to_string(queue_size_));
  }
  if (!(max_vehicle_age_s_ >= 0.0))
  {
    throw Error("", pnh_.resolveName("max_vehicle_age_s"), "must be >= 0 s");
  }

  tf_filter_ = std::make_unique<tf2_ros::MessageFilter<dh_vlm::PerceptionQueries>>(
      buffer_, fixed_frame_, static_cast<std::uint32_t>(queue_size_), nh_);
  tf_filter_->setTargetFrames({fixed_frame_, vehicle_frame_});
  tf_filter_->connectInput(infrastructure_sub_);
  tf_filter_->registerCallback(&QueryFusionRos::onInfrastructure, this);
  tf_filter_->registerFailureCallback(
      [this](const dh_vlm::PerceptionQueries::ConstPtr& msg, tf2_ros::filter_failure_reasons::FilterFailureReason r)
      { onTfFailure(msg, r); });

  // Subscriptions follow the outputs' subscribers (connectionChanged), image_pipeline style;
  // the lock keeps a connect callback from running before both publishers exist.
  std::lock_guard<std::mutex> lock(connect_mutex_);
  const ros::SubscriberStatusCallback changed = [this](const ros::SingleSubscriberPublisher&) { connectionChanged(); };
  fused_pub_ = pnh_.advertise<dh_vlm::PerceptionQueries>("fused_queries", queue_size_, changed, changed);
  markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("markers", queue_size_, changed, changed);
}

QueryFusionRos::~QueryFusionRos()
{
  std::lock_guard<std::mutex> lock(connect_mutex_);
  infrastructure_sub_.unsubscribe();
  vehicle_sub_.shutdown();
}

QueryFusionRosCounters QueryFusionRos::counters() const
{
  std::lock_guard<std::mutex> lock(state_mutex_);
  return counters_;
}

void QueryFusionRos::connectionChanged()
{
  std::lock_guard<std::mutex> lock(connect_mutex_);
  const bool wanted = fused_pub_.getNumSubscribers() > 0 || markers_pub_.getNumSubscribers() > 0;
  if (wanted && !subscribed_)
  {
    infrastructure_sub_.subscribe(pnh_, "infrastructure_queries", static_cast<std::uint32_t>(queue_size_));
    vehicle_sub_ =
        pnh_.subscribe("vehicle_queries", static_cast<std::uint32_t>(queue_size_), &QueryFusionRos::onVehicle, this);
    subscribed_ = true;
  }
  else if (!wanted && subscribed_)
  {
    infrastructure_sub_.unsubscribe();
    vehicle_sub_.shutdown();
    subscribed_ = false;
  }
}

void QueryFusionRos::onVehicle(const dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  VehicleQueries v;
  v.stamp = msg->header.stamp;
  v.frame = msg->header.frame_id;
  std::lock_guard<std::mutex> lock(state_mutex_);
  ++counters_.vehicle_messages;
  try
  {
    v.data = fromPerceptionQueriesMsg(*msg);
  }
  catch (const Error& e)
  {
    ++counters_.bad_messages;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": vehicle queries dropped: " << e.what());
    return;
  }
  if (v.frame != vehicle_frame_)
  {
    ++counters_.bad_messages;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": vehicle queries on frame '" << v.frame
                                                              << "' dropped: expected '" << vehicle_frame_ << "'");
    return;
  }
  // Time going backwards (a bag restarted): forget the old one.
  if (!latest_vehicle_ || v.stamp >= latest_vehicle_->stamp || latest_vehicle_->stamp - v.stamp > ros::Duration(1.0))
  {
    latest_vehicle_ = std::move(v);
  }
}

void QueryFusionRos::onTfFailure(const dh_vlm::PerceptionQueries::ConstPtr& msg,
                                 tf2_ros::filter_failure_reasons::FilterFailureReason reason)
{
  std::lock_guard<std::mutex> lock(state_mutex_);
  ++counters_.infrastructure_messages;
  ++counters_.missing_tf;
  ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                            << ": infrastructure queries at " << msg->header.stamp << " on frame '"
                                            << msg->header.frame_id << "' not fused: " << filterFailureName(reason)
                                            << " (" << fixed_frame_ << ", " << vehicle_frame_ << "); "
                                            << counters_.missing_tf << " so far");
}

void QueryFusionRos::onInfrastructure(const dh_vlm::PerceptionQueries::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(state_mutex_);
  ++counters_.infrastructure_messages;
  fusion::FusionInput input;
  try
  {
    const PerceptionQueriesData infra = fromPerceptionQueriesMsg(*msg);
    input.infrastructure.agents = infra.agents;
    input.infrastructure.lanes = infra.lanes;
  }
  catch (const Error& e)
  {
    ++counters_.bad_messages;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": infrastructure queries dropped: " << e.what());
    return;
  }
  const ros::Time ti = msg->header.stamp;
  input.infrastructure.stamp = ti.toSec();

  ros::Time tv = ti;
  const bool have_vehicle = latest_vehicle_ && std::abs((latest_vehicle_->stamp - ti).toSec()) <= max_vehicle_age_s_;
  if (have_vehicle)
  {
    tv = latest_vehicle_->stamp;
    input.vehicle.agents = latest_vehicle_->data.agents;
    input.vehicle.lanes = latest_vehicle_->data.lanes;
  }
  else
  {
    ++counters_.infrastructure_only;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace()
                                              << ": no vehicle queries within " << max_vehicle_age_s_ << " s of " << ti
                                              << ": infrastructure-only output in " << vehicle_frame_ << " at "
                                              << "the infrastructure stamp");
  }
  input.vehicle.stamp = tv.toSec();
  try
  {
    const geometry_msgs::TransformStamped t =
        buffer_.lookupTransform(vehicle_frame_, tv, msg->header.frame_id, ti, fixed_frame_);
    input.infrastructure_to_vehicle = fromTransformMsg(t.transform);
  }
  catch (const tf2::TransformException& e)
  {
    ++counters_.missing_tf;
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": no transform " << vehicle_frame_ << " (" << tv
                                                              << ") <- " << msg->header.frame_id << " (" << ti << "): "
                                                              << e.what() << "; " << counters_.missing_tf << " so far");
    return;
  }
  input.transform_stamp = tv.toSec();
  const ros::Time fusion_stamp = fusion_time_ == FusionTime::kVehicle ? tv : ti;
  input.fusion_time = fusion_stamp.toSec();
  // The velocity the vehicle's agent velocities are relative to (zero without a vehicle side).
  input.ego_velocity = have_vehicle ? latest_vehicle_->data.sensor_velocity : Eigen::Vector3d::Zero();

  const fusion::FusedQueries fused = fusion_.fuse(input);
  counters_.fusion.add(fused.counters);

  PerceptionQueriesData out;
  out.source = perception::QuerySource::kFused;
  out.boxes_stamp = fusion_stamp;
  out.sensor_velocity = input.ego_velocity;
  out.sensor_velocity_known = !have_vehicle || latest_vehicle_->data.sensor_velocity_known;
  out.agent_feature_dim = fusion::kFusedFeatureDim;
  out.lane_feature_dim = perception::kLaneFeatureDim;
  out.agents = fused.agents;
  out.lanes = fused.lanes;
  std_msgs::Header header;
  header.stamp = tv;
  header.frame_id = vehicle_frame_;
  try
  {
    auto fused_msg = boost::make_shared<dh_vlm::PerceptionQueries>(toPerceptionQueriesMsg(out, header));
    // What the infrastructure model's guidance names as the sweep it describes.
    fused_msg->infrastructure_stamp = ti;
    fused_pub_.publish(fused_msg);
  }
  catch (const Error& e)
  {
    ++counters_.bad_messages;
    ROS_ERROR_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": fused queries not published: " << e.what());
    return;
  }
  if (markers_pub_.getNumSubscribers() > 0)
  {
    markers_pub_.publish(boost::make_shared<visualization_msgs::MarkerArray>(
        toAgentMarkers(out.agents, header, AgentColoring::kBySource)));
  }
  ++counters_.published;
  logCountersThrottled();
}

void QueryFusionRos::logCountersThrottled()
{
  std::ostringstream reasons;
  for (int r = 0; r < fusion::kNumFusionReasons; ++r)
  {
    const auto reason = static_cast<fusion::FusionReason>(r);
    // Empty sides and the ego's own box are normal operation, not worth a warning.
    if (counters_.fusion[reason] > 0 && reason != fusion::FusionReason::kEmptyVehicle &&
        reason != fusion::FusionReason::kEmptyInfrastructure && reason != fusion::FusionReason::kEgoDropped)
    {
      reasons << " " << fusion::fusionReasonName(reason) << "=" << counters_.fusion[reason];
    }
  }
  if (!reasons.str().empty())
  {
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": fusion skipped input so far:" << reasons.str());
  }
}

}  // namespace rosglue
}  // namespace dh_vlm
