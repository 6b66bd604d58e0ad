// Perception queries <-> dh_vlm/PerceptionQueries, and agent boxes as rviz markers (see
// include/dh_vlm/ros/conversions.h).
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"

#include <cmath>
#include <limits>
#include <sstream>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
std::string messageContext(const std_msgs::Header& header)
{
  std::ostringstream out;
  out << "PerceptionQueries on frame '" << header.frame_id << "' at " << header.stamp.sec << "."
      << std::to_string(1000000000u + header.stamp.nsec).substr(1) << " s";
  return out.str();
}

bool finite(const Eigen::Vector3d& v)
{
  return v.allFinite();
}

void requireFinite(bool ok, const std::string& context, const std::string& field)
{
  if (!ok)
  {
    throw Error(context, field, "not finite");
  }
}

void checkFeature(const std::vector<float>& feature, int dim, const char* dim_name, const std::string& context,
                  const std::string& field)
{
  if (static_cast<long>(feature.size()) != dim)
  {
    throw Error(context, field,
                "holds " + std::to_string(feature.size()) + " floats, " + dim_name + " is " + std::to_string(dim));
  }
  for (std::size_t k = 0; k < feature.size(); ++k)
  {
    if (!std::isfinite(feature[k]))
    {
      throw Error(context, field + "[" + std::to_string(k) + "]", "not finite");
    }
  }
}

// The checks both directions share (the header states them).
void validate(const PerceptionQueriesData& q, const std::string& context)
{
  if (q.agent_feature_dim < 0)
  {
    throw Error(context, "agent_feature_dim", "negative: " + std::to_string(q.agent_feature_dim));
  }
  if (q.lane_feature_dim < 0)
  {
    throw Error(context, "lane_feature_dim", "negative: " + std::to_string(q.lane_feature_dim));
  }
  if (static_cast<int>(q.source) > 2)
  {
    throw Error(context, "source", "unknown source " + std::to_string(static_cast<int>(q.source)));
  }
  requireFinite(finite(q.sensor_velocity), context, "sensor_velocity");
  for (std::size_t i = 0; i < q.agents.size(); ++i)
  {
    const perception::AgentQuery& a = q.agents[i];
    const std::string at = "agents[" + std::to_string(i) + "]";
    if (static_cast<int>(a.source) > 2)
    {
      throw Error(context, at + ".source", "unknown source " + std::to_string(static_cast<int>(a.source)));
    }
    requireFinite(std::isfinite(a.score), context, at + ".score");
    requireFinite(finite(a.center), context, at + ".center");
    requireFinite(std::isfinite(a.length), context, at + ".length");
    requireFinite(std::isfinite(a.width), context, at + ".width");
    requireFinite(std::isfinite(a.height), context, at + ".height");
    requireFinite(std::isfinite(a.yaw), context, at + ".yaw");
    requireFinite(finite(a.velocity), context, at + ".velocity");
    checkFeature(a.feature, q.agent_feature_dim, "agent_feature_dim", context, at + ".feature");
  }
  for (std::size_t i = 0; i < q.lanes.size(); ++i)
  {
    const perception::LaneQuery& l = q.lanes[i];
    const std::string at = "lanes[" + std::to_string(i) + "]";
    for (std::size_t k = 0; k < l.centerline.size(); ++k)
    {
      requireFinite(finite(l.centerline[k]), context, at + ".centerline[" + std::to_string(k) + "]");
    }
    requireFinite(std::isfinite(l.length), context, at + ".length");
    requireFinite(std::isfinite(l.distance), context, at + ".distance");
    checkFeature(l.feature, q.lane_feature_dim, "lane_feature_dim", context, at + ".feature");
  }
}

geometry_msgs::Point toPointMsg(const Eigen::Vector3d& v)
{
  geometry_msgs::Point p;
  p.x = v.x();
  p.y = v.y();
  p.z = v.z();
  return p;
}

std_msgs::ColorRGBA sourceColor(perception::QuerySource source)
{
  std_msgs::ColorRGBA c;
  c.a = 1.0f;
  switch (source)
  {
    case perception::QuerySource::kVehicle:
      c.r = 0.2f;
      c.g = 0.55f;
      c.b = 1.0f;
      break;
    case perception::QuerySource::kInfrastructure:
      c.r = 1.0f;
      c.g = 0.55f;
      c.b = 0.0f;
      break;
    case perception::QuerySource::kFused:
      c.r = 0.2f;
      c.g = 1.0f;
      c.b = 0.3f;
      break;
  }
  return c;
}

}  // namespace

dh_vlm::PerceptionQueries toPerceptionQueriesMsg(const PerceptionQueriesData& queries, const std_msgs::Header& header)
{
  validate(queries, messageContext(header));
  dh_vlm::PerceptionQueries msg;
  msg.header = header;
  msg.boxes_stamp = queries.boxes_stamp;
  msg.sensor_velocity.x = queries.sensor_velocity.x();
  msg.sensor_velocity.y = queries.sensor_velocity.y();
  msg.sensor_velocity.z = queries.sensor_velocity.z();
  msg.sensor_velocity_known = queries.sensor_velocity_known;
  msg.source = static_cast<std::uint8_t>(queries.source);
  msg.agent_feature_dim = static_cast<std::uint32_t>(queries.agent_feature_dim);
  msg.lane_feature_dim = static_cast<std::uint32_t>(queries.lane_feature_dim);
  msg.agents.reserve(queries.agents.size());
  for (const perception::AgentQuery& a : queries.agents)
  {
    dh_vlm::AgentQuery m;
    m.track_id = a.track_id;
    m.source = static_cast<std::uint8_t>(a.source);
    m.category = a.category;
    m.score = a.score;
    m.center = toPointMsg(a.center);
    m.length = a.length;
    m.width = a.width;
    m.height = a.height;
    m.yaw = a.yaw;
    m.velocity.x = a.velocity.x();
    m.velocity.y = a.velocity.y();
    m.velocity.z = a.velocity.z();
    m.feature = a.feature;
    msg.agents.push_back(std::move(m));
  }
  msg.lanes.reserve(queries.lanes.size());
  for (const perception::LaneQuery& l : queries.lanes)
  {
    dh_vlm::LaneQuery m;
    m.lane_id = l.lane_id;
    m.lane_type = l.lane_type;
    m.turn_direction = l.turn_direction;
    m.is_intersection = l.is_intersection;
    m.has_traffic_control = l.has_traffic_control;
    for (const auto& p : l.centerline)
    {
      m.centerline.push_back(toPointMsg(p));
    }
    m.length = static_cast<float>(l.length);
    m.distance = static_cast<float>(l.distance);
    m.feature = l.feature;
    msg.lanes.push_back(std::move(m));
  }
  return msg;
}

PerceptionQueriesData fromPerceptionQueriesMsg(const dh_vlm::PerceptionQueries& msg)
{
  const std::string context = messageContext(msg.header);
  constexpr std::uint32_t kMaxDim = static_cast<std::uint32_t>(std::numeric_limits<int>::max());
  if (msg.agent_feature_dim > kMaxDim)
  {
    throw Error(context, "agent_feature_dim", "too large: " + std::to_string(msg.agent_feature_dim));
  }
  if (msg.lane_feature_dim > kMaxDim)
  {
    throw Error(context, "lane_feature_dim", "too large: " + std::to_string(msg.lane_feature_dim));
  }
  PerceptionQueriesData q;
  q.source = static_cast<perception::QuerySource>(msg.source);
  q.boxes_stamp = msg.boxes_stamp;
  q.sensor_velocity = Eigen::Vector3d(msg.sensor_velocity.x, msg.sensor_velocity.y, msg.sensor_velocity.z);
  q.sensor_velocity_known = msg.sensor_velocity_known;
  q.agent_feature_dim = static_cast<int>(msg.agent_feature_dim);
  q.lane_feature_dim = static_cast<int>(msg.lane_feature_dim);
  q.agents.reserve(msg.agents.size());
  for (const dh_vlm::AgentQuery& m : msg.agents)
  {
    perception::AgentQuery a;
    a.track_id = m.track_id;
    a.source = static_cast<perception::QuerySource>(m.source);
    a.category = m.category;
    a.score = m.score;
    a.center = Eigen::Vector3d(m.center.x, m.center.y, m.center.z);
    a.length = m.length;
    a.width = m.width;
    a.height = m.height;
    a.yaw = m.yaw;
    a.velocity = Eigen::Vector3d(m.velocity.x, m.velocity.y, m.velocity.z);
    a.feature = m.feature;
    q.agents.push_back(std::move(a));
  }
  q.lanes.reserve(msg.lanes.size());
  for (const dh_vlm::LaneQuery& m : msg.lanes)
  {
    perception::LaneQuery l;
    l.lane_id = m.lane_id;
    l.lane_type = m.lane_type;
    l.turn_direction = m.turn_direction;
    l.is_intersection = m.is_intersection;
    l.has_traffic_control = m.has_traffic_control;
    for (const auto& p : m.centerline)
    {
      l.centerline.emplace_back(p.x, p.y, p.z);
    }
    l.length = m.length;
    l.distance = m.distance;
    l.feature = m.feature;
    q.lanes.push_back(std::move(l));
  }
  validate(q, context);
  return q;
}

visualization_msgs::MarkerArray toAgentMarkers(const std::vector<perception::AgentQuery>& agents,
                                               const std_msgs::Header& header, AgentColoring coloring)
{
  visualization_msgs::MarkerArray array;
  visualization_msgs::Marker clear;
  clear.header = header;
  clear.action = visualization_msgs::Marker::DELETEALL;
  array.markers.push_back(clear);
  static const int kEdges[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                                    {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
  for (std::size_t i = 0; i < agents.size(); ++i)
  {
    const perception::AgentQuery& a = agents[i];
    data::Box3d box;
    box.center = a.center;
    box.l = a.length;
    box.w = a.width;
    box.h = a.height;
    box.yaw = a.yaw;
    if (!box.center.allFinite() || !std::isfinite(box.l) || !std::isfinite(box.w) || !std::isfinite(box.h) ||
        !std::isfinite(box.yaw))
    {
      continue;  // rviz rejects a marker with NaN; the queries carry the error
    }
    const std_msgs::ColorRGBA color = coloring == AgentColoring::kBySource
                                          ? sourceColor(a.source)
                                          : classColor(data::parseObjectClass(a.category), 1.0f);
    visualization_msgs::Marker edges;
    edges.header = header;
    edges.ns = "boxes";
    edges.id = static_cast<int>(i);
    edges.type = visualization_msgs::Marker::LINE_LIST;
    edges.action = visualization_msgs::Marker::ADD;
    edges.pose.orientation.w = 1.0;
    edges.scale.x = 0.1;  // line width (m)
    edges.color = color;
    const auto corners = data::boxCorners(box);
    for (const auto& edge : kEdges)
    {
      for (int end : edge)
      {
        edges.points.push_back(toPointMsg(corners[end]));
      }
    }
    array.markers.push_back(edges);

    visualization_msgs::Marker text;
    text.header = header;
    text.ns = "ids";
    text.id = static_cast<int>(i);
    text.type = visualization_msgs::Marker::TEXT_VIEW_FACING;
    text.action = visualization_msgs::Marker::ADD;
    text.pose.position = toPointMsg(box.center);
    text.pose.position.z += 0.5 * box.h + 0.6;
    text.pose.orientation.w = 1.0;
    text.scale.z = 0.9;  // text height (m)
    text.color = color;
    const std::string name = a.category.empty() ? "Unknown" : a.category;
    text.text = a.track_id >= 0 ? name + " #" + std::to_string(a.track_id) : name;
    array.markers.push_back(text);
  }
  return array;
}

}  // namespace rosglue
}  // namespace dh_vlm
