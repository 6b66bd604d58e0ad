// Conversions between the ROS-free core types (dh_vlm::data, perception, fusion) and ROS
// messages: rigid transforms, point clouds, images, ground-truth box markers, the ego's future
// path, the driving command, HD maps (dh_vlm/HdMap and its rviz line lists), perception
// queries (dh_vlm/PerceptionQueries, boxes as markers) and latent guidance
// (dh_vlm/LatentGuidance). The only place where core structs meet message types.
#pragma once

#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/types.h"
#include "dh_vlm/model/guidance_message.h"
#include "dh_vlm/perception/agent_query.h"
#include "dh_vlm/perception/lane_query.h"

#include <dh_vlm/DrivingCommand.h>
#include <dh_vlm/GroundTruthObjects.h>
#include <dh_vlm/HdMap.h>
#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/PerceptionQueries.h>
#include <geometry_msgs/Transform.h>
#include <geometry_msgs/TransformStamped.h>
#include <nav_msgs/Path.h>
#include <ros/time.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/PointCloud2.h>
#include <std_msgs/ColorRGBA.h>
#include <std_msgs/Header.h>
#include <visualization_msgs/MarkerArray.h>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace rosglue
{
// Microseconds since the epoch (DAIR-V2X timestamps) <-> ros::Time, exactly (no float step).
ros::Time timeFromMicroseconds(std::int64_t timestamp_us);
std::int64_t microsecondsFromTime(const ros::Time& time);

geometry_msgs::Transform toTransformMsg(const Eigen::Isometry3d& transform);
Eigen::Isometry3d fromTransformMsg(const geometry_msgs::Transform& transform);
// A tf edge: `transform` maps points of child_frame into parent_frame (the child's pose in
// the parent), the convention of DAIR-V2X's *_to_* calibration files.
geometry_msgs::TransformStamped toTransformStamped(const Eigen::Isometry3d& transform, const ros::Time& stamp,
                                                   const std::string& parent_frame, const std::string& child_frame);

// Dense, unorganised cloud (height 1) with float32 fields x y z intensity, plus a float64
// field `timestamp` (s, as in the vehicle PCD files) when the cloud has per-point times.
sensor_msgs::PointCloud2 toPointCloud2(const data::PointCloud& cloud, const std_msgs::Header& header);
// Inverse of toPointCloud2; accepts any cloud with float32 x y z, optional float32 intensity
// and optional float64 timestamp. Throws dh_vlm::Error naming the missing field otherwise.
data::PointCloud fromPointCloud2(const sensor_msgs::PointCloud2& msg);

// 8-bit BGR (bgr8) or grey (mono8) image; throws dh_vlm::Error for other types.
sensor_msgs::Image toImageMsg(const cv::Mat& image, const std_msgs::Header& header);

// Colour of a class in rviz (vehicles warm, vulnerable road users cool, cones yellow).
std_msgs::ColorRGBA classColor(data::ObjectClass cls, float alpha = 1.0f);

// Ground-truth boxes as a MarkerArray: a DELETEALL marker first (so that boxes of the previous
// frame vanish), then per label a translucent CUBE (namespace "boxes"), its 12 edges as a
// LINE_LIST ("edges") and a TEXT_VIEW_FACING with class and track id ("labels"). Marker ids
// are the label index, so each namespace has ids 0..n-1.
visualization_msgs::MarkerArray toBoxMarkers(const std::vector<data::Label>& labels, const std_msgs::Header& header);

// ---------------------------------------------------------------- typed ground truth
// Which label set a frame's ground truth comes from (GroundTruthObjects.labels).
enum class LabelSet : std::uint8_t
{
  kCooperative = dh_vlm::GroundTruthObjects::LABELS_COOPERATIVE,
  kVehicle = dh_vlm::GroundTruthObjects::LABELS_VEHICLE,
  kInfrastructure = dh_vlm::GroundTruthObjects::LABELS_INFRASTRUCTURE
};

// Who saw one labelled object: bit 0 the vehicle, bit 1 the roadside (dataset::SeenBy's
// values). Cooperative labels say it in from_side ("veh", "inf", "coop"); a side's own labels
// are seen by that side; cooperative labels without from_side: 0 (unknown).
std::uint8_t labelSeenBy(const data::Label& label, LabelSet set);

// The labels of one frame as dh_vlm/GroundTruthObjects (class as the label names it, track id,
// box, seen_by); throws dh_vlm::Error naming the object and field on a non-finite box.
dh_vlm::GroundTruthObjects toGroundTruthObjectsMsg(const std::vector<data::Label>& labels,
                                                    const std_msgs::Header& header, LabelSet set);

// One object read back: the class parsed (case-insensitively), never guessed.
struct GroundTruthObjectData
{
  data::ObjectClass type = data::ObjectClass::kUnknown;
  std::string class_name;
  std::string track_id;
  data::Box3d box;  // message header frame
  std::uint8_t seen_by = 0;
};

// Throws dh_vlm::Error naming the message (frame, stamp) and the field ("objects[3].class_name")
// for a class that is not a DAIR-V2X class, a non-finite or negative box, a seen_by above 3 or
// a labels value outside LabelSet.
std::vector<GroundTruthObjectData> fromGroundTruthObjectsMsg(const dh_vlm::GroundTruthObjects& msg);

// The ego's future as a Path in header.frame_id (the current vehicle LiDAR frame): the
// current pose (origin) first, then each valid waypoint in step order, stamped
// header.stamp + k * step_s. Invalid steps are left out.
nav_msgs::Path toPath(const data::EgoFuture& future, const std_msgs::Header& header, double step_s = 0.5);

dh_vlm::DrivingCommand toDrivingCommandMsg(data::DrivingCommand command, double ego_speed_mps,
                                           const std_msgs::Header& header);

// ---------------------------------------------------------------- HD maps
// data::HdMap <-> dh_vlm/HdMap, lossless (points get z = 0). header.frame_id should be the
// world frame (the map's coordinates). fromHdMapMsg throws dh_vlm::Error naming the field
// ("lanes[3].centerline[7]", "stop_lines[0].id", ...) on a non-finite coordinate or an empty id.
dh_vlm::HdMap toHdMapMsg(const data::HdMap& map, const std_msgs::Header& header);
data::HdMap fromHdMapMsg(const dh_vlm::HdMap& msg);

// The map for rviz: one LINE_LIST marker per kind in header.frame_id (namespaces
// "lane_centerlines" (grey), "lane_boundaries" (white), "stop_lines" (red), "crosswalks"
// (yellow, closed rings), "junctions" (blue, closed rings); id 0 each). Kinds without elements
// are left out; z = z_offset (m) so that the lines lie at road height under a frame whose z = 0
// is not the road.
visualization_msgs::MarkerArray toMapMarkers(const data::HdMap& map, const std_msgs::Header& header,
                                             double z_offset = 0.0);

// ---------------------------------------------------------------- perception queries
// The content of one dh_vlm/PerceptionQueries message in core types (the message's header
// stays with the caller).
struct PerceptionQueriesData
{
  perception::QuerySource source = perception::QuerySource::kVehicle;
  // Time the agent boxes hold for (PerceptionQueries.boxes_stamp).
  ros::Time boxes_stamp;
  // Over-ground velocity of the producing sensor (m/s, header frame axes;
  // PerceptionQueries.sensor_velocity).
  Eigen::Vector3d sensor_velocity = Eigen::Vector3d::Zero();
  // False when sensor_velocity is not a measurement (PerceptionQueries.sensor_velocity_known).
  bool sensor_velocity_known = true;
  // Length of every agent / lane feature: perception::kAgentFeatureDim for one side,
  // fusion::kFusedFeatureDim for fused agents; perception::kLaneFeatureDim for lanes.
  int agent_feature_dim = perception::kAgentFeatureDim;
  int lane_feature_dim = perception::kLaneFeatureDim;
  std::vector<perception::AgentQuery> agents;
  std::vector<perception::LaneQuery> lanes;
};

// Both directions validate and throw dh_vlm::Error naming the message (its frame and stamp) and
// the field: a feature whose length is not the declared dim ("agents[2].feature"), a
// non-finite value in a box, velocity, score, centreline point or feature or in
// sensor_velocity, a negative dim, a
// source outside 0..2. Nothing is clamped or dropped silently.
dh_vlm::PerceptionQueries toPerceptionQueriesMsg(const PerceptionQueriesData& queries, const std_msgs::Header& header);
PerceptionQueriesData fromPerceptionQueriesMsg(const dh_vlm::PerceptionQueries& msg);

// How toAgentMarkers colours boxes.
enum class AgentColoring
{
  kByClass,  // classColor of the category
  kBySource  // vehicle blue, infrastructure orange, fused green
};

// Agent boxes for rviz, in header.frame_id: DELETEALL, then per agent its 12 edges as a
// LINE_LIST (namespace "boxes") and a TEXT_VIEW_FACING "Class #id" ("ids"; "Class" when the
// track id is -1). Ids are the agent index.
visualization_msgs::MarkerArray toAgentMarkers(const std::vector<perception::AgentQuery>& agents,
                                               const std_msgs::Header& header, AgentColoring coloring);

// ---------------------------------------------------------------- latent guidance
// model::LatentGuidance <-> dh_vlm/LatentGuidance, field for field (header.stamp and frame_id
// are the core's stamp and frame_id; header.seq is left 0, ROS's own). No checks of content
// or tag here (GuidanceVerifier does them with the key) except the one the core type cannot
// hold: fromLatentGuidanceMsg throws dh_vlm::Error naming the message and "auth_tag" when the
// tag is not exactly 32 bytes.
dh_vlm::LatentGuidance toLatentGuidanceMsg(const model::LatentGuidance& guidance);
model::LatentGuidance fromLatentGuidanceMsg(const dh_vlm::LatentGuidance& msg);

}  // namespace rosglue
}  // namespace dh_vlm
