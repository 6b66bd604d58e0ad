// Core type <-> ROS message conversions (see include/dh_vlm/ros/conversions.h).
#include "dh_vlm/ros/conversions.h"

#include "dh_vlm/common/error.h"

#include <cv_bridge/cv_bridge.h>
#include <sensor_msgs/image_encodings.h>
#include <sensor_msgs/point_field_conversion.h>
#include <tf2_eigen/tf2_eigen.h>

#include <cmath>
#include <cstring>
#include <sstream>
#include <utility>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr std::size_t kXyziStep = 16;   // four float32
constexpr std::size_t kXyzitStep = 24;  // four float32 + one float64

sensor_msgs::PointField makeField(const std::string& name, std::uint32_t offset, std::uint8_t datatype)
{
  sensor_msgs::PointField field;
  field.name = name;
  field.offset = offset;
  field.datatype = datatype;
  field.count = 1;
  return field;
}

const sensor_msgs::PointField* findField(const sensor_msgs::PointCloud2& msg, const std::string& name)
{
  for (const auto& field : msg.fields)
  {
    if (field.name == name)
    {
      return &field;
    }
  }
  return nullptr;
}

}  // namespace

ros::Time timeFromMicroseconds(std::int64_t timestamp_us)
{
  if (timestamp_us < 0)
  {
    throw Error("", "timestamp", "negative timestamp " + std::to_string(timestamp_us) + " us");
  }
  ros::Time time;
  time.sec = static_cast<std::uint32_t>(timestamp_us / 1000000);
  time.nsec = static_cast<std::uint32_t>((timestamp_us % 1000000) * 1000);
  return time;
}

std::int64_t microsecondsFromTime(const ros::Time& time)
{
  // Round to the nearest microsecond: stamps that went through interpolation may be a few
  // nanoseconds off.
  return static_cast<std::int64_t>(time.sec) * 1000000 + (static_cast<std::int64_t>(time.nsec) + 500) / 1000;
}

geometry_msgs::Transform toTransformMsg(const Eigen::Isometry3d& transform)
{
  return tf2::eigenToTransform(transform).transform;
}

Eigen::Isometry3d fromTransformMsg(const geometry_msgs::Transform& transform)
{
  geometry_msgs::TransformStamped stamped;
  stamped.transform = transform;
  return tf2::transformToEigen(stamped);
}

geometry_msgs::TransformStamped toTransformStamped(const Eigen::Isometry3d& transform, const ros::Time& stamp,
                                                   const std::string& parent_frame, const std::string& child_frame)
{
  geometry_msgs::TransformStamped msg = tf2::eigenToTransform(transform);
  msg.header.stamp = stamp;
  msg.header.frame_id = parent_frame;
  msg.child_frame_id = child_frame;
  return msg;
}

sensor_msgs::PointCloud2 toPointCloud2(const data::PointCloud& cloud, const std_msgs::Header& header)
{
  cloud.checkConsistent("toPointCloud2");
  const bool with_time = cloud.hasTimestamp();
  sensor_msgs::PointCloud2 msg;
  msg.header = header;
  msg.height = 1;
  msg.width = static_cast<std::uint32_t>(cloud.size());
  msg.fields.push_back(makeField("x", 0, sensor_msgs::PointField::FLOAT32));
  msg.fields.push_back(makeField("y", 4, sensor_msgs::PointField::FLOAT32));
  msg.fields.push_back(makeField("z", 8, sensor_msgs::PointField::FLOAT32));
  msg.fields.push_back(makeField("intensity", 12, sensor_msgs::PointField::FLOAT32));
  if (with_time)
  {
    msg.fields.push_back(makeField("timestamp", 16, sensor_msgs::PointField::FLOAT64));
  }
  msg.is_bigendian = false;
  msg.point_step = static_cast<std::uint32_t>(with_time ? kXyzitStep : kXyziStep);
  msg.row_step = msg.point_step * msg.width;
  msg.is_dense = true;  // the PCD reader drops NaN points
  msg.data.resize(static_cast<std::size_t>(msg.row_step));
  std::uint8_t* out = msg.data.data();
  for (std::size_t i = 0; i < cloud.size(); ++i, out += msg.point_step)
  {
    std::memcpy(out, cloud.points[i].data(), 3 * sizeof(float));
    std::memcpy(out + 12, &cloud.intensity[i], sizeof(float));
    if (with_time)
    {
      std::memcpy(out + 16, &cloud.timestamp[i], sizeof(double));
    }
  }
  return msg;
}

data::PointCloud fromPointCloud2(const sensor_msgs::PointCloud2& msg)
{
  const std::string context = "PointCloud2 on frame '" + msg.header.frame_id + "'";
  const sensor_msgs::PointField* axes[3] = {findField(msg, "x"), findField(msg, "y"), findField(msg, "z")};
  const char* names[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a)
  {
    if (axes[a] == nullptr || axes[a]->datatype != sensor_msgs::PointField::FLOAT32)
    {
      throw Error(context, std::string("fields.") + names[a], "missing or not float32");
    }
  }
  const sensor_msgs::PointField* intensity = findField(msg, "intensity");
  if (intensity != nullptr && intensity->datatype != sensor_msgs::PointField::FLOAT32)
  {
    throw Error(context, "fields.intensity", "not float32");
  }
  const sensor_msgs::PointField* stamp = findField(msg, "timestamp");
  if (stamp != nullptr && stamp->datatype != sensor_msgs::PointField::FLOAT64)
  {
    throw Error(context, "fields.timestamp", "not float64");
  }
  if (msg.is_bigendian)
  {
    throw Error(context, "is_bigendian", "big-endian clouds are not supported");
  }
  const std::size_t n = static_cast<std::size_t>(msg.width) * msg.height;
  if (msg.data.size() < n * msg.point_step)
  {
    throw Error(context, "data",
                "holds " + std::to_string(msg.data.size()) + " bytes, expected " + std::to_string(n * msg.point_step));
  }
  data::PointCloud cloud;
  cloud.points.resize(n);
  cloud.intensity.assign(n, 0.0f);
  if (stamp != nullptr)
  {
    cloud.timestamp.resize(n);
  }
  for (std::size_t i = 0; i < n; ++i)
  {
    // Rows are contiguous for the clouds we write (row_step = point_step * width); use
    // row_step so that padded organised clouds read correctly too.
    const std::size_t row = msg.width == 0 ? 0 : i / msg.width;
    const std::size_t col = msg.width == 0 ? 0 : i % msg.width;
    const std::uint8_t* p = msg.data.data() + row * msg.row_step + col * msg.point_step;
    for (int a = 0; a < 3; ++a)
    {
      std::memcpy(&cloud.points[i][a], p + axes[a]->offset, sizeof(float));
    }
    if (intensity != nullptr)
    {
      std::memcpy(&cloud.intensity[i], p + intensity->offset, sizeof(float));
    }
    if (stamp != nullptr)
    {
      std::memcpy(&cloud.timestamp[i], p + stamp->offset, sizeof(double));
    }
  }
  return cloud;
}

sensor_msgs::Image toImageMsg(const cv::Mat& image, const std_msgs::Header& header)
{
  std::string encoding;
  if (image.type() == CV_8UC3)
  {
    encoding = sensor_msgs::image_encodings::BGR8;
  }
  else if (image.type() == CV_8UC1)
  {
    encoding = sensor_msgs::image_encodings::MONO8;
  }
  else
  {
    throw Error("", "image", "unsupported OpenCV type " + std::to_string(image.type()) + " (need 8UC3 or 8UC1)");
  }
  sensor_msgs::Image msg;
  cv_bridge::CvImage(header, encoding, image).toImageMsg(msg);
  return msg;
}

std_msgs::ColorRGBA classColor(data::ObjectClass cls, float alpha)
{
  std_msgs::ColorRGBA c;
  c.a = alpha;
  auto set = [&c](float r, float g, float b)
  {
    c.r = r;
    c.g = g;
    c.b = b;
  };
  switch (cls)
  {
    case data::ObjectClass::kCar:
      set(1.0f, 0.25f, 0.2f);
      break;
    case data::ObjectClass::kVan:
      set(1.0f, 0.5f, 0.1f);
      break;
    case data::ObjectClass::kTruck:
      set(0.8f, 0.1f, 0.5f);
      break;
    case data::ObjectClass::kBus:
      set(0.6f, 0.2f, 0.9f);
      break;
    case data::ObjectClass::kPedestrian:
      set(0.1f, 0.9f, 0.3f);
      break;
    case data::ObjectClass::kCyclist:
      set(0.1f, 0.8f, 0.9f);
      break;
    case data::ObjectClass::kMotorcyclist:
      set(0.2f, 0.5f, 1.0f);
      break;
    case data::ObjectClass::kTricyclist:
      set(0.4f, 0.7f, 1.0f);
      break;
    case data::ObjectClass::kBarrowlist:
      set(0.6f, 1.0f, 0.6f);
      break;
    case data::ObjectClass::kTrafficCone:
      set(1.0f, 0.9f, 0.1f);
      break;
    case data::ObjectClass::kUnknown:
      set(0.7f, 0.7f, 0.7f);
      break;
  }
  return c;
}

visualization_msgs::MarkerArray toBoxMarkers(const std::vector<data::Label>& labels, const std_msgs::Header& header)
{
  visualization_msgs::MarkerArray array;
  visualization_msgs::Marker clear;
  clear.header = header;
  clear.action = visualization_msgs::Marker::DELETEALL;
  array.markers.push_back(clear);

  // Edges of boxCorners(): bottom ring 0-3, top ring 4-7, verticals.
  static const int kEdges[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                                    {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
  for (std::size_t i = 0; i < labels.size(); ++i)
  {
    const data::Label& label = labels[i];
    const data::Box3d& box = label.box;
    const Eigen::Quaterniond q(Eigen::AngleAxisd(box.yaw, Eigen::Vector3d::UnitZ()));

    visualization_msgs::Marker cube;
    cube.header = header;
    cube.ns = "boxes";
    cube.id = static_cast<int>(i);
    cube.type = visualization_msgs::Marker::CUBE;
    cube.action = visualization_msgs::Marker::ADD;
    cube.pose.position.x = box.center.x();
    cube.pose.position.y = box.center.y();
    cube.pose.position.z = box.center.z();
    cube.pose.orientation.x = q.x();
    cube.pose.orientation.y = q.y();
    cube.pose.orientation.z = q.z();
    cube.pose.orientation.w = q.w();
    cube.scale.x = box.l;
    cube.scale.y = box.w;
    cube.scale.z = box.h;
    cube.color = classColor(label.type, 0.35f);
    array.markers.push_back(cube);

    visualization_msgs::Marker edges;
    edges.header = header;
    edges.ns = "edges";
    edges.id = static_cast<int>(i);
    edges.type = visualization_msgs::Marker::LINE_LIST;
    edges.action = visualization_msgs::Marker::ADD;
    edges.pose.orientation.w = 1.0;
    edges.scale.x = 0.08;  // line width (m)
    edges.color = classColor(label.type, 1.0f);
    const auto corners = data::boxCorners(box);
    for (const auto& edge : kEdges)
    {
      for (int end : edge)
      {
        geometry_msgs::Point p;
        p.x = corners[end].x();
        p.y = corners[end].y();
        p.z = corners[end].z();
        edges.points.push_back(p);
      }
    }
    array.markers.push_back(edges);

    visualization_msgs::Marker text;
    text.header = header;
    text.ns = "labels";
    text.id = static_cast<int>(i);
    text.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
    text.action = visualization_msgs::Marker::ADD;
    text.pose.position.x = box.center.x();
    text.pose.position.y = box.center.y();
    text.pose.position.z = box.center.z() + 0.5 * box.h + 0.6;
    text.pose.orientation.w = 1.0;
    text.scale.z = 1.0;  // text height (m)
    text.color.r = text.color.g = text.color.b = text.color.a = 1.0f;
    const std::string name = label.type_name.empty() ? data::objectClassName(label.type) : label.type_name;
    text.text = label.track_id.empty() ? name : name + " #" + label.track_id;
    array.markers.push_back(text);
  }
  return array;
}

std::uint8_t labelSeenBy(const data::Label& label, LabelSet set)
{
  constexpr std::uint8_t kVehicle = dh_vlm::GroundTruthObject::SEEN_BY_VEHICLE;
  constexpr std::uint8_t kInfrastructure = dh_vlm::GroundTruthObject::SEEN_BY_INFRASTRUCTURE;
  switch (set)
  {
    case LabelSet::kVehicle:
      return kVehicle;
    case LabelSet::kInfrastructure:
      return kInfrastructure;
    case LabelSet::kCooperative:
      break;
  }
  if (!label.has_cooperative)
  {
    return dh_vlm::GroundTruthObject::SEEN_BY_UNKNOWN;
  }
  const std::string& side = label.cooperative.from_side;
  if (side == "veh")
  {
    return kVehicle;
  }
  if (side == "inf")
  {
    return kInfrastructure;
  }
  if (side == "coop")
  {
    return kVehicle | kInfrastructure;
  }
  return dh_vlm::GroundTruthObject::SEEN_BY_UNKNOWN;
}

namespace
{
std::string headerContext(const std_msgs::Header& header)
{
  std::ostringstream s;
  s << "GroundTruthObjects (" << header.frame_id << ", " << header.stamp << ")";
  return s.str();
}

void requireBox(const data::Box3d& box, const std::string& context, const std::string& field)
{
  if (!box.center.allFinite() || !std::isfinite(box.yaw))
  {
    throw Error(context, field, "non-finite box centre or yaw");
  }
  for (const auto& [name, v] : {std::pair<const char*, double>{"length", box.l}, {"width", box.w}, {"height", box.h}})
  {
    if (!std::isfinite(v) || v < 0.0)
    {
      throw Error(context, field + "." + name, "expected a finite size >= 0, got " + std::to_string(v));
    }
  }
}
}  // namespace

dh_vlm::GroundTruthObjects toGroundTruthObjectsMsg(const std::vector<data::Label>& labels,
                                                    const std_msgs::Header& header, LabelSet set)
{
  dh_vlm::GroundTruthObjects msg;
  msg.header = header;
  msg.labels = static_cast<std::uint8_t>(set);
  msg.objects.reserve(labels.size());
  const std::string context = headerContext(header);
  for (std::size_t i = 0; i < labels.size(); ++i)
  {
    const data::Label& label = labels[i];
    requireBox(label.box, context, "objects[" + std::to_string(i) + "]");
    dh_vlm::GroundTruthObject o;
    o.class_name = label.type_name.empty() ? data::objectClassName(label.type) : label.type_name;
    o.track_id = label.track_id;
    o.center.x = label.box.center.x();
    o.center.y = label.box.center.y();
    o.center.z = label.box.center.z();
    o.length = label.box.l;
    o.width = label.box.w;
    o.height = label.box.h;
    o.yaw = label.box.yaw;
    o.seen_by = labelSeenBy(label, set);
    msg.objects.push_back(std::move(o));
  }
  return msg;
}

std::vector<GroundTruthObjectData> fromGroundTruthObjectsMsg(const dh_vlm::GroundTruthObjects& msg)
{
  const std::string context = headerContext(msg.header);
  if (msg.labels > dh_vlm::GroundTruthObjects::LABELS_INFRASTRUCTURE)
  {
    throw Error(context, "labels", "unknown label set " + std::to_string(msg.labels));
  }
  std::vector<GroundTruthObjectData> out;
  out.reserve(msg.objects.size());
  for (std::size_t i = 0; i < msg.objects.size(); ++i)
  {
    const dh_vlm::GroundTruthObject& o = msg.objects[i];
    const std::string field = "objects[" + std::to_string(i) + "]";
    GroundTruthObjectData d;
    d.type = data::parseObjectClass(o.class_name);
    // A label written as Unknown stays Unknown; any other unparsable name is an error, never a guess.
    if (d.type == data::ObjectClass::kUnknown && o.class_name != data::objectClassName(data::ObjectClass::kUnknown))
    {
      throw Error(context, field + ".class_name", "not a DAIR-V2X class: '" + o.class_name + "'");
    }
    d.class_name = o.class_name;
    d.track_id = o.track_id;
    d.box.center = Eigen::Vector3d(o.center.x, o.center.y, o.center.z);
    d.box.l = o.length;
    d.box.w = o.width;
    d.box.h = o.height;
    d.box.yaw = o.yaw;
    requireBox(d.box, context, field);
    if (o.seen_by > (dh_vlm::GroundTruthObject::SEEN_BY_VEHICLE | dh_vlm::GroundTruthObject::SEEN_BY_INFRASTRUCTURE))
    {
      throw Error(context, field + ".seen_by", "expected 0..3, got " + std::to_string(o.seen_by));
    }
    d.seen_by = o.seen_by;
    out.push_back(std::move(d));
  }
  return out;
}

nav_msgs::Path toPath(const data::EgoFuture& future, const std_msgs::Header& header, double step_s)
{
  nav_msgs::Path path;
  path.header = header;
  geometry_msgs::PoseStamped origin;
  origin.header = header;
  origin.pose.orientation.w = 1.0;
  path.poses.push_back(origin);
  for (std::size_t k = 0; k < future.xy.size() && k < future.valid.size(); ++k)
  {
    if (future.valid[k] == 0)
    {
      continue;
    }
    geometry_msgs::PoseStamped pose;
    pose.header = header;
    pose.header.stamp = header.stamp + ros::Duration(step_s * static_cast<double>(k + 1));
    pose.pose.position.x = future.xy[k].x();
    pose.pose.position.y = future.xy[k].y();
    const double yaw = k < future.yaw.size() ? future.yaw[k] : 0.0;
    pose.pose.orientation.z = std::sin(0.5 * yaw);
    pose.pose.orientation.w = std::cos(0.5 * yaw);
    path.poses.push_back(pose);
  }
  return path;
}

dh_vlm::DrivingCommand toDrivingCommandMsg(data::DrivingCommand command, double ego_speed_mps,
                                           const std_msgs::Header& header)
{
  dh_vlm::DrivingCommand msg;
  msg.header = header;
  msg.command = static_cast<std::uint8_t>(command);
  msg.ego_speed = static_cast<float>(ego_speed_mps);
  return msg;
}

}  // namespace rosglue
}  // namespace dh_vlm
