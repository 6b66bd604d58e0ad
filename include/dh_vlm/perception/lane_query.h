// Lane queries Q_L (and stop-line / crosswalk / junction queries) from the HD map: the map
// elements near a sensor, resampled to a fixed number of points and expressed in the sensor
// frame, each with a feature vector of fixed, documented layout (the input of the models'
// lane tokens; the fields mirror msg/LaneQuery.msg).
//
// Lane feature layout (kLaneFeatureDim = 32 floats, index: content, unit / normalisation):
//   0..19  centreline points, interleaved x0, y0, x1, y1, ... (kLanePoints points, sensor
//          frame, / 100 m), ordered along the driving direction
//  20..23  lane type one-hot: CITY_DRIVING, BIKING, LEFT_TURN_WAITING_ZONE, other / absent
//  24..28  turn direction one-hot: NO_TURN, LEFT, RIGHT, U_TURN, other / absent
//  29      in a junction (map is_intersection, 0/1)
//  30      has traffic control (map has_traffic_control, 0/1)
//  31      centreline arc length / 100 m
// Map element feature layout (kMapElementFeatureDim = 24 floats):
//   0..19  points as above (kLanePoints points; a stop line along its polyline, a crosswalk or
//          junction along its closed boundary starting at its first vertex)
//  20..22  kind one-hot: stop line, crosswalk, junction
//  23      arc length (perimeter for polygons) / 100 m
// Non-finite values are written as 0 so that a feature is always finite. Both dims are
// independent of the map; kLaneFeatureDim equals kAgentFeatureDim so that one
// PerceptionQueries message (a single feature_dim) carries both agents and lanes.
#pragma once

#include "dh_vlm/data/hd_map.h"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <limits>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
// Points per resampled polyline (lanes, stop lines, polygon boundaries).
constexpr int kLanePoints = 10;
constexpr int kLaneFeatureDim = 2 * kLanePoints + 4 + 5 + 3;
constexpr int kMapElementFeatureDim = 2 * kLanePoints + 3 + 1;

// Offsets into the lane feature (see the layout above).
namespace lane_feature
{
constexpr int kPoints = 0;
constexpr int kLaneType = 2 * kLanePoints;
constexpr int kTurnDirection = kLaneType + 4;
constexpr int kInJunction = kTurnDirection + 5;
constexpr int kTrafficControl = kInJunction + 1;
constexpr int kLength = kTrafficControl + 1;
}  // namespace lane_feature

// Offsets into the map element feature.
namespace map_element_feature
{
constexpr int kPoints = 0;
constexpr int kKind = 2 * kLanePoints;
constexpr int kLength = kKind + 3;
}  // namespace map_element_feature

struct LaneQueryConfig
{
  // A map element is selected when its nearest point (BEV, world frame) lies within this
  // distance of the sensor origin (m); a polygon also when the sensor is inside it. Elements
  // are kept whole, not clipped at the radius.
  double radius = 60.0;
  // Height of the map plane in the world frame (m): the map is 2-D, its points are lifted to
  // this z before the transform into the sensor frame.
  double map_z = 0.0;
  // When finite, the map plane lies this far below the sensor origin instead (m, world z),
  // and map_z is ignored. DAIR-V2X world z is an elevation: a plane at the wrong height seen
  // by a pitched sensor (the roadside LiDAR looks down) moves the points in x and y too.
  double sensor_height = std::numeric_limits<double>::quiet_NaN();
  // At most this many lanes (and as many elements of each kind), nearest first; 0: no limit.
  int max_elements = 0;
};

// Mirrors msg/LaneQuery.msg plus the map attributes the feature encodes.
struct LaneQuery
{
  std::string lane_id;         // map LANE key; fusion de-duplicates by it
  std::string lane_type;       // map lane_type (empty when absent)
  std::string turn_direction;  // map turn_direction (empty when absent)
  bool is_intersection = false;
  bool has_traffic_control = false;
  // kLanePoints points at equal arc-length spacing, endpoints kept (m, sensor frame).
  std::vector<Eigen::Vector3d> centerline;
  // Arc length of the map centreline (m; frame-independent).
  double length = 0.0;
  // BEV distance from the sensor origin to the nearest centreline point at selection (m).
  double distance = 0.0;
  std::vector<float> feature;  // kLaneFeatureDim floats
};

enum class MapElementKind
{
  kStopLine = 0,
  kCrosswalk = 1,
  kJunction = 2
};

struct MapElementQuery
{
  std::string id;  // map key
  MapElementKind kind = MapElementKind::kStopLine;
  // kLanePoints points at equal arc-length spacing (m, sensor frame); for a polygon along its
  // closed boundary, first vertex first, the closing point (= first) left out.
  std::vector<Eigen::Vector3d> points;
  double length = 0.0;         // arc length, perimeter for polygons (m)
  double distance = 0.0;       // BEV distance from the sensor origin at selection (m; 0 inside)
  std::vector<float> feature;  // kMapElementFeatureDim floats
};

struct MapQueries
{
  std::vector<LaneQuery> lanes;
  std::vector<MapElementQuery> stop_lines;
  std::vector<MapElementQuery> crosswalks;
  std::vector<MapElementQuery> junctions;
  // Elements skipped because their polyline was empty or had a non-finite point.
  int skipped_invalid = 0;
};

// Resamples a polyline to `count` points at equal arc-length spacing; the first and last
// points are kept exactly. A single point (or zero length) repeats that point. Throws
// dh_vlm::Error naming "polyline" when it is empty or "count" when count < 2.
std::vector<Eigen::Vector2d> resamplePolyline(const std::vector<Eigen::Vector2d>& polyline, int count);
// Arc length of a polyline (m).
double polylineLength(const std::vector<Eigen::Vector2d>& polyline);

// Map queries around a sensor. sensor_to_world maps sensor-frame points into the map (world)
// frame: p_world = sensor_to_world * p_sensor. Selection is in BEV around the sensor origin.
// Throws dh_vlm::Error naming "sensor_to_world" when the transform is not finite.
MapQueries makeMapQueries(const data::HdMap& map, const Eigen::Isometry3d& sensor_to_world,
                          const LaneQueryConfig& config = LaneQueryConfig());

// Lanes only (makeMapQueries(...).lanes).
std::vector<LaneQuery> makeLaneQueries(const data::HdMap& map, const Eigen::Isometry3d& sensor_to_world,
                                       const LaneQueryConfig& config = LaneQueryConfig());

// The feature of a lane query from its fields (layout above); centerline must hold
// kLanePoints points (missing ones are written as 0).
std::array<float, kLaneFeatureDim> laneFeature(const LaneQuery& lane);
std::array<float, kMapElementFeatureDim> mapElementFeature(const MapElementQuery& element);

// A lane query in another frame: p_new = new_from_old * p_old for every point, the feature
// recomputed. The fusion uses it to bring the infrastructure's lanes into vehicle_lidar.
LaneQuery transformLaneQuery(const LaneQuery& lane, const Eigen::Isometry3d& new_from_old);

}  // namespace perception
}  // namespace dh_vlm
