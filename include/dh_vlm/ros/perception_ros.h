// ROS wrapper of one side's perception (perception::SidePerception), behind the
// dh_vlm/Perception nodelet. Built from (nh, private nh); parameters are read once here
// (config/perception.yaml, namespaces perception_vehicle / perception_infrastructure).
// map_frame is required even with map_source none: the tracks are kept in it.
//
// Each sweep on input_topic (sensor_msgs/PointCloud2, x y z [intensity] [timestamp]) goes
// through SidePerception: detector -> tracker (in the map frame) -> agent queries, and lane
// queries from the HD map, both placed with the tf pose map_frame <- target_frame at the sweep
// stamp. Outputs: ~queries (dh_vlm/PerceptionQueries, frame target_frame at the sweep stamp,
// source = the side, agent velocities relative to the sensor, sensor_velocity = the sensor's
// over-ground velocity from consecutive poses, agent_feature_dim 32, lane_feature_dim 32) and
// ~markers (boxes coloured by class with
// "Class #track" text). The map comes from map_topic (dh_vlm/HdMap, latched /map from the bag)
// or from map_file (maps/{location}.json), or is off (map_source none).
//
// Fallbacks, each counted (counters()) and logged as a throttled warning:
//  - a cloud that fails conversion (missing x/y/z, wrong types): dropped (bad_clouds);
//  - target_frame differs from the cloud's frame and the transform is not there within
//    tf_timeout: the sweep is dropped (missing_tf);
//  - no pose in map_frame within tf_timeout: SidePerception tracks with the previous pose
//    (missing_pose) and the sweep has no lanes;
//  - no map yet: agents without lanes (sweeps_without_map, with the case above);
//  - a map message that fails validation or is not in map_frame: ignored, the previous map kept
//    (bad_maps).
// A missing or invalid parameter (side, input_topic, map_source, ...) throws dh_vlm::Error
// naming it: the nodelet refuses to start.
//
// Roadside background (perception::BackgroundModel; off by default, infrastructure side only, parameters
// background, background_file, background_update, background_learning_rate,
// background_intersection, background_pose_tolerance, background_pose_tolerance_deg): the
// learned static background is removed before clustering. background_file "" learns online from
// the first sweep; a file is loaded in the constructor and used once its sensor pose matches
// tf (map_frame <- the cloud frame) at the first sweep with a pose (until then the sweeps run
// without it). Fallback, counted (background_fallbacks) and logged as an error naming the file
// and field: a file that cannot be loaded (missing, truncated, another intersection) or whose
// pose differs from tf beyond the tolerance is dropped and the background is learned online.
// Lazy: input_topic is subscribed only while ~queries or ~markers has a subscriber.
#pragma once

#include "dh_vlm/perception/side_perception.h"
#include "dh_vlm/ros/conversions.h"

#include <dh_vlm/HdMap.h>
#include <ros/ros.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>

#include <memory>
#include <mutex>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
struct PerceptionRosCounters
{
  long clouds = 0;
  long bad_clouds = 0;
  long missing_tf = 0;
  long missing_pose = 0;
  long sweeps_without_map = 0;
  long bad_maps = 0;
  long maps = 0;
  long published = 0;
  long background_fallbacks = 0;
};

// The core configuration of a side from the private parameters (detector/..., ground/...,
// tracker/..., lanes/..., include_coasting, track_in_map_frame), over SidePerceptionConfig::defaults(side): a field
// without a parameter keeps the core default. Throws dh_vlm::Error naming a parameter of the
// wrong type.
perception::SidePerceptionConfig readSidePerceptionConfig(const ros::NodeHandle& pnh, perception::Side side);

class PerceptionRos
{
public:
  PerceptionRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~PerceptionRos();

  PerceptionRos(const PerceptionRos&) = delete;
  PerceptionRos& operator=(const PerceptionRos&) = delete;

  PerceptionRosCounters counters() const;

private:
  enum class MapSource
  {
    kTopic,
    kFile,
    kNone
  };

  void connectionChanged();
  void onCloud(const sensor_msgs::PointCloud2::ConstPtr& msg);
  void onMap(const dh_vlm::HdMap::ConstPtr& msg);
  void readBackground();
  // At a sweep with a pose: checks the loaded file's pose against it (once).
  void checkBackground(const Eigen::Isometry3d& sensor_to_map);

  ros::NodeHandle nh_;
  ros::NodeHandle pnh_;
  // Parameters.
  perception::Side side_ = perception::Side::kVehicle;
  std::string input_topic_;
  std::string target_frame_;  // empty: the cloud's own frame
  std::string map_frame_;
  MapSource map_source_ = MapSource::kTopic;
  int queue_size_ = 1;
  double tf_timeout_s_ = 0.1;

  tf2_ros::Buffer buffer_;
  tf2_ros::TransformListener listener_;
  ros::Subscriber cloud_sub_;
  ros::Subscriber map_sub_;
  ros::Publisher queries_pub_;
  ros::Publisher markers_pub_;

  std::mutex connect_mutex_;
  // Guards map_ and counters_; perception_ is used by the cloud callback only (one
  // subscription: its callbacks do not overlap).
  mutable std::mutex state_mutex_;
  std::shared_ptr<const data::HdMap> map_;
  PerceptionRosCounters counters_;
  perception::SidePerception perception_;
  // The background file's model until its pose has been checked against tf.
  std::string background_file_;
  std::shared_ptr<perception::BackgroundModel> pending_background_;
  perception::BackgroundModelConfig background_config_;
  perception::BackgroundExpectation background_expect_;
};

}  // namespace rosglue
}  // namespace dh_vlm
