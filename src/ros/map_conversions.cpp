// HD map <-> dh_vlm/HdMap and the map's rviz line lists (see include/dh_vlm/ros/conversions.h).
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"

#include <cmath>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
geometry_msgs::Point toPoint(const Eigen::Vector2d& p, double z = 0.0)
{
  geometry_msgs::Point q;
  q.x = p.x();
  q.y = p.y();
  q.z = z;
  return q;
}

std::vector<geometry_msgs::Point> toPoints(const std::vector<Eigen::Vector2d>& points)
{
  std::vector<geometry_msgs::Point> out;
  out.reserve(points.size());
  for (const auto& p : points)
  {
    out.push_back(toPoint(p));
  }
  return out;
}

// The map is 2-D: z is dropped (a message from elsewhere may carry any z).
std::vector<Eigen::Vector2d> fromPoints(const std::vector<geometry_msgs::Point>& points, const std::string& context,
                                        const std::string& field)
{
  std::vector<Eigen::Vector2d> out;
  out.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i)
  {
    if (!std::isfinite(points[i].x) || !std::isfinite(points[i].y))
    {
      throw Error(context, field + "[" + std::to_string(i) + "]", "non-finite coordinate");
    }
    out.emplace_back(points[i].x, points[i].y);
  }
  return out;
}

dh_vlm::MapPolygon toPolygonMsg(const data::MapPolygon& polygon)
{
  dh_vlm::MapPolygon msg;
  msg.id = polygon.id;
  msg.points = toPoints(polygon.points);
  return msg;
}

std::vector<data::MapPolygon> fromPolygonMsgs(const std::vector<dh_vlm::MapPolygon>& msgs, const std::string& context,
                                              const std::string& field)
{
  std::vector<data::MapPolygon> out;
  out.reserve(msgs.size());
  for (std::size_t i = 0; i < msgs.size(); ++i)
  {
    const std::string at = field + "[" + std::to_string(i) + "]";
    if (msgs[i].id.empty())
    {
      throw Error(context, at + ".id", "empty id");
    }
    data::MapPolygon polygon;
    polygon.id = msgs[i].id;
    polygon.points = fromPoints(msgs[i].points, context, at + ".points");
    out.push_back(std::move(polygon));
  }
  return out;
}

std_msgs::ColorRGBA rgba(float r, float g, float b, float a)
{
  std_msgs::ColorRGBA c;
  c.r = r;
  c.g = g;
  c.b = b;
  c.a = a;
  return c;
}

// A LINE_LIST of the given polylines (closed rings when `closed`); nullopt-like empty marker
// (no points) when there is nothing to draw.
visualization_msgs::Marker lineList(const std::vector<const std::vector<Eigen::Vector2d>*>& lines, bool closed,
                                    const std::string& ns, const std_msgs::ColorRGBA& color, double width,
                                    const std_msgs::Header& header, double z)
{
  visualization_msgs::Marker marker;
  marker.header = header;
  marker.ns = ns;
  marker.id = 0;
  marker.type = visualization_msgs::Marker::LINE_LIST;
  marker.action = visualization_msgs::Marker::ADD;
  marker.pose.orientation.w = 1.0;
  marker.scale.x = width;
  marker.color = color;
  for (const auto* line : lines)
  {
    const std::size_t n = line->size();
    if (n < 2)
    {
      continue;
    }
    const std::size_t segments = closed && n > 2 ? n : n - 1;
    for (std::size_t i = 0; i < segments; ++i)
    {
      marker.points.push_back(toPoint((*line)[i], z));
      marker.points.push_back(toPoint((*line)[(i + 1) % n], z));
    }
  }
  return marker;
}

}  // namespace

dh_vlm::HdMap toHdMapMsg(const data::HdMap& map, const std_msgs::Header& header)
{
  dh_vlm::HdMap msg;
  msg.header = header;
  msg.location = map.location;
  msg.lanes.reserve(map.lanes.size());
  for (const data::MapLane& lane : map.lanes)
  {
    dh_vlm::MapLane l;
    l.id = lane.id;
    l.lane_type = lane.lane_type;
    l.turn_direction = lane.turn_direction;
    l.is_intersection = lane.is_intersection;
    l.has_traffic_control = lane.has_traffic_control;
    l.centerline = toPoints(lane.centerline);
    l.left_boundary = toPoints(lane.left_boundary);
    l.right_boundary = toPoints(lane.right_boundary);
    l.predecessors = lane.predecessors;
    l.successors = lane.successors;
    l.l_neighbor_id = lane.l_neighbor_id;
    l.r_neighbor_id = lane.r_neighbor_id;
    msg.lanes.push_back(std::move(l));
  }
  for (const auto& p : map.stop_lines)
  {
    msg.stop_lines.push_back(toPolygonMsg(p));
  }
  for (const auto& p : map.crosswalks)
  {
    msg.crosswalks.push_back(toPolygonMsg(p));
  }
  for (const auto& p : map.junctions)
  {
    msg.junctions.push_back(toPolygonMsg(p));
  }
  return msg;
}

data::HdMap fromHdMapMsg(const dh_vlm::HdMap& msg)
{
  const std::string context = "HdMap '" + msg.location + "' on frame '" + msg.header.frame_id + "'";
  data::HdMap map;
  map.location = msg.location;
  map.lanes.reserve(msg.lanes.size());
  for (std::size_t i = 0; i < msg.lanes.size(); ++i)
  {
    const dh_vlm::MapLane& l = msg.lanes[i];
    const std::string at = "lanes[" + std::to_string(i) + "]";
    if (l.id.empty())
    {
      throw Error(context, at + ".id", "empty id");
    }
    data::MapLane lane;
    lane.id = l.id;
    lane.lane_type = l.lane_type;
    lane.turn_direction = l.turn_direction;
    lane.is_intersection = l.is_intersection;
    lane.has_traffic_control = l.has_traffic_control;
    lane.centerline = fromPoints(l.centerline, context, at + ".centerline");
    lane.left_boundary = fromPoints(l.left_boundary, context, at + ".left_boundary");
    lane.right_boundary = fromPoints(l.right_boundary, context, at + ".right_boundary");
    lane.predecessors = l.predecessors;
    lane.successors = l.successors;
    lane.l_neighbor_id = l.l_neighbor_id;
    lane.r_neighbor_id = l.r_neighbor_id;
    map.lanes.push_back(std::move(lane));
  }
  map.stop_lines = fromPolygonMsgs(msg.stop_lines, context, "stop_lines");
  map.crosswalks = fromPolygonMsgs(msg.crosswalks, context, "crosswalks");
  map.junctions = fromPolygonMsgs(msg.junctions, context, "junctions");
  return map;
}

visualization_msgs::MarkerArray toMapMarkers(const data::HdMap& map, const std_msgs::Header& header, double z_offset)
{
  std::vector<const std::vector<Eigen::Vector2d>*> centerlines;
  std::vector<const std::vector<Eigen::Vector2d>*> boundaries;
  for (const data::MapLane& lane : map.lanes)
  {
    centerlines.push_back(&lane.centerline);
    boundaries.push_back(&lane.left_boundary);
    boundaries.push_back(&lane.right_boundary);
  }
  auto pointsOf = [](const std::vector<data::MapPolygon>& polygons)
  {
    std::vector<const std::vector<Eigen::Vector2d>*> out;
    for (const auto& p : polygons)
    {
      out.push_back(&p.points);
    }
    return out;
  };
  visualization_msgs::MarkerArray array;
  const visualization_msgs::Marker markers[] = {
      lineList(centerlines, false, "lane_centerlines", rgba(0.55f, 0.55f, 0.6f, 0.8f), 0.1, header, z_offset),
      lineList(boundaries, false, "lane_boundaries", rgba(0.95f, 0.95f, 0.95f, 0.9f), 0.12, header, z_offset),
      lineList(pointsOf(map.stop_lines), false, "stop_lines", rgba(1.0f, 0.2f, 0.2f, 1.0f), 0.3, header, z_offset),
      lineList(pointsOf(map.crosswalks), true, "crosswalks", rgba(1.0f, 0.85f, 0.1f, 0.9f), 0.2, header, z_offset),
      lineList(pointsOf(map.junctions), true, "junctions", rgba(0.3f, 0.5f, 1.0f, 0.8f), 0.2, header, z_offset),
  };
  for (const auto& m : markers)
  {
    if (!m.points.empty())
    {
      array.markers.push_back(m);
    }
  }
  return array;
}

}  // namespace rosglue
}  // namespace dh_vlm
