// Plain gtest (no ROS master) of the HD-map and perception-query conversions
// (include/dh_vlm/ros/conversions.h): round trips both ways, the per-kind feature lengths
// (agents 32 or 68, lanes 32), and the errors for a wrong feature length or a non-finite value,
// each naming the field; the map's rviz line lists counted on a hand-made map.
#include "dh_vlm/common/error.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/ros/conversions.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <string>

namespace
{
using namespace dh_vlm;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

std_msgs::Header header(const std::string& frame)
{
  std_msgs::Header h;
  h.frame_id = frame;
  h.stamp = ros::Time(1626155100, 100000000);
  return h;
}

perception::AgentQuery agent(int id, int dim, perception::QuerySource source)
{
  perception::AgentQuery a;
  a.track_id = id;
  a.source = source;
  a.category = "Car";
  a.score = 0.75f;
  a.center = Eigen::Vector3d(10.25 + id, -3.5, -0.9);
  a.length = 4.5f;
  a.width = 1.875f;
  a.height = 1.5f;
  a.yaw = 0.5f;
  a.velocity = Eigen::Vector3d(2.5, -0.25, 0.0);
  for (int k = 0; k < dim; ++k)
  {
    a.feature.push_back(0.125f * static_cast<float>(k) - static_cast<float>(id));
  }
  return a;
}

perception::LaneQuery lane(const std::string& id)
{
  perception::LaneQuery l;
  l.lane_id = id;
  l.lane_type = "CITY_DRIVING";
  l.turn_direction = "LEFT";
  l.is_intersection = true;
  l.has_traffic_control = false;
  for (int k = 0; k < perception::kLanePoints; ++k)
  {
    l.centerline.emplace_back(1.5 * k, 0.25 * k, -1.75);
  }
  l.length = 13.5;
  l.distance = 2.25;
  l.feature.assign(perception::kLaneFeatureDim, 0.0f);
  for (int k = 0; k < perception::kLaneFeatureDim; ++k)
  {
    l.feature[k] = 0.5f * static_cast<float>(k);
  }
  return l;
}

void expectSameAgent(const perception::AgentQuery& a, const perception::AgentQuery& b)
{
  EXPECT_EQ(a.track_id, b.track_id);
  EXPECT_EQ(a.source, b.source);
  EXPECT_EQ(a.category, b.category);
  EXPECT_EQ(a.score, b.score);
  EXPECT_EQ(a.center, b.center);
  EXPECT_EQ(a.length, b.length);
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_EQ(a.yaw, b.yaw);
  EXPECT_EQ(a.velocity, b.velocity);
  EXPECT_EQ(a.feature, b.feature);
}

// Runs f, which must throw dh_vlm::Error whose message contains every part.
template <class F>
void expectError(F&& f, const std::vector<std::string>& parts)
{
  try
  {
    f();
    ADD_FAILURE() << "expected dh_vlm::Error naming " << parts.front();
  }
  catch (const Error& e)
  {
    for (const std::string& p : parts)
    {
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what() << " lacks " << p;
    }
  }
}

TEST(QueryConversions, SideQueriesRoundTripWithTheirFeatureLengths)
{
  rosglue::PerceptionQueriesData q;
  q.source = perception::QuerySource::kInfrastructure;
  q.boxes_stamp = ros::Time(1626155100, 100000000);
  q.sensor_velocity = Eigen::Vector3d(5.5, -0.25, 0.125);
  q.agents = {agent(3, perception::kAgentFeatureDim, perception::QuerySource::kInfrastructure),
              agent(7, perception::kAgentFeatureDim, perception::QuerySource::kInfrastructure)};
  q.lanes = {lane("lane_12"), lane("lane_13")};
  const dh_vlm::PerceptionQueries msg = rosglue::toPerceptionQueriesMsg(q, header("infrastructure_lidar"));
  EXPECT_EQ(msg.header.frame_id, "infrastructure_lidar");
  EXPECT_EQ(msg.source, dh_vlm::PerceptionQueries::SOURCE_INFRASTRUCTURE);
  EXPECT_EQ(msg.agent_feature_dim, 32u);
  EXPECT_EQ(msg.lane_feature_dim, 32u);
  ASSERT_EQ(msg.agents.size(), 2u);
  EXPECT_EQ(msg.agents[1].track_id, 7);
  EXPECT_EQ(msg.agents[1].center.x, 17.25);
  EXPECT_EQ(msg.agents[1].velocity.y, -0.25);
  EXPECT_EQ(msg.lanes[0].turn_direction, "LEFT");
  EXPECT_EQ(msg.lanes[0].centerline.size(), static_cast<std::size_t>(perception::kLanePoints));

  const rosglue::PerceptionQueriesData back = rosglue::fromPerceptionQueriesMsg(msg);
  EXPECT_EQ(back.source, q.source);
  EXPECT_EQ(back.boxes_stamp, q.boxes_stamp);
  EXPECT_EQ(msg.sensor_velocity.x, 5.5);
  EXPECT_EQ(back.sensor_velocity, q.sensor_velocity);
  EXPECT_EQ(back.agent_feature_dim, 32);
  EXPECT_EQ(back.lane_feature_dim, 32);
  ASSERT_EQ(back.agents.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i)
  {
    expectSameAgent(back.agents[i], q.agents[i]);
  }
  ASSERT_EQ(back.lanes.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i)
  {
    EXPECT_EQ(back.lanes[i].lane_id, q.lanes[i].lane_id);
    EXPECT_EQ(back.lanes[i].lane_type, q.lanes[i].lane_type);
    EXPECT_EQ(back.lanes[i].turn_direction, q.lanes[i].turn_direction);
    EXPECT_EQ(back.lanes[i].is_intersection, q.lanes[i].is_intersection);
    EXPECT_EQ(back.lanes[i].has_traffic_control, q.lanes[i].has_traffic_control);
    EXPECT_EQ(back.lanes[i].centerline, q.lanes[i].centerline);
    EXPECT_EQ(back.lanes[i].length, q.lanes[i].length);
    EXPECT_EQ(back.lanes[i].distance, q.lanes[i].distance);
    EXPECT_EQ(back.lanes[i].feature, q.lanes[i].feature);
  }
}

TEST(QueryConversions, FusedAgentsAndLanesCarryDifferentFeatureLengths)
{
  rosglue::PerceptionQueriesData q;
  q.source = perception::QuerySource::kFused;
  q.agent_feature_dim = fusion::kFusedFeatureDim;
  q.agents = {agent(1, fusion::kFusedFeatureDim, perception::QuerySource::kFused),
              agent(1000004, fusion::kFusedFeatureDim, perception::QuerySource::kInfrastructure)};
  q.lanes = {lane("lane_1")};
  const dh_vlm::PerceptionQueries msg = rosglue::toPerceptionQueriesMsg(q, header("vehicle_lidar"));
  EXPECT_EQ(msg.agent_feature_dim, 68u);
  EXPECT_EQ(msg.lane_feature_dim, 32u);
  EXPECT_EQ(msg.agents[0].feature.size(), 68u);
  EXPECT_EQ(msg.lanes[0].feature.size(), 32u);
  const rosglue::PerceptionQueriesData back = rosglue::fromPerceptionQueriesMsg(msg);
  expectSameAgent(back.agents[1], q.agents[1]);
  // An empty message needs no feature at all, whatever the dims.
  dh_vlm::PerceptionQueries empty;
  empty.agent_feature_dim = 68;
  EXPECT_TRUE(rosglue::fromPerceptionQueriesMsg(empty).agents.empty());
}

TEST(QueryConversions, WrongFeatureLengthIsAnErrorNamingTheField)
{
  rosglue::PerceptionQueriesData q;
  q.agents = {agent(0, 32, perception::QuerySource::kVehicle), agent(1, 31, perception::QuerySource::kVehicle)};
  expectError([&]() { rosglue::toPerceptionQueriesMsg(q, header("vehicle_lidar")); },
              {"vehicle_lidar", "agents[1].feature", "holds 31 floats", "agent_feature_dim is 32"});

  // The same on the way in: a fused message (68) whose agent carries a side's 32 floats.
  q.agents = {agent(0, 68, perception::QuerySource::kFused)};
  q.agent_feature_dim = 68;
  dh_vlm::PerceptionQueries msg = rosglue::toPerceptionQueriesMsg(q, header("vehicle_lidar"));
  msg.agents[0].feature.resize(32);
  expectError([&]() { rosglue::fromPerceptionQueriesMsg(msg); }, {"agents[0].feature", "agent_feature_dim is 68"});

  q = rosglue::PerceptionQueriesData();
  q.lanes = {lane("a")};
  q.lanes[0].feature.pop_back();
  expectError([&]() { rosglue::toPerceptionQueriesMsg(q, header("vehicle_lidar")); },
              {"lanes[0].feature", "holds 31 floats", "lane_feature_dim is 32"});
}

TEST(QueryConversions, NonFiniteValuesAreErrorsNamingTheField)
{
  const auto side = [](auto&& spoil)
  {
    rosglue::PerceptionQueriesData q;
    q.agents = {agent(0, 32, perception::QuerySource::kVehicle), agent(1, 32, perception::QuerySource::kVehicle)};
    q.lanes = {lane("a")};
    spoil(q);
    return q;
  };
  const std::vector<std::pair<std::string, std::function<void(rosglue::PerceptionQueriesData&)>>> cases = {
      {"agents[1].center", [](auto& q) { q.agents[1].center.y() = kNaN; }},
      {"agents[0].length", [](auto& q) { q.agents[0].length = kNaN; }},
      {"agents[0].yaw", [](auto& q) { q.agents[0].yaw = std::numeric_limits<float>::infinity(); }},
      {"agents[1].velocity", [](auto& q) { q.agents[1].velocity.x() = kNaN; }},
      {"agents[0].score", [](auto& q) { q.agents[0].score = kNaN; }},
      {"agents[1].feature[5]", [](auto& q) { q.agents[1].feature[5] = kNaN; }},
      {"lanes[0].centerline[2]", [](auto& q) { q.lanes[0].centerline[2].x() = kNaN; }},
      {"lanes[0].feature[3]", [](auto& q) { q.lanes[0].feature[3] = kNaN; }},
  };
  for (const auto& [field, spoil] : cases)
  {
    const rosglue::PerceptionQueriesData q = side(spoil);
    expectError([&]() { rosglue::toPerceptionQueriesMsg(q, header("vehicle_lidar")); }, {field, "not finite"});
    // A message spoilt the same way is refused on the way in.
    rosglue::PerceptionQueriesData good = side([](auto&) {});
    dh_vlm::PerceptionQueries msg = rosglue::toPerceptionQueriesMsg(good, header("vehicle_lidar"));
    const rosglue::PerceptionQueriesData bad = q;
    msg.agents[0].center.x = bad.agents[0].center.x();
    msg.agents[0].length = bad.agents[0].length;
    msg.agents[0].yaw = bad.agents[0].yaw;
    msg.agents[0].score = bad.agents[0].score;
    msg.agents[1].center.y = bad.agents[1].center.y();
    msg.agents[1].velocity.x = bad.agents[1].velocity.x();
    msg.agents[1].feature = bad.agents[1].feature;
    msg.lanes[0].centerline[2].x = bad.lanes[0].centerline[2].x();
    msg.lanes[0].feature = bad.lanes[0].feature;
    expectError([&]() { rosglue::fromPerceptionQueriesMsg(msg); }, {field, "not finite"});
  }
  rosglue::PerceptionQueriesData moving;
  moving.sensor_velocity.y() = kNaN;
  expectError([&]() { rosglue::toPerceptionQueriesMsg(moving, header("vehicle_lidar")); },
              {"sensor_velocity", "not finite"});
  dh_vlm::PerceptionQueries msg;
  msg.sensor_velocity.z = kNaN;
  expectError([&]() { rosglue::fromPerceptionQueriesMsg(msg); }, {"sensor_velocity", "not finite"});
  msg.sensor_velocity.z = 0.0;
  msg.source = 7;
  expectError([&]() { rosglue::fromPerceptionQueriesMsg(msg); }, {"source", "unknown source 7"});
}

data::HdMap handMap()
{
  data::HdMap map;
  map.location = "hand";
  data::MapLane a;
  a.id = "lane_1";
  a.lane_type = "CITY_DRIVING";
  a.turn_direction = "NO_TURN";
  a.has_traffic_control = true;
  a.centerline = {{0, 0}, {10, 0}, {20, 1}};
  a.left_boundary = {{0, 1.75}, {20, 2.75}};
  a.right_boundary = {{0, -1.75}, {20, -0.75}};
  a.successors = {"lane_2"};
  a.r_neighbor_id = "lane_3";
  map.lanes.push_back(a);
  map.crosswalks.push_back({"cw_1", {{22, -2}, {26, -2}, {26, 4}, {22, 4}}});
  map.stop_lines.push_back({"sl_1", {{19, -2}, {19, 2}}});
  return map;
}

TEST(MapConversions, RoundTripAndLineLists)
{
  const data::HdMap map = handMap();
  const dh_vlm::HdMap msg = rosglue::toHdMapMsg(map, header("world"));
  EXPECT_EQ(msg.header.frame_id, "world");
  EXPECT_EQ(msg.location, "hand");
  ASSERT_EQ(msg.lanes.size(), 1u);
  EXPECT_EQ(msg.lanes[0].centerline[2].y, 1.0);
  EXPECT_EQ(msg.lanes[0].centerline[2].z, 0.0);
  const data::HdMap back = rosglue::fromHdMapMsg(msg);
  EXPECT_EQ(back.location, map.location);
  EXPECT_EQ(back.lanes[0].centerline, map.lanes[0].centerline);
  EXPECT_EQ(back.lanes[0].left_boundary, map.lanes[0].left_boundary);
  EXPECT_EQ(back.lanes[0].successors, map.lanes[0].successors);
  EXPECT_EQ(back.lanes[0].r_neighbor_id, "lane_3");
  EXPECT_TRUE(back.lanes[0].has_traffic_control);
  EXPECT_EQ(back.crosswalks[0].points, map.crosswalks[0].points);
  EXPECT_EQ(back.stop_lines[0].id, "sl_1");
  EXPECT_TRUE(back.junctions.empty());

  // Hand count: centreline 3 points = 2 segments; boundaries 1 + 1; the crosswalk ring of 4
  // vertices closes with a 4th segment; the stop line 1; no junction marker.
  const visualization_msgs::MarkerArray markers = rosglue::toMapMarkers(map, header("world"), -1.5);
  std::map<std::string, std::size_t> points;
  for (const auto& m : markers.markers)
  {
    EXPECT_EQ(m.type, visualization_msgs::Marker::LINE_LIST);
    points[m.ns] = m.points.size();
    for (const auto& p : m.points)
    {
      EXPECT_EQ(p.z, -1.5);
    }
  }
  const std::map<std::string, std::size_t> expected = {
      {"lane_centerlines", 4}, {"lane_boundaries", 4}, {"crosswalks", 8}, {"stop_lines", 2}};
  EXPECT_EQ(points, expected);
  for (const auto& m : markers.markers)
  {
    if (m.ns == "crosswalks")
    {
      EXPECT_EQ(m.points[7].x, 22.0);  // closing segment ends at the first vertex
      EXPECT_EQ(m.points[7].y, -2.0);
    }
  }
}

TEST(MapConversions, NonFinitePointOrEmptyIdIsAnErrorNamingTheField)
{
  dh_vlm::HdMap msg = rosglue::toHdMapMsg(handMap(), header("world"));
  msg.lanes[0].centerline[1].y = std::nan("");
  expectError([&]() { rosglue::fromHdMapMsg(msg); }, {"HdMap 'hand'", "lanes[0].centerline[1]", "non-finite"});
  msg = rosglue::toHdMapMsg(handMap(), header("world"));
  msg.crosswalks[0].points[3].x = std::numeric_limits<double>::infinity();
  expectError([&]() { rosglue::fromHdMapMsg(msg); }, {"crosswalks[0].points[3]"});
  msg = rosglue::toHdMapMsg(handMap(), header("world"));
  msg.stop_lines[0].id.clear();
  expectError([&]() { rosglue::fromHdMapMsg(msg); }, {"stop_lines[0].id", "empty id"});
}

TEST(QueryConversions, AgentMarkersPerAgentWithTrackIdAndSourceColour)
{
  std::vector<perception::AgentQuery> agents = {agent(5, 68, perception::QuerySource::kInfrastructure),
                                                agent(-1, 68, perception::QuerySource::kFused)};
  agents[1].category = "Pedestrian";
  const visualization_msgs::MarkerArray m =
      rosglue::toAgentMarkers(agents, header("vehicle_lidar"), rosglue::AgentColoring::kBySource);
  ASSERT_EQ(m.markers.size(), 5u);
  EXPECT_EQ(m.markers[0].action, visualization_msgs::Marker::DELETEALL);
  EXPECT_EQ(m.markers[1].ns, "boxes");
  EXPECT_EQ(m.markers[1].points.size(), 24u);
  EXPECT_EQ(m.markers[2].text, "Car #5");
  EXPECT_EQ(m.markers[4].text, "Pedestrian");
  // Infrastructure orange, fused green.
  EXPECT_GT(m.markers[1].color.r, 0.9f);
  EXPECT_LT(m.markers[1].color.b, 0.1f);
  EXPECT_GT(m.markers[3].color.g, 0.9f);
  // The box's bottom face lies half a height below the centre.
  double z_min = 1e9;
  for (const auto& p : m.markers[1].points)
  {
    z_min = std::min(z_min, p.z);
  }
  EXPECT_NEAR(z_min, agents[0].center.z() - 0.5 * agents[0].height, 1e-6);
}

}  // namespace
