// HD map files of V2X-Seq-SPD (maps/{location}.json).
#include "dh_vlm/data/hd_map.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>

namespace dh_vlm
{
namespace data
{
using detail::Json;

namespace
{
std::vector<Eigen::Vector2d> parsePoints(const Json& v, const std::string& path, const std::string& field)
{
  if (!v.is_array())
    throw Error(path, field, "expected a list of points");
  std::vector<Eigen::Vector2d> out;
  out.reserve(v.size());
  for (std::size_t i = 0; i < v.size(); ++i)
  {
    const std::string f = detail::indexField(field, i);
    const Json& p = v[i];
    if (p.is_string())
      out.push_back(parseMapPoint(p.get<std::string>(), path, f));
    else if (p.is_array() && (p.size() == 2 || p.size() == 3))
      out.emplace_back(detail::toNumber(p[0], path, f + "[0]"), detail::toNumber(p[1], path, f + "[1]"));
    else
      throw Error(path, f, "expected \"(x, y)\" or [x, y], got " + p.dump());
  }
  return out;
}

std::vector<std::string> parseIds(const Json& obj, const std::string& key, const std::string& path,
                                  const std::string& parent)
{
  std::vector<std::string> out;
  if (!detail::hasMember(obj, key))
    return out;
  const Json& v = obj.at(key);
  const std::string f = detail::joinField(parent, key);
  if (!v.is_array())
    throw Error(path, f, "expected a list of ids");
  for (std::size_t i = 0; i < v.size(); ++i)
    out.push_back(detail::toString(v[i], path, detail::indexField(f, i)));
  return out;
}

bool parseBool(const Json& obj, const std::string& key, const std::string& path, const std::string& parent)
{
  if (!detail::hasMember(obj, key))
    return false;
  const Json& v = obj.at(key);
  if (v.is_boolean())
    return v.get<bool>();
  if (v.is_number())
    return v.get<double>() != 0.0;
  if (v.is_string())
  {
    std::string s = v.get<std::string>();
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
    if (s == "true" || s == "1" || s == "yes")
      return true;
    if (s == "false" || s == "0" || s == "no" || s.empty())
      return false;
  }
  throw Error(path, detail::joinField(parent, key), "expected a boolean, got " + v.dump());
}

// Neighbour ids: absent, null, "None" and "" all mean no neighbour.
std::string neighbour(const Json& obj, const std::string& key, const std::string& path, const std::string& parent)
{
  const std::string s = detail::optionalStringAt(obj, key, path, parent);
  return s == "None" ? std::string() : s;
}

const Json* section(const Json& j, const std::string& key, const std::string& path)
{
  if (!detail::hasMember(j, key))
    return nullptr;
  const Json& s = j.at(key);
  if (!s.is_object())
    throw Error(path, key, "expected an object of id -> element");
  return &s;
}

std::vector<MapPolygon> parsePolygons(const Json& j, const std::string& key, const std::string& point_key,
                                      const std::string& path)
{
  std::vector<MapPolygon> out;
  const Json* s = section(j, key, path);
  if (s == nullptr)
    return out;
  for (auto it = s->begin(); it != s->end(); ++it)
  {
    const std::string parent = key + "." + it.key();
    MapPolygon p;
    p.id = it.key();
    p.points =
        parsePoints(detail::member(it.value(), point_key, path, parent), path, detail::joinField(parent, point_key));
    out.push_back(std::move(p));
  }
  return out;
}

Json pointsToJson(const std::vector<Eigen::Vector2d>& pts)
{
  Json a = Json::array();
  for (const auto& p : pts)
    a.push_back(formatMapPoint(p));
  return a;
}
}  // namespace

const MapLane* HdMap::findLane(const std::string& id) const
{
  for (const auto& lane : lanes)
    if (lane.id == id)
      return &lane;
  return nullptr;
}

Eigen::Vector2d parseMapPoint(const std::string& text, const std::string& file, const std::string& field)
{
  std::string s = text;
  for (char& c : s)
    if (c == '(' || c == ')' || c == ',')
      c = ' ';
  double x = 0.0;
  double y = 0.0;
  double z = 0.0;
  int consumed = 0;
  const int n = std::sscanf(s.c_str(), " %lf %lf %n", &x, &y, &consumed);
  if (n < 2)
    throw Error(file, field, "expected \"(x, y)\", got \"" + text + "\"");
  std::string rest = s.substr(static_cast<std::size_t>(consumed));
  if (!rest.empty())
  {
    int more = 0;
    if (std::sscanf(rest.c_str(), " %lf %n", &z, &more) < 1 ||
        rest.find_first_not_of(' ', static_cast<std::size_t>(more)) != std::string::npos)
      throw Error(file, field, "expected \"(x, y)\", got \"" + text + "\"");
  }
  return Eigen::Vector2d(x, y);
}

std::string formatMapPoint(const Eigen::Vector2d& p)
{
  char buf[96];
  std::snprintf(buf, sizeof(buf), "(%.17g, %.17g)", p.x(), p.y());
  return buf;
}

HdMap readHdMap(const std::string& path)
{
  const Json j = detail::readJsonFile(path);
  if (!j.is_object())
    throw Error(path, "", "expected a JSON object with LANE / JUNCTION / CROSSWALK sections");
  HdMap map;
  map.location = std::filesystem::path(path).stem().string();
  if (const Json* lanes = section(j, "LANE", path))
  {
    for (auto it = lanes->begin(); it != lanes->end(); ++it)
    {
      const std::string parent = "LANE." + it.key();
      const Json& e = it.value();
      if (!e.is_object())
        throw Error(path, parent, "expected a lane object");
      MapLane lane;
      lane.id = it.key();
      lane.lane_type = detail::optionalStringAt(e, "lane_type", path, parent);
      lane.turn_direction = detail::optionalStringAt(e, "turn_direction", path, parent);
      lane.is_intersection = parseBool(e, "is_intersection", path, parent);
      lane.has_traffic_control = parseBool(e, "has_traffic_control", path, parent);
      for (const auto& [key, dst] :
           {std::pair<const char*, std::vector<Eigen::Vector2d>*>{"centerline", &lane.centerline},
            {"left_boundary", &lane.left_boundary},
            {"right_boundary", &lane.right_boundary}})
        if (detail::hasMember(e, key))
          *dst = parsePoints(e.at(key), path, detail::joinField(parent, key));
      if (lane.centerline.empty() && lane.left_boundary.empty() && lane.right_boundary.empty())
        throw Error(path, parent, "lane without centerline or boundaries");
      lane.predecessors = parseIds(e, "predecessors", path, parent);
      lane.successors = parseIds(e, "successors", path, parent);
      lane.l_neighbor_id = neighbour(e, "l_neighbor_id", path, parent);
      lane.r_neighbor_id = neighbour(e, "r_neighbor_id", path, parent);
      map.lanes.push_back(std::move(lane));
    }
  }
  map.junctions = parsePolygons(j, "JUNCTION", "polygon", path);
  map.crosswalks = parsePolygons(j, "CROSSWALK", "polygon", path);
  map.stop_lines = parsePolygons(j, "STOPLINE", "centerline", path);
  // nlohmann's object iteration is already sorted by key.
  return map;
}

void writeHdMap(const std::string& path, const HdMap& map)
{
  Json j;
  Json lanes = Json::object();
  for (const MapLane& lane : map.lanes)
  {
    Json e;
    e["lane_type"] = lane.lane_type;
    e["turn_direction"] = lane.turn_direction;
    e["is_intersection"] = lane.is_intersection;
    e["has_traffic_control"] = lane.has_traffic_control;
    e["centerline"] = pointsToJson(lane.centerline);
    e["left_boundary"] = pointsToJson(lane.left_boundary);
    e["right_boundary"] = pointsToJson(lane.right_boundary);
    e["predecessors"] = lane.predecessors;
    e["successors"] = lane.successors;
    e["l_neighbor_id"] = lane.l_neighbor_id.empty() ? Json(nullptr) : Json(lane.l_neighbor_id);
    e["r_neighbor_id"] = lane.r_neighbor_id.empty() ? Json(nullptr) : Json(lane.r_neighbor_id);
    lanes[lane.id] = e;
  }
  j["LANE"] = lanes;
  const auto polygons = [](const std::vector<MapPolygon>& list, const char* key)
  {
    Json s = Json::object();
    for (const MapPolygon& p : list)
      s[p.id] = {{key, pointsToJson(p.points)}};
    return s;
  };
  j["JUNCTION"] = polygons(map.junctions, "polygon");
  j["CROSSWALK"] = polygons(map.crosswalks, "polygon");
  j["STOPLINE"] = polygons(map.stop_lines, "centerline");
  detail::writeJsonFile(path, j);
}

}  // namespace data
}  // namespace dh_vlm
