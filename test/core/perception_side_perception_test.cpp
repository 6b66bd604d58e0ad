// SidePerception end to end on sweeps that the generator's LiDAR model casts at a small scene
// (a moving car and a standing pedestrian, seen from a moving roof LiDAR): it finds both boxes
// with their classes, keeps their ids, gets the car's velocity relative to the sensor and the
// ego's own velocity, and makes map queries. Also the real DAIR-V2X vehicle PCD layout (uint8
// intensity, float64 per-point timestamp) written byte by byte and read back through the
// data reader: the pipeline runs on it unchanged.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/perception/side_perception.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/rng.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
constexpr double kSensorHeight = 1.9;
constexpr double kEgoSpeed = 3.0;  // m/s along world x
constexpr double kCarSpeed = 6.0;  // m/s along world x

struct Scene
{
  data::Box3d car;
  data::Box3d pedestrian;
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
};

// Ego at (3 t, 0), car 15 m ahead and 5 m left at t = 0, driving along +x at 6 m/s; a
// pedestrian stands 9 m ahead, 4.5 m right of the ego's start.
Scene sceneAt(double t)
{
  Scene s;
  s.car.center = Eigen::Vector3d(15.0 + kCarSpeed * t, 5.0, 0.76);
  s.car.l = 4.5;
  s.car.w = 1.85;
  s.car.h = 1.52;
  s.car.yaw = 0.0;
  s.pedestrian.center = Eigen::Vector3d(9.0, -4.5, 0.84);
  s.pedestrian.l = 0.58;
  s.pedestrian.w = 0.58;
  s.pedestrian.h = 1.68;
  s.sensor_to_world.translation() = Eigen::Vector3d(kEgoSpeed * t, 0.0, kSensorHeight);
  return s;
}

data::PointCloud castSweep(const Scene& s, double t, sim::Rng& rng)
{
  static const sim::LidarSimulator lidar(sim::vehicleLidarConfig());
  std::vector<sim::RayBox> boxes(2);
  boxes[0].box = s.car;
  boxes[0].reflectivity = 0.4f;
  boxes[1].box = s.pedestrian;
  boxes[1].reflectivity = 0.3f;
  return lidar.scan(s.sensor_to_world, boxes, rng, true, t).cloud;
}

const AgentQuery* findCategory(const std::vector<AgentQuery>& agents, const std::string& category)
{
  for (const AgentQuery& q : agents)
  {
    if (q.category == category)
    {
      return &q;
    }
  }
  return nullptr;
}

data::HdMap straightLaneMap()
{
  data::HdMap map;
  data::MapLane lane;
  lane.id = "lane_1";
  lane.lane_type = "CITY_DRIVING";
  lane.centerline = {{-20.0, 0.0}, {80.0, 0.0}};
  map.lanes.push_back(lane);
  data::MapLane far_lane = lane;
  far_lane.id = "lane_far";
  far_lane.centerline = {{500.0, 500.0}, {600.0, 500.0}};
  map.lanes.push_back(far_lane);
  return map;
}

TEST(SidePerception, FindsTracksAndMeasuresVelocitiesOnCastSweeps)
{
  sim::Rng rng(3);
  const SidePerceptionConfig config = SidePerceptionConfig::defaults(Side::kVehicle);
  SidePerception perception(config);
  const data::HdMap map = straightLaneMap();
  int car_id = -1, pedestrian_id = -1;
  const double t0 = 1000.0;
  SideOutput out;
  for (int k = 0; k < 12; ++k)
  {
    const double t = 0.1 * k;
    const Scene scene = sceneAt(t);
    out = perception.process(castSweep(scene, t0 + t, rng), t0 + t, scene.sensor_to_world, &map);
    EXPECT_EQ(out.detections.size(), 2u) << "sweep " << k;
    if (k + 1 < config.tracker.min_hits)
    {
      // Birth needs min_hits hits, unless the classifier is sure (instant confirmation).
      for (const AgentQuery& q : out.agents)
      {
        EXPECT_GE(q.score, config.tracker.instant_confirm_score) << "sweep " << k;
      }
      continue;
    }
    ASSERT_EQ(out.agents.size(), 2u) << "sweep " << k;
    const AgentQuery* car = findCategory(out.agents, "Car");
    const AgentQuery* ped = findCategory(out.agents, "Pedestrian");
    ASSERT_TRUE(car && ped) << "sweep " << k;
    const Eigen::Isometry3d world_to_sensor = scene.sensor_to_world.inverse();
    EXPECT_LT((car->center.head<2>() - (world_to_sensor * scene.car.center).head<2>()).norm(), 0.5) << k;
    EXPECT_LT((ped->center.head<2>() - (world_to_sensor * scene.pedestrian.center).head<2>()).norm(), 0.4) << k;
    // Box bottom on the road (z = -sensor height in the sensor frame).
    EXPECT_NEAR(car->center.z() - car->height / 2, -kSensorHeight, 0.2) << k;
    EXPECT_EQ(car->source, QuerySource::kVehicle);
    EXPECT_EQ(static_cast<int>(car->feature.size()), kAgentFeatureDim);
    if (car_id < 0)
    {
      car_id = car->track_id;
      pedestrian_id = ped->track_id;
      EXPECT_GE(car_id, 0);
      EXPECT_NE(car_id, pedestrian_id);
    }
    EXPECT_EQ(car->track_id, car_id) << "id switch at sweep " << k;
    EXPECT_EQ(ped->track_id, pedestrian_id) << "id switch at sweep " << k;
    // Ego velocity from the poses: exactly 3 m/s along x (the poses are exact).
    EXPECT_NEAR(out.ego_velocity.x(), kEgoSpeed, 1e-6);
    EXPECT_NEAR(out.ego_velocity.y(), 0.0, 1e-6);
  }
  // After 12 sweeps the filter has settled: velocities relative to the sensor are the car's
  // 6 - 3 = 3 m/s and the standing pedestrian's -3 m/s.
  const AgentQuery* car = findCategory(out.agents, "Car");
  const AgentQuery* ped = findCategory(out.agents, "Pedestrian");
  ASSERT_TRUE(car && ped);
  EXPECT_NEAR(car->velocity.x(), kCarSpeed - kEgoSpeed, 0.5);
  EXPECT_NEAR(car->velocity.y(), 0.0, 0.3);
  EXPECT_NEAR(ped->velocity.x(), -kEgoSpeed, 0.3);
  EXPECT_NEAR(ped->velocity.y(), 0.0, 0.3);
  // The near lane is selected, in the sensor frame (y = 0 line, z on the map plane), the far
  // one not.
  ASSERT_EQ(out.map.lanes.size(), 1u);
  EXPECT_EQ(out.map.lanes[0].lane_id, "lane_1");
  for (const Eigen::Vector3d& p : out.map.lanes[0].centerline)
  {
    EXPECT_NEAR(p.y(), 0.0, 1e-9);
    EXPECT_NEAR(p.z(), -kSensorHeight, 1e-9);
  }
  EXPECT_TRUE(out.map_error.empty());
  EXPECT_EQ(out.bad_poses, 0);
  EXPECT_GT(out.timing.total_ms, 0.0);
  EXPECT_GE(out.timing.total_ms, out.timing.detect_ms);
  EXPECT_EQ(out.detector.detections, 2);
}

TEST(SidePerception, BadPoseIsCountedAndTracksSurvive)
{
  sim::Rng rng(5);
  SidePerception perception(SidePerceptionConfig::defaults(Side::kVehicle));
  const data::HdMap map = straightLaneMap();
  SideOutput out;
  for (int k = 0; k < 6; ++k)
  {
    const double t = 0.1 * k;
    const Scene scene = sceneAt(t);
    Eigen::Isometry3d pose = scene.sensor_to_world;
    if (k == 4)
    {
      pose.translation().x() = std::numeric_limits<double>::quiet_NaN();
    }
    out = perception.process(castSweep(scene, t, rng), t, pose, &map);
    if (k == 4)
    {
      EXPECT_EQ(out.bad_poses, 1);
      EXPECT_FALSE(out.map_error.empty());
      EXPECT_TRUE(out.map.lanes.empty());
      EXPECT_TRUE(out.ego_velocity.isZero());
    }
  }
  // The NaN pose was replaced by the previous one (0.3 m off): both tracks kept their ids.
  EXPECT_EQ(out.agents.size(), 2u);
  EXPECT_EQ(out.bad_poses, 1);
  for (const AgentQuery& q : out.agents)
  {
    EXPECT_TRUE(q.center.allFinite());
    EXPECT_LT(q.track_id, 2);
  }
  perception.reset();
  out = perception.process(castSweep(sceneAt(0.0), 0.0, rng), 0.0, sceneAt(0.0).sensor_to_world, nullptr);
  // A fresh start: only instantly confirmed tracks, with ids from 0 again.
  for (const AgentQuery& q : out.agents)
  {
    EXPECT_GE(q.score, perception.config().tracker.instant_confirm_score);
    EXPECT_LT(q.track_id, 2);
  }
  EXPECT_TRUE(out.map.lanes.empty());
}

TEST(SidePerception, ParsesSideNames)
{
  EXPECT_EQ(parseSide("vehicle"), Side::kVehicle);
  EXPECT_EQ(parseSide("INF"), Side::kInfrastructure);
  EXPECT_STREQ(sideName(Side::kInfrastructure), "infrastructure");
  EXPECT_EQ(sideSource(Side::kInfrastructure), QuerySource::kInfrastructure);
  try
  {
    parseSide("roadside", "~side");
    FAIL() << "no throw";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "~side");
  }
}

// A DAIR-V2X vehicle-side PCD as the release stores it (FIELDS x y z intensity timestamp,
// SIZE 4 4 4 1 8, TYPE F F F U F), written here byte by byte in binary form with a NaN point
// among them, as real files have.
void writeDairVehiclePcd(const std::string& path, const data::PointCloud& cloud)
{
  std::ofstream f(path, std::ios::binary);
  const std::size_t n = cloud.size() + 1;
  f << "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity timestamp\n"
       "SIZE 4 4 4 1 8\nTYPE F F F U F\nCOUNT 1 1 1 1 1\nWIDTH "
    << n << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << n << "\nDATA binary\n";
  auto put = [&f](const void* p, std::size_t size) { f.write(static_cast<const char*>(p), size); };
  for (std::size_t i = 0; i < n; ++i)
  {
    const bool nan_point = i == n / 2;
    const std::size_t k = nan_point ? 0 : (i < n / 2 ? i : i - 1);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float xyz[3] = {nan_point ? nan : cloud.points[k].x(), nan_point ? nan : cloud.points[k].y(),
                          nan_point ? nan : cloud.points[k].z()};
    const std::uint8_t intensity = static_cast<std::uint8_t>(std::lround(cloud.intensity[k]));
    const double stamp = cloud.timestamp[k];
    put(xyz, sizeof(xyz));
    put(&intensity, 1);
    put(&stamp, 8);
  }
}

TEST(SidePerception, RunsOnDairVehiclePcdLayoutUnchanged)
{
  sim::Rng rng(8);
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "perception_side_dair_pcd_test";
  std::filesystem::create_directories(dir);
  SidePerception from_file(SidePerceptionConfig::defaults(Side::kVehicle));
  SidePerception in_memory(SidePerceptionConfig::defaults(Side::kVehicle));
  SideOutput a, b;
  for (int k = 0; k < 4; ++k)
  {
    const double t = 1.6e9 + 0.1 * k;  // epoch seconds, as the release's per-point times
    const Scene scene = sceneAt(0.1 * k);
    const data::PointCloud cloud = castSweep(scene, t, rng);
    ASSERT_TRUE(cloud.hasTimestamp());
    const std::string path = (dir / ("sweep" + std::to_string(k) + ".pcd")).string();
    writeDairVehiclePcd(path, cloud);
    const data::PointCloud read = data::readPcd(path);
    ASSERT_EQ(read.size(), cloud.size());  // the NaN point dropped
    ASSERT_TRUE(read.hasTimestamp());
    EXPECT_NEAR(read.timestamp[3], cloud.timestamp[3], 1e-6);
    a = from_file.process(read, t, scene.sensor_to_world, nullptr);
    b = in_memory.process(cloud, t, scene.sensor_to_world, nullptr);
  }
  std::filesystem::remove_all(dir);
  // Same defaults, same result as the in-memory cloud: intensity and time are carried, not used.
  ASSERT_EQ(a.agents.size(), 2u);
  ASSERT_EQ(b.agents.size(), a.agents.size());
  for (std::size_t i = 0; i < a.agents.size(); ++i)
  {
    EXPECT_EQ(a.agents[i].category, b.agents[i].category);
    EXPECT_NEAR((a.agents[i].center - b.agents[i].center).norm(), 0.0, 1e-5);
  }
  EXPECT_NE(findCategory(a.agents, "Car"), nullptr);
  EXPECT_NE(findCategory(a.agents, "Pedestrian"), nullptr);
  EXPECT_EQ(a.detector.non_finite_points, 0);  // the reader dropped the NaN point already
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
