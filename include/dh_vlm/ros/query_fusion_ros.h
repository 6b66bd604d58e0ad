// ROS wrapper of the V2X query fusion (fusion::QueryFusion), behind the dh_vlm/QueryFusion
// nodelet. Built from (nh, private nh); parameters are read once here (config/perception.yaml,
// namespace query_fusion).
//
// Inputs: ~infrastructure_queries and ~vehicle_queries (dh_vlm/PerceptionQueries of one side
// each, agent_feature_dim 32). Each infrastructure message waits in a tf2_ros::MessageFilter
// until the fixed frame and the vehicle frame are known at its stamp, then is fused with the
// latest vehicle message received (the vehicle's queries come over V2X, late): the transform
// vehicle_lidar (vehicle stamp) <- infrastructure_lidar (infrastructure stamp) is looked up
// through the fixed frame (world), the ego's over-ground velocity is the vehicle message's
// sensor_velocity (what its agent velocities are relative to), and core QueryFusion runs.
//
// Outputs, one per infrastructure message (the infrastructure rate): ~fused_queries (source
// FUSED, frame vehicle_frame at the vehicle stamp: ego-centric; boxes at the fusion time,
// boxes_stamp; infrastructure_stamp the fused sweep's; velocities over ground, sensor_velocity the ego's; agent_feature_dim 68,
// lane_feature_dim 32) and ~markers (boxes coloured by
// source: vehicle blue, infrastructure orange, fused green).
//
// Fallbacks, each counted (counters()) and logged as a throttled warning, never an exception
// out of a callback:
//  - a message that fails validation (fromPerceptionQueriesMsg): dropped (bad_messages);
//  - an infrastructure message whose transform never arrives (pushed out of the tf filter's
//    queue) or whose lookup fails: no output for it (missing_tf);
//  - no vehicle message yet, or the latest further than max_vehicle_age_s from the
//    infrastructure stamp: fused with an empty vehicle side, the output frame vehicle_frame at
//    the infrastructure stamp (infrastructure_only);
//  - the core's own skip reasons (fusion::FusionCounters).
// Lazy: the inputs are subscribed only while an output has a subscriber.
#pragma once

#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/ros/conversions.h"

#include <dh_vlm/PerceptionQueries.h>
#include <message_filters/subscriber.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/message_filter.h>
#include <tf2_ros/transform_listener.h>

#include <memory>
#include <mutex>
#include <optional>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
struct QueryFusionRosCounters
{
  long infrastructure_messages = 0;  // received (before the tf filter)
  long vehicle_messages = 0;
  long bad_messages = 0;
  long missing_tf = 0;
  long infrastructure_only = 0;
  long published = 0;
  fusion::FusionCounters fusion;  // summed over every fusion call
};

class QueryFusionRos
{
public:
  // Throws dh_vlm::Error naming the parameter when a required one is missing or invalid.
  QueryFusionRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~QueryFusionRos();

  QueryFusionRos(const QueryFusionRos&) = delete;
  QueryFusionRos& operator=(const QueryFusionRos&) = delete;

  QueryFusionRosCounters counters() const;

private:
  enum class FusionTime
  {
    kVehicle,        // boxes at the vehicle stamp (the output frame's time)
    kInfrastructure  // boxes at the infrastructure stamp
  };
  struct VehicleQueries
  {
    ros::Time stamp;
    std::string frame;
    PerceptionQueriesData data;
  };

  void connectionChanged();
  void onVehicle(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  void onInfrastructure(const dh_vlm::PerceptionQueries::ConstPtr& msg);
  void onTfFailure(const dh_vlm::PerceptionQueries::ConstPtr& msg,
                   tf2_ros::filter_failure_reasons::FilterFailureReason reason);
  void logCountersThrottled();

  ros::NodeHandle nh_;
  ros::NodeHandle pnh_;
  // Parameters.
  std::string fixed_frame_;
  std::string vehicle_frame_;
  int queue_size_ = 10;
  double max_vehicle_age_s_ = 1.0;
  FusionTime fusion_time_ = FusionTime::kVehicle;

  tf2_ros::Buffer buffer_;
  tf2_ros::TransformListener listener_;
  message_filters::Subscriber<dh_vlm::PerceptionQueries> infrastructure_sub_;
  std::unique_ptr<tf2_ros::MessageFilter<dh_vlm::PerceptionQueries>> tf_filter_;
  ros::Subscriber vehicle_sub_;
  ros::Publisher fused_pub_;
  ros::Publisher markers_pub_;

  // connect_mutex_ guards the subscriptions; state_mutex_ the fusion state and counters.
  std::mutex connect_mutex_;
  bool subscribed_ = false;
  mutable std::mutex state_mutex_;
  fusion::QueryFusion fusion_;
  std::optional<VehicleQueries> latest_vehicle_;
  QueryFusionRosCounters counters_;
};

}  // namespace rosglue
}  // namespace dh_vlm
