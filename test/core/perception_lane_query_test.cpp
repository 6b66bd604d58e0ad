// Lane queries: resampling of a hand-built polyline, radius selection, the world -> sensor
// transform and the documented feature layout; stop lines and crosswalks the same way.
#include "dh_vlm/perception/lane_query.h"

#include "dh_vlm/common/error.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
data::MapLane lane(const std::string& id, std::vector<Eigen::Vector2d> centerline)
{
  data::MapLane l;
  l.id = id;
  l.lane_type = "CITY_DRIVING";
  l.turn_direction = "LEFT";
  l.is_intersection = true;
  l.has_traffic_control = false;
  l.centerline = std::move(centerline);
  return l;
}

TEST(ResamplePolyline, EqualArcLengthSpacingAndEndpointsKept)
{
  // An L of length 9 (6 along x, then 3 along y) with an extra vertex inside the first leg:
  // 10 points are 1 m apart along the arc.
  const std::vector<Eigen::Vector2d> line = {{0, 0}, {2.5, 0}, {6, 0}, {6, 3}};
  ASSERT_DOUBLE_EQ(polylineLength(line), 9.0);
  const std::vector<Eigen::Vector2d> r = resamplePolyline(line, 10);
  ASSERT_EQ(r.size(), 10u);
  EXPECT_EQ(r.front(), line.front());
  EXPECT_EQ(r.back(), line.back());
  for (int i = 0; i < 10; ++i)
  {
    const Eigen::Vector2d expected = i <= 6 ? Eigen::Vector2d(i, 0) : Eigen::Vector2d(6, i - 6);
    EXPECT_NEAR((r[i] - expected).norm(), 0.0, 1e-12) << i;
  }
  for (int i = 0; i + 1 < 10; ++i)
  {
    // The corner vertex falls on a sample (s = 6), so no chord cuts it short.
    EXPECT_NEAR((r[i + 1] - r[i]).norm(), 1.0, 1e-12) << i;
  }
}

TEST(ResamplePolyline, UnevenSpacingAndDegenerateInputs)
{
  // 3 points over a 4 m line with vertices bunched at the start.
  const std::vector<Eigen::Vector2d> r = resamplePolyline({{0, 0}, {0.1, 0}, {0.2, 0}, {4, 0}}, 3);
  ASSERT_EQ(r.size(), 3u);
  EXPECT_NEAR(r[1].x(), 2.0, 1e-12);
  // Repeated vertices (zero-length segments) do not disturb the spacing.
  const std::vector<Eigen::Vector2d> d = resamplePolyline({{0, 0}, {1, 0}, {1, 0}, {2, 0}}, 5);
  for (int i = 0; i < 5; ++i)
  {
    EXPECT_NEAR(d[i].x(), 0.5 * i, 1e-12);
  }
  const std::vector<Eigen::Vector2d> single = resamplePolyline({{3, 4}}, 4);
  ASSERT_EQ(single.size(), 4u);
  for (const Eigen::Vector2d& p : single)
  {
    EXPECT_EQ(p, Eigen::Vector2d(3, 4));
  }
  EXPECT_THROW(resamplePolyline({}, 4), Error);
  EXPECT_THROW(resamplePolyline({{0, 0}, {1, 0}}, 1), Error);
}

TEST(LaneQueries, RadiusSelectionNearestFirst)
{
  data::HdMap map;
  // The sensor sits at world (100, 50). "near" passes 5 m from it, "edge" 29 m away, "far" 40 m
  // (the segment decides, not the vertices: both vertices of "near" are over 20 m away).
  map.lanes.push_back(lane("far", {{60, 50}, {60, 60}}));
  map.lanes.push_back(lane("near", {{80, 55}, {120, 55}}));
  map.lanes.push_back(lane("edge", {{100, 79}, {110, 79}}));
  map.lanes.push_back(lane("empty", {}));
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  sensor_to_world.translation() = Eigen::Vector3d(100, 50, 0);
  LaneQueryConfig config;
  config.radius = 30.0;
  const MapQueries q = makeMapQueries(map, sensor_to_world, config);
  ASSERT_EQ(q.lanes.size(), 2u);
  EXPECT_EQ(q.lanes[0].lane_id, "near");
  EXPECT_NEAR(q.lanes[0].distance, 5.0, 1e-12);
  EXPECT_EQ(q.lanes[1].lane_id, "edge");
  EXPECT_NEAR(q.lanes[1].distance, 29.0, 1e-12);
  EXPECT_EQ(q.skipped_invalid, 1);

  config.max_elements = 1;
  const std::vector<LaneQuery> one = makeLaneQueries(map, sensor_to_world, config);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].lane_id, "near");
}

TEST(LaneQueries, FrameTransformAndFeatureLayout)
{
  data::HdMap map;
  map.lanes.push_back(lane("a", {{10, 20}, {10, 29}}));  // 9 m north, 10 points 1 m apart
  // Sensor at world (10, 10, 1.5), heading +y (yaw 90 deg): world north is sensor +x.
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  sensor_to_world.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  sensor_to_world.translation() = Eigen::Vector3d(10, 10, 1.5);
  LaneQueryConfig config;
  config.map_z = 0.0;
  const std::vector<LaneQuery> lanes = makeLaneQueries(map, sensor_to_world, config);
  ASSERT_EQ(lanes.size(), 1u);
  const LaneQuery& q = lanes[0];
  ASSERT_EQ(q.centerline.size(), static_cast<size_t>(kLanePoints));
  for (int i = 0; i < kLanePoints; ++i)
  {
    // World (10, 20 + i) -> sensor (10 + i, 0, -1.5).
    EXPECT_NEAR((q.centerline[i] - Eigen::Vector3d(10 + i, 0, -1.5)).norm(), 0.0, 1e-9) << i;
  }
  EXPECT_DOUBLE_EQ(q.length, 9.0);
  ASSERT_EQ(q.feature.size(), static_cast<size_t>(kLaneFeatureDim));
  namespace f = lane_feature;
  EXPECT_NEAR(q.feature[f::kPoints + 0], 0.10f, 1e-6);
  EXPECT_NEAR(q.feature[f::kPoints + 1], 0.0f, 1e-6);
  EXPECT_NEAR(q.feature[f::kPoints + 2 * (kLanePoints - 1)], 0.19f, 1e-6);
  EXPECT_EQ(q.feature[f::kLaneType + 0], 1.0f);       // CITY_DRIVING
  EXPECT_EQ(q.feature[f::kTurnDirection + 1], 1.0f);  // LEFT
  EXPECT_EQ(q.feature[f::kTurnDirection + 0], 0.0f);
  EXPECT_EQ(q.feature[f::kInJunction], 1.0f);
  EXPECT_EQ(q.feature[f::kTrafficControl], 0.0f);
  EXPECT_NEAR(q.feature[f::kLength], 0.09f, 1e-6);

  // Moving the query into another frame moves the points and rewrites the feature.
  Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
  shift.translation() = Eigen::Vector3d(-10, 5, 0);
  const LaneQuery moved = transformLaneQuery(q, shift);
  EXPECT_NEAR((moved.centerline[0] - Eigen::Vector3d(0, 5, -1.5)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(moved.feature[f::kPoints + 1], 0.05f, 1e-6);
  EXPECT_EQ(moved.feature[f::kInJunction], 1.0f);
}

TEST(LaneQueries, MapPlaneBelowAPitchedSensor)
{
  // A roadside LiDAR 5 m above a road at elevation 100 m, pitched 10 deg down (rotation about
  // +y), looks at a lane point 20 m ahead on the road.
  data::HdMap map;
  map.lanes.push_back(lane("a", {{20, 0}, {21, 0}}));
  const double pitch = 10.0 * M_PI / 180.0;
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  sensor_to_world.linear() = Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()).toRotationMatrix();
  sensor_to_world.translation() = Eigen::Vector3d(0, 0, 105);
  LaneQueryConfig config;
  config.sensor_height = 5.0;
  const LaneQuery q = makeLaneQueries(map, sensor_to_world, config).at(0);
  // World offset (20, 0, -5) seen in axes turned by the pitch.
  const Eigen::Vector3d expected(20 * std::cos(pitch) + 5 * std::sin(pitch), 0,
                                 20 * std::sin(pitch) - 5 * std::cos(pitch));
  EXPECT_NEAR((q.centerline[0] - expected).norm(), 0.0, 1e-9);
  // The plane at world z = 0 instead would put the point 100 m lower and far off in x.
  config.sensor_height = std::numeric_limits<double>::quiet_NaN();
  EXPECT_GT(std::abs(makeLaneQueries(map, sensor_to_world, config).at(0).centerline[0].x() - expected.x()), 10.0);
}

TEST(LaneQueries, StopLinesCrosswalksAndBadInput)
{
  data::HdMap map;
  map.stop_lines.push_back({"s1", {{5, -2}, {5, 2}}});
  map.stop_lines.push_back({"s_far", {{500, 0}, {501, 0}}});
  map.stop_lines.push_back({"s_nan", {{std::numeric_limits<double>::quiet_NaN(), 0}, {1, 0}}});
  // A 10 x 4 crosswalk around the sensor: selected at distance 0 although every edge is 2 m away.
  map.crosswalks.push_back({"c1", {{-5, -2}, {5, -2}, {5, 2}, {-5, 2}}});
  const Eigen::Isometry3d identity = Eigen::Isometry3d::Identity();
  const MapQueries q = makeMapQueries(map, identity);
  ASSERT_EQ(q.stop_lines.size(), 1u);
  EXPECT_EQ(q.stop_lines[0].id, "s1");
  EXPECT_NEAR((q.stop_lines[0].points.front() - Eigen::Vector3d(5, -2, 0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((q.stop_lines[0].points.back() - Eigen::Vector3d(5, 2, 0)).norm(), 0.0, 1e-12);
  EXPECT_EQ(q.stop_lines[0].feature[map_element_feature::kKind + 0], 1.0f);
  EXPECT_EQ(q.skipped_invalid, 1);
  ASSERT_EQ(q.crosswalks.size(), 1u);
  const MapElementQuery& c = q.crosswalks[0];
  EXPECT_DOUBLE_EQ(c.distance, 0.0);
  EXPECT_DOUBLE_EQ(c.length, 28.0);
  ASSERT_EQ(c.points.size(), static_cast<size_t>(kLanePoints));
  // kLanePoints samples 2.8 m apart around the closed loop, starting at the first vertex.
  EXPECT_NEAR((c.points[0] - Eigen::Vector3d(-5, -2, 0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((c.points[1] - Eigen::Vector3d(-2.2, -2, 0)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((c.points.back() - Eigen::Vector3d(-5, 2 - 1.2, 0)).norm(), 0.0, 1e-9);
  EXPECT_EQ(c.feature[map_element_feature::kKind + 1], 1.0f);
  EXPECT_NEAR(c.feature[map_element_feature::kLength], 0.28f, 1e-6);

  Eigen::Isometry3d bad = Eigen::Isometry3d::Identity();
  bad.translation().x() = std::numeric_limits<double>::infinity();
  EXPECT_THROW(makeMapQueries(map, bad), Error);
}

TEST(LaneQueries, FromAMapFileInTheSpdFormat)
{
  // The map as it lies on disk ("(x, y)" strings, mixed boolean spellings), through the reader.
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() /
      ("dh_vlm_lane_query_" + std::to_string(std::chrono::steady_clock::now().time_since_epoch().count()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "yizhuang06.json").string();
  std::ofstream(path) << R"J({
    "LANE": {"lane_2": {"lane_type": "BIKING", "is_intersection": "False", "has_traffic_control": true,
                        "turn_direction": "NO_TURN", "centerline": ["(10, 5)", "(20, 5)"]},
             "lane_1": {"lane_type": "CITY_DRIVING", "is_intersection": 1, "centerline": ["(0, 0)", "(1, 1)"]}},
    "JUNCTION": {"j1": {"polygon": ["(0, 0)", "(10, 0)", "(10, 10)"]}},
    "CROSSWALK": {"c1": {"polygon": ["(1, 1)", "(2, 1)", "(2, 2)", "(1, 2)"]}},
    "STOPLINE": {"s1": {"centerline": ["(5, 5)", "(6, 5)"]}}
  })J";
  const data::HdMap map = data::readHdMap(path);
  std::filesystem::remove_all(dir);
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  sensor_to_world.translation() = Eigen::Vector3d(5, 5, 0);
  const MapQueries q = makeMapQueries(map, sensor_to_world);
  ASSERT_EQ(q.lanes.size(), 2u);
  EXPECT_EQ(q.lanes[0].lane_id, "lane_2");  // 5 m away, lane_1 5.66 m
  namespace f = lane_feature;
  const std::vector<float>& bike = q.lanes[0].feature;
  EXPECT_EQ(bike[f::kLaneType + 1], 1.0f);       // BIKING
  EXPECT_EQ(bike[f::kTurnDirection + 0], 1.0f);  // NO_TURN
  EXPECT_EQ(bike[f::kInJunction], 0.0f);
  EXPECT_EQ(bike[f::kTrafficControl], 1.0f);
  EXPECT_NEAR(bike[f::kPoints + 0], 0.05f, 1e-6);  // world (10, 5) is sensor (5, 0)
  EXPECT_NEAR(bike[f::kPoints + 2 * (kLanePoints - 1)], 0.15f, 1e-6);
  const std::vector<float>& city = q.lanes[1].feature;
  EXPECT_EQ(city[f::kLaneType + 0], 1.0f);
  EXPECT_EQ(city[f::kTurnDirection + 4], 1.0f);  // absent
  EXPECT_EQ(city[f::kInJunction], 1.0f);
  ASSERT_EQ(q.stop_lines.size(), 1u);
  EXPECT_DOUBLE_EQ(q.stop_lines[0].distance, 0.0);
  ASSERT_EQ(q.junctions.size(), 1u);
  EXPECT_NEAR(q.junctions[0].distance, 0.0, 1e-12);  // on its hypotenuse
  EXPECT_EQ(q.junctions[0].feature[map_element_feature::kKind + 2], 1.0f);
  ASSERT_EQ(q.crosswalks.size(), 1u);
  EXPECT_NEAR(q.crosswalks[0].distance, std::hypot(3.0, 3.0), 1e-12);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
