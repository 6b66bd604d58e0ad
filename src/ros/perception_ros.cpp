// ROS wrapper of one side's perception (see include/dh_vlm/ros/perception_ros.h).
#include "dh_vlm/ros/perception_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/params.h"

#include <visualization_msgs/MarkerArray.h>

#include <boost/make_shared.hpp>

#include <limits>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr double kWarnPeriod = 5.0;

perception::Side readSide(const ros::NodeHandle& pnh)
{
  return perception::parseSide(requireParam<std::string>(pnh, "side"), pnh.resolveName("side"));
}

}  // namespace

perception::SidePerceptionConfig readSidePerceptionConfig(const ros::NodeHandle& pnh, perception::Side side)
{
  perception::SidePerceptionConfig c = perception::SidePerceptionConfig::defaults(side);
  perception::DetectorConfig& d = c.detector;
  optionalParam(pnh, "detector/roi/x_min", d.roi.x_min);
  optionalParam(pnh, "detector/roi/x_max", d.roi.x_max);
  optionalParam(pnh, "detector/roi/y_min", d.roi.y_min);
  optionalParam(pnh, "detector/roi/y_max", d.roi.y_max);
  optionalParam(pnh, "detector/roi/z_min", d.roi.z_min);
  optionalParam(pnh, "detector/roi/z_max", d.roi.z_max);
  optionalParam(pnh, "detector/roi/exclude_x_min", d.roi.exclude_x_min);
  optionalParam(pnh, "detector/roi/exclude_x_max", d.roi.exclude_x_max);
  optionalParam(pnh, "detector/roi/exclude_y_min", d.roi.exclude_y_min);
  optionalParam(pnh, "detector/roi/exclude_y_max", d.roi.exclude_y_max);
  optionalParam(pnh, "detector/voxel_size", d.voxel_size);
  optionalParam(pnh, "detector/cluster_tolerance", d.cluster_tolerance);
  optionalParam(pnh, "detector/min_cluster_points", d.min_cluster_points);
  optionalParam(pnh, "detector/max_cluster_points", d.max_cluster_points);
  optionalParam(pnh, "detector/ground/cell_size", d.ground.cell_size);
  optionalParam(pnh, "detector/ground/global_slope_deg", d.ground.global_slope_deg);
  optionalParam(pnh, "detector/ground/local_slope_deg", d.ground.local_slope_deg);
  optionalParam(pnh, "detector/ground/non_ground_height", d.ground.non_ground_height);
  std::string classifier = perception::clusterClassifierKindName(d.classifier);
  optionalParam(pnh, "detector/classifier", classifier);
  d.classifier = perception::parseClusterClassifierKind(classifier, pnh.resolveName("detector/classifier"));
  optionalParam(pnh, "detector/classifier_file", d.classifier_file);
  optionalParam(pnh, "detector/min_detection_score", d.min_detection_score);
  optionalParam(pnh, "detector/duplicate_margin", d.duplicate_margin);
  perception::TrackerConfig& t = c.tracker;
  optionalParam(pnh, "tracker/vehicle_gate", t.vehicle_gate);
  optionalParam(pnh, "tracker/large_vehicle_gate", t.large_vehicle_gate);
  optionalParam(pnh, "tracker/pedestrian_gate", t.pedestrian_gate);
  optionalParam(pnh, "tracker/rider_gate", t.rider_gate);
  optionalParam(pnh, "tracker/static_gate", t.static_gate);
  optionalParam(pnh, "tracker/min_hits", t.min_hits);
  optionalParam(pnh, "tracker/max_unseen_s", t.max_unseen_s);
  optionalParam(pnh, "tracker/confirm_score", t.confirm_score);
  optionalParam(pnh, "tracker/instant_confirm_score", t.instant_confirm_score);
  perception::LaneQueryConfig& l = c.lanes;
  optionalParam(pnh, "lanes/radius", l.radius);
  optionalParam(pnh, "lanes/sensor_height", l.sensor_height);
  optionalParam(pnh, "lanes/max_elements", l.max_elements);
  optionalParam(pnh, "include_coasting", c.include_coasting);
  optionalParam(pnh, "track_in_map_frame", c.track_in_map_frame);
  optionalParam(pnh, "background_update", c.background_update);
  return c;
}

PerceptionRos::PerceptionRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : nh_(nh),
      pnh_(pnh),
      side_(readSide(pnh)),
      buffer_(),
      listener_(buffer_, nh_),
      perception_(readSidePerceptionConfig(pnh, readSide(pnh)))
{
  input_topic_ = requireParam<std::string>(pnh_, "input_topic");
  target_frame_ = requireParam<std::string>(pnh_, "target_frame");
  map_frame_ = requireParam<std::string>(pnh_, "map_frame");
  queue_size_ = requireParam<int>(pnh_, "queue_size");
  tf_timeout_s_ = requireParam<double>(pnh_, "tf_timeout");
  const std::string map_source = requireParam<std::string>(pnh_, "map_source");
  if (input_topic_.empty())
  {
    throw Error("", pnh_.resolveName("input_topic"), "empty topic name");
  }
  if (queue_size_ < 1)
  {
    throw Error("", pnh_.resolveName("queue_size"), "must be >= 1, got " + std::to_string(queue_size_));
  }
  if (!(tf_timeout_s_ >= 0.0))
  {
    throw Error("", pnh_.resolveName("tf_timeout"), "must be >= 0 s");
  }
  if (map_source == "topic")
  {
    map_source_ = MapSource::kTopic;
    const std::string topic = requireParam<std::string>(pnh_, "map_topic");
    map_sub_ = nh_.subscribe(topic, 1, &PerceptionRos::onMap, this);
  }
  else if (map_source == "file")
  {
    map_source_ = MapSource::kFile;
    const std::string file = requireParam<std::string>(pnh_, "map_file");
    // readHdMap names the file and field on failure: a start-up error.
    map_ = std::make_shared<const data::HdMap>(data::readHdMap(file));
    ++counters_.maps;
  }
  else if (map_source == "none")
  {
    map_source_ = MapSource::kNone;
  }
  else
  {
    throw Error("", pnh_.resolveName("map_source"), "'" + map_source + "': expected topic, file or none");
  }
  if (map_frame_.empty())
  {
    throw Error("", pnh_.resolveName("map_frame"), "empty frame id");
  }

  readBackground();

  std::lock_guard<std::mutex> lock(connect_mutex_);
  const ros::SubscriberStatusCallback changed = [this](const ros::SingleSubscriberPublisher&) { connectionChanged(); };
  queries_pub_ = pnh_.advertise<dh_vlm::PerceptionQueries>("queries", queue_size_, changed, changed);
  markers_pub_ = pnh_.advertise<visualization_msgs::MarkerArray>("markers", queue_size_, changed, changed);
}

void PerceptionRos::readBackground()
{
  // Off unless asked for: learned online from the start it takes road users that stand still
  // through a short replay (the generated 3 s SPD sequences) for background.
  bool enabled = false;
  optionalParam(pnh_, "background", enabled);
  if (!enabled)
  {
    return;
  }
  if (side_ != perception::Side::kInfrastructure)
  {
    throw Error("", pnh_.resolveName("background"), "a background model needs a fixed LiDAR: infrastructure side only");
  }
  optionalParam(pnh_, "background_file", background_file_);
  optionalParam(pnh_, "background_learning_rate", background_config_.learning_rate);
  optionalParam(pnh_, "background_intersection", background_expect_.intersection);
  optionalParam(pnh_, "background_pose_tolerance", background_expect_.translation_tolerance);
  optionalParam(pnh_, "background_pose_tolerance_deg", background_expect_.rotation_tolerance_deg);
  if (!(background_config_.learning_rate > 0.0 && background_config_.learning_rate <= 1.0))
  {
    throw Error("", pnh_.resolveName("background_learning_rate"), "must lie in (0, 1]");
  }
  if (!(background_expect_.translation_tolerance >= 0.0) || !(background_expect_.rotation_tolerance_deg >= 0.0))
  {
    throw Error("", pnh_.resolveName("background_pose_tolerance"), "tolerances must be >= 0");
  }
  if (background_file_.empty())
  {
    perception_.setBackground(std::make_shared<perception::BackgroundModel>(background_config_));
    ROS_INFO_STREAM(pnh_.getNamespace() << ": roadside background learned online from the first sweep");
    return;
  }
  try
  {
    perception::BackgroundModel loaded = perception::BackgroundModel::load(background_file_, background_expect_);
    perception::BackgroundModelConfig rule = loaded.config();
    rule.learning_rate = background_config_.learning_rate;
    loaded.setConfig(rule);
    pending_background_ = std::make_shared<perception::BackgroundModel>(std::move(loaded));
    ROS_INFO_STREAM(pnh_.getNamespace() << ": roadside background " << background_file_ << " loaded ("
                                        << pending_background_->sweeps() << " sweeps, intersection "
                                        << pending_background_->identity().intersection
                                        << "); used once its pose matches tf");
  }
  catch (const Error& e)
  {
    ++counters_.background_fallbacks;
    ROS_ERROR_STREAM(pnh_.getNamespace() << ": roadside background not loaded, learning it online instead: "
                                         << e.what());
    perception_.setBackground(std::make_shared<perception::BackgroundModel>(background_config_));
  }
}

void PerceptionRos::checkBackground(const Eigen::Isometry3d& sensor_to_map)
{
  perception::BackgroundExpectation expect = background_expect_;
  expect.check_pose = true;
  expect.sensor_to_world = sensor_to_map;
  try
  {
    perception::checkBackgroundIdentity(pending_background_->identity(), expect, background_file_);
    perception_.setBackground(pending_background_);
  }
  catch (const Error& e)
  {
    {
      std::lock_guard<std::mutex> lock(state_mutex_);
      ++counters_.background_fallbacks;
    }
    ROS_ERROR_STREAM(pnh_.getNamespace() << ": roadside background dropped, learning it online instead: " << e.what()
                                         << " (tf " << map_frame_ << " <- sensor)");
    perception::BackgroundIdentity identity = pending_background_->identity();
    identity.sensor_to_world = sensor_to_map;
    perception_.setBackground(std::make_shared<perception::BackgroundModel>(background_config_, identity));
  }
  pending_background_.reset();
}

PerceptionRos::~PerceptionRos()
{
  std::lock_guard<std::mutex> lock(connect_mutex_);
  cloud_sub_.shutdown();
  map_sub_.shutdown();
}

PerceptionRosCounters PerceptionRos::counters() const
{
  std::lock_guard<std::mutex> lock(state_mutex_);
  return counters_;
}

void PerceptionRos::connectionChanged()
{
  std::lock_guard<std::mutex> lock(connect_mutex_);
  const bool wanted = queries_pub_.getNumSubscribers() > 0 || markers_pub_.getNumSubscribers() > 0;
  if (wanted && !cloud_sub_)
  {
    cloud_sub_ = nh_.subscribe(input_topic_, static_cast<std::uint32_t>(queue_size_), &PerceptionRos::onCloud, this);
  }
  else if (!wanted && cloud_sub_)
  {
    cloud_sub_.shutdown();
  }
}

void PerceptionRos::onMap(const dh_vlm::HdMap::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(state_mutex_);
  if (msg->header.frame_id != map_frame_)
  {
    ++counters_.bad_maps;
    ROS_ERROR_STREAM(pnh_.getNamespace() << ": HD map '" << msg->location << "' on frame '" << msg->header.frame_id
                                         << "' ignored: map_frame is '" << map_frame_ << "'");
    return;
  }
  try
  {
    map_ = std::make_shared<const data::HdMap>(fromHdMapMsg(*msg));
    ++counters_.maps;
  }
  catch (const Error& e)
  {
    ++counters_.bad_maps;
    ROS_ERROR_STREAM(pnh_.getNamespace() << ": HD map ignored (previous map kept): " << e.what());
  }
}

void PerceptionRos::onCloud(const sensor_msgs::PointCloud2::ConstPtr& msg)
{
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    ++counters_.clouds;
  }
  const auto count = [this](long PerceptionRosCounters::*field)
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    return ++(counters_.*field);
  };
  data::PointCloud cloud;
  try
  {
    cloud = fromPointCloud2(*msg);
  }
  catch (const Error& e)
  {
    count(&PerceptionRosCounters::bad_clouds);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": cloud dropped: " << e.what());
    return;
  }
  const ros::Time stamp = msg->header.stamp;
  const std::string frame = target_frame_.empty() ? msg->header.frame_id : target_frame_;
  const ros::Duration timeout(tf_timeout_s_);
  if (frame != msg->header.frame_id)
  {
    try
    {
      const Eigen::Isometry3f t =
          fromTransformMsg(buffer_.lookupTransform(frame, msg->header.frame_id, stamp, timeout).transform)
              .cast<float>();
      for (auto& p : cloud.points)
      {
        p = t * p;
      }
    }
    catch (const tf2::TransformException& e)
    {
      const long n = count(&PerceptionRosCounters::missing_tf);
      ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": sweep at " << stamp << " dropped: no transform "
                                                                << frame << " <- " << msg->header.frame_id << ": "
                                                                << e.what() << "; " << n << " so far");
      return;
    }
  }

  // The sweep's pose in the map frame places the map and the tracks (SidePerception tracks in
  // the map frame, so that the ego's own motion stays out of the tracks' motion model). Without
  // it the pose is passed as non-finite: SidePerception counts it and keeps the previous one.
  Eigen::Isometry3d sensor_to_map;
  sensor_to_map.matrix().setConstant(std::numeric_limits<double>::quiet_NaN());
  std::string no_map_reason;
  try
  {
    sensor_to_map = fromTransformMsg(buffer_.lookupTransform(map_frame_, frame, stamp, timeout).transform);
  }
  catch (const tf2::TransformException& e)
  {
    const long n = count(&PerceptionRosCounters::missing_pose);
    no_map_reason = std::string("no transform ") + map_frame_ + " <- " + frame + ": " + e.what();
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": sweep at " << stamp << ": " << no_map_reason
                                                              << " (the previous pose tracks); " << n << " so far");
  }
  std::shared_ptr<const data::HdMap> map;
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    map = map_;
  }
  if (map_source_ == MapSource::kNone)
  {
    map.reset();
  }
  else if (!map || !no_map_reason.empty())
  {
    if (!map)
    {
      no_map_reason = "no HD map received yet";
    }
    map.reset();
    const long n = count(&PerceptionRosCounters::sweeps_without_map);
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": sweep at " << stamp << " without lane queries: "
                                                              << no_map_reason << "; " << n << " so far");
  }

  if (pending_background_ && sensor_to_map.matrix().allFinite())
  {
    checkBackground(sensor_to_map);
  }
  const perception::SideOutput out = perception_.process(cloud, stamp.toSec(), sensor_to_map, map.get());
  if (!out.map_error.empty())
  {
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": lane queries failed: " << out.map_error);
  }

  PerceptionQueriesData q;
  q.source = perception::sideSource(side_);
  q.boxes_stamp = stamp;
  q.sensor_velocity = out.ego_velocity;
  // The roadside LiDAR does not move: its zero velocity is known by construction.
  q.sensor_velocity_known = side_ == perception::Side::kInfrastructure || out.ego_velocity_known;
  q.agent_feature_dim = perception::kAgentFeatureDim;
  q.lane_feature_dim = perception::kLaneFeatureDim;
  q.agents = out.agents;
  q.lanes = out.map.lanes;
  std_msgs::Header header;
  header.stamp = stamp;
  header.frame_id = frame;
  try
  {
    auto queries = boost::make_shared<dh_vlm::PerceptionQueries>(toPerceptionQueriesMsg(q, header));
    if (side_ == perception::Side::kInfrastructure)
    {
      queries->infrastructure_stamp = stamp;
    }
    queries_pub_.publish(queries);
  }
  catch (const Error& e)
  {
    ROS_ERROR_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": queries not published: " << e.what());
    return;
  }
  if (markers_pub_.getNumSubscribers() > 0)
  {
    markers_pub_.publish(
        boost::make_shared<visualization_msgs::MarkerArray>(toAgentMarkers(q.agents, header, AgentColoring::kByClass)));
  }
  count(&PerceptionRosCounters::published);
}

}  // namespace rosglue
}  // namespace dh_vlm
