// Conversions between the ROS-free core types (dh_vlm::data) and ROS messages: rigid
// transforms, point clouds, images, ground-truth box markers, the ego's future path and the
// driving command. The only place where core structs meet message types.
#pragma once

#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/types.h"

#include <dh_vlm/DrivingCommand.h>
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

// The ego's future as a Path in header.frame_id (the current vehicle LiDAR frame): the
// current pose (origin) first, then each valid waypoint in step order, stamped
// header.stamp + k * step_s. Invalid steps are left out.
nav_msgs::Path toPath(const data::EgoFuture& future, const std_msgs::Header& header, double step_s = 0.5);

dh_vlm::DrivingCommand toDrivingCommandMsg(data::DrivingCommand command, double ego_speed_mps,
                                           const std_msgs::Header& header);

}  // namespace rosglue
}  // namespace dh_vlm
