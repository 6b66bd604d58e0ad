// HD maps of V2X-Seq-SPD (maps/{location}.json): lanes with boundaries and centre lines,
// junction and crosswalk polygons, stop lines. Points are "(x, y)" strings in world (map)
// coordinates on disk; the reader also accepts [x, y] arrays.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
struct MapLane
{
  std::string id;
  std::string lane_type;       // CITY_DRIVING, BIKING, LEFT_TURN_WAITING_ZONE, ...
  std::string turn_direction;  // NO_TURN, LEFT, RIGHT, U_TURN (empty when absent)
  bool is_intersection = false;
  bool has_traffic_control = false;
  std::vector<Eigen::Vector2d> centerline;
  std::vector<Eigen::Vector2d> left_boundary;
  std::vector<Eigen::Vector2d> right_boundary;
  std::vector<std::string> predecessors;
  std::vector<std::string> successors;
  std::string l_neighbor_id;  // empty when absent
  std::string r_neighbor_id;
};

// A junction or crosswalk polygon, or a stop line (polyline stored in `points`).
struct MapPolygon
{
  std::string id;
  std::vector<Eigen::Vector2d> points;
};

struct HdMap
{
  std::string location;                // file stem
  std::vector<MapLane> lanes;          // "LANE"
  std::vector<MapPolygon> junctions;   // "JUNCTION", key "polygon"
  std::vector<MapPolygon> crosswalks;  // "CROSSWALK", key "polygon"
  std::vector<MapPolygon> stop_lines;  // "STOPLINE", key "centerline"

  // nullptr when there is no lane with that id.
  const MapLane* findLane(const std::string& id) const;
};

// Throws dh_vlm::Error(path, "LANE.<id>.left_boundary[3]", ...) on bad input. Elements are
// returned sorted by id.
HdMap readHdMap(const std::string& path);
// The inverse of readHdMap. Creates parent directories.
void writeHdMap(const std::string& path, const HdMap& map);

// Parses "(x, y)" (also "x, y" and "(x, y, z)", z ignored). Throws Error(file, field) on failure.
Eigen::Vector2d parseMapPoint(const std::string& text, const std::string& file, const std::string& field);
std::string formatMapPoint(const Eigen::Vector2d& p);

}  // namespace data
}  // namespace dh_vlm
