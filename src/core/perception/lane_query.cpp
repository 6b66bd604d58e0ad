// Lane and map element queries from the HD map: BEV radius selection, equal arc-length
// resampling, world -> sensor transform and the fixed feature layouts of lane_query.h.
#include "dh_vlm/perception/lane_query.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
float finiteOr0(double x)
{
  return std::isfinite(x) ? static_cast<float>(x) : 0.0f;
}

bool allFinite(const std::vector<Eigen::Vector2d>& points)
{
  for (const Eigen::Vector2d& p : points)
  {
    if (!p.allFinite())
    {
      return false;
    }
  }
  return true;
}

double pointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

double polylineDistance(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& line, bool closed)
{
  if (line.size() == 1)
  {
    return (line[0] - p).norm();
  }
  double best = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i + 1 < line.size(); ++i)
  {
    best = std::min(best, pointSegmentDistance(p, line[i], line[i + 1]));
  }
  if (closed && line.size() > 2)
  {
    best = std::min(best, pointSegmentDistance(p, line.back(), line.front()));
  }
  return best;
}

// Even-odd rule; the boundary itself counts through the distance test instead.
bool insidePolygon(const Eigen::Vector2d& p, const std::vector<Eigen::Vector2d>& poly)
{
  bool inside = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++)
  {
    const Eigen::Vector2d& a = poly[i];
    const Eigen::Vector2d& b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()))
    {
      const double x = a.x() + (p.y() - a.y()) * (b.x() - a.x()) / (b.y() - a.y());
      if (p.x() < x)
      {
        inside = !inside;
      }
    }
  }
  return inside;
}

std::vector<Eigen::Vector3d> toSensor(const std::vector<Eigen::Vector2d>& world_points,
                                      const Eigen::Isometry3d& world_to_sensor, double map_z)
{
  std::vector<Eigen::Vector3d> out;
  out.reserve(world_points.size());
  for (const Eigen::Vector2d& p : world_points)
  {
    out.push_back(world_to_sensor * Eigen::Vector3d(p.x(), p.y(), map_z));
  }
  return out;
}

void writePoints(const std::vector<Eigen::Vector3d>& points, float* out)
{
  for (int i = 0; i < kLanePoints; ++i)
  {
    if (i < static_cast<int>(points.size()))
    {
      out[2 * i + 0] = finiteOr0(points[i].x() / 100.0);
      out[2 * i + 1] = finiteOr0(points[i].y() / 100.0);
    }
  }
}

int laneTypeIndex(const std::string& type)
{
  if (type == "CITY_DRIVING")
  {
    return 0;
  }
  if (type == "BIKING")
  {
    return 1;
  }
  if (type == "LEFT_TURN_WAITING_ZONE")
  {
    return 2;
  }
  return 3;
}

int turnDirectionIndex(const std::string& turn)
{
  if (turn == "NO_TURN")
  {
    return 0;
  }
  if (turn == "LEFT")
  {
    return 1;
  }
  if (turn == "RIGHT")
  {
    return 2;
  }
  if (turn == "U_TURN")
  {
    return 3;
  }
  return 4;
}

// Keeps the `limit` nearest (0: all), ties by id so the order never depends on the map's.
template <typename Query>
void sortAndLimit(std::vector<Query>& queries, int limit, std::string Query::*id)
{
  std::sort(queries.begin(), queries.end(),
            [id](const Query& a, const Query& b)
            { return a.distance != b.distance ? a.distance < b.distance : a.*id < b.*id; });
  if (limit > 0 && static_cast<int>(queries.size()) > limit)
  {
    queries.resize(limit);
  }
}

void addElements(const std::vector<data::MapPolygon>& elements, MapElementKind kind, bool closed,
                 const Eigen::Vector2d& sensor_xy, const Eigen::Isometry3d& world_to_sensor,
                 const LaneQueryConfig& config, std::vector<MapElementQuery>& out, int& skipped)
{
  for (const data::MapPolygon& e : elements)
  {
    if (e.points.empty() || !allFinite(e.points))
    {
      ++skipped;
      continue;
    }
    double distance = polylineDistance(sensor_xy, e.points, closed);
    if (closed && e.points.size() > 2 && insidePolygon(sensor_xy, e.points))
    {
      distance = 0.0;
    }
    if (!(distance <= config.radius))
    {
      continue;
    }
    std::vector<Eigen::Vector2d> line = e.points;
    if (closed && line.size() > 2)
    {
      line.push_back(line.front());
    }
    MapElementQuery q;
    q.id = e.id;
    q.kind = kind;
    q.length = polylineLength(line);
    q.distance = distance;
    std::vector<Eigen::Vector2d> resampled;
    if (closed && line.size() > 2)
    {
      // One more sample than wanted, then the closing point (a repeat of the first) dropped,
      // so the kLanePoints samples are evenly spread around the whole loop.
      resampled = resamplePolyline(line, kLanePoints + 1);
      resampled.pop_back();
    }
    else
    {
      resampled = resamplePolyline(line, kLanePoints);
    }
    q.points = toSensor(resampled, world_to_sensor, config.map_z);
    const std::array<float, kMapElementFeatureDim> f = mapElementFeature(q);
    q.feature.assign(f.begin(), f.end());
    out.push_back(std::move(q));
  }
  sortAndLimit(out, config.max_elements, &MapElementQuery::id);
}

}  // namespace

double polylineLength(const std::vector<Eigen::Vector2d>& polyline)
{
  double length = 0.0;
  for (size_t i = 0; i + 1 < polyline.size(); ++i)
  {
    length += (polyline[i + 1] - polyline[i]).norm();
  }
  return length;
}

std::vector<Eigen::Vector2d> resamplePolyline(const std::vector<Eigen::Vector2d>& polyline, int count)
{
  if (polyline.empty())
  {
    throw Error("", "polyline", "empty polyline cannot be resampled");
  }
  if (count < 2)
  {
    throw Error("", "count", "need at least 2 points to keep both endpoints, got " + std::to_string(count));
  }
  const double total = polylineLength(polyline);
  if (!(total > 0.0))
  {
    return std::vector<Eigen::Vector2d>(count, polyline.front());
  }
  std::vector<Eigen::Vector2d> out;
  out.reserve(count);
  out.push_back(polyline.front());
  size_t seg = 0;
  double seg_start = 0.0;  // arc length at polyline[seg]
  for (int k = 1; k + 1 < count; ++k)
  {
    const double s = total * k / (count - 1);
    while (seg + 1 < polyline.size() - 1 && seg_start + (polyline[seg + 1] - polyline[seg]).norm() < s)
    {
      seg_start += (polyline[seg + 1] - polyline[seg]).norm();
      ++seg;
    }
    const double seg_len = (polyline[seg + 1] - polyline[seg]).norm();
    const double t = seg_len > 0.0 ? std::clamp((s - seg_start) / seg_len, 0.0, 1.0) : 0.0;
    out.push_back(polyline[seg] + t * (polyline[seg + 1] - polyline[seg]));
  }
  // The last point exactly, not as the sum of rounded segment lengths.
  out.push_back(polyline.back());
  return out;
}

std::array<float, kLaneFeatureDim> laneFeature(const LaneQuery& lane)
{
  namespace f = lane_feature;
  std::array<float, kLaneFeatureDim> v{};
  writePoints(lane.centerline, v.data() + f::kPoints);
  v[f::kLaneType + laneTypeIndex(lane.lane_type)] = 1.0f;
  v[f::kTurnDirection + turnDirectionIndex(lane.turn_direction)] = 1.0f;
  v[f::kInJunction] = lane.is_intersection ? 1.0f : 0.0f;
  v[f::kTrafficControl] = lane.has_traffic_control ? 1.0f : 0.0f;
  v[f::kLength] = finiteOr0(lane.length / 100.0);
  return v;
}

std::array<float, kMapElementFeatureDim> mapElementFeature(const MapElementQuery& element)
{
  namespace f = map_element_feature;
  std::array<float, kMapElementFeatureDim> v{};
  writePoints(element.points, v.data() + f::kPoints);
  v[f::kKind + static_cast<int>(element.kind)] = 1.0f;
  v[f::kLength] = finiteOr0(element.length / 100.0);
  return v;
}

MapQueries makeMapQueries(const data::HdMap& map, const Eigen::Isometry3d& sensor_to_world,
                          const LaneQueryConfig& config)
{
  if (!sensor_to_world.matrix().allFinite())
  {
    throw Error("", "sensor_to_world", "transform has a non-finite entry");
  }
  const Eigen::Isometry3d world_to_sensor = sensor_to_world.inverse();
  const Eigen::Vector2d sensor_xy = sensor_to_world.translation().head<2>();
  LaneQueryConfig c = config;
  if (std::isfinite(config.sensor_height))
  {
    c.map_z = sensor_to_world.translation().z() - config.sensor_height;
  }
  MapQueries out;
  for (const data::MapLane& lane : map.lanes)
  {
    if (lane.centerline.empty() || !allFinite(lane.centerline))
    {
      ++out.skipped_invalid;
      continue;
    }
    const double distance = polylineDistance(sensor_xy, lane.centerline, false);
    if (!(distance <= c.radius))
    {
      continue;
    }
    LaneQuery q;
    q.lane_id = lane.id;
    q.lane_type = lane.lane_type;
    q.turn_direction = lane.turn_direction;
    q.is_intersection = lane.is_intersection;
    q.has_traffic_control = lane.has_traffic_control;
    q.length = polylineLength(lane.centerline);
    q.distance = distance;
    q.centerline = toSensor(resamplePolyline(lane.centerline, kLanePoints), world_to_sensor, c.map_z);
    const std::array<float, kLaneFeatureDim> f = laneFeature(q);
    q.feature.assign(f.begin(), f.end());
    out.lanes.push_back(std::move(q));
  }
  sortAndLimit(out.lanes, c.max_elements, &LaneQuery::lane_id);
  addElements(map.stop_lines, MapElementKind::kStopLine, false, sensor_xy, world_to_sensor, c, out.stop_lines,
              out.skipped_invalid);
  addElements(map.crosswalks, MapElementKind::kCrosswalk, true, sensor_xy, world_to_sensor, c, out.crosswalks,
              out.skipped_invalid);
  addElements(map.junctions, MapElementKind::kJunction, true, sensor_xy, world_to_sensor, c, out.junctions,
              out.skipped_invalid);
  return out;
}

std::vector<LaneQuery> makeLaneQueries(const data::HdMap& map, const Eigen::Isometry3d& sensor_to_world,
                                       const LaneQueryConfig& config)
{
  return makeMapQueries(map, sensor_to_world, config).lanes;
}

LaneQuery transformLaneQuery(const LaneQuery& lane, const Eigen::Isometry3d& new_from_old)
{
  LaneQuery out = lane;
  for (Eigen::Vector3d& p : out.centerline)
  {
    p = new_from_old * p;
  }
  const std::array<float, kLaneFeatureDim> f = laneFeature(out);
  out.feature.assign(f.begin(), f.end());
  return out;
}

}  // namespace perception
}  // namespace dh_vlm
