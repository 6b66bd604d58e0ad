// Sample set format: a full round trip of every field through the record and the folder, the
// reader's refusals (bad magic, version, truncation, count, trailing bytes), the occupancy
// raster against hand-counted cells, and the 5:1 guidance schedule.
#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/dataset/sample_io.h"

#include <gtest/gtest.h>

#include <unistd.h>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>

namespace dh_vlm
{
namespace dataset
{
namespace
{
perception::AgentQuery query(std::mt19937& rng, int dim)
{
  std::uniform_real_distribution<double> u(-50, 50);
  perception::AgentQuery q;
  q.track_id = static_cast<int>(rng() % 1000);
  q.source = static_cast<perception::QuerySource>(rng() % 3);
  q.category = "Pedestrian";
  q.score = static_cast<float>(u(rng));
  q.center = {u(rng), u(rng), u(rng)};
  q.length = 4.5f;
  q.width = 1.8f;
  q.height = 1.5f;
  q.yaw = 0.3f;
  q.velocity = {u(rng), u(rng), 0.0};
  for (int i = 0; i < dim; ++i)
    q.feature.push_back(static_cast<float>(u(rng)));
  return q;
}

perception::LaneQuery lane(std::mt19937& rng)
{
  std::uniform_real_distribution<double> u(-50, 50);
  perception::LaneQuery l;
  l.lane_id = "arm3_in_" + std::to_string(rng() % 4);
  l.lane_type = "CITY_DRIVING";
  l.turn_direction = "LEFT";
  l.is_intersection = true;
  l.has_traffic_control = false;
  for (int i = 0; i < perception::kLanePoints; ++i)
    l.centerline.emplace_back(u(rng), u(rng), u(rng));
  l.length = u(rng);
  l.distance = u(rng);
  for (int i = 0; i < perception::kLaneFeatureDim; ++i)
    l.feature.push_back(static_cast<float>(u(rng)));
  return l;
}

GtAgent gt(std::mt19937& rng)
{
  std::uniform_real_distribution<double> u(-50, 50);
  GtAgent a;
  a.track_id = std::to_string(rng() % 100000);
  a.type = static_cast<data::ObjectClass>(rng() % 10);
  a.box.center = {u(rng), u(rng), u(rng)};
  a.box.l = 4.1;
  a.box.w = 1.7;
  a.box.h = 1.4;
  a.box.yaw = u(rng) / 20;
  a.velocity = {u(rng), u(rng)};
  a.seen_by = static_cast<std::uint8_t>(1 + rng() % 3);
  return a;
}

Sample filledSample(unsigned seed)
{
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-50, 50);
  Sample s;
  s.sequence_id = "0007";
  s.location = "synthetic_crossing_0007";
  s.scenario = "stalled_vehicle";
  s.vehicle_frame = "000123";
  s.infrastructure_frame = "000456";
  s.pair_infrastructure_frame = "000457";
  s.vehicle_frame_index = 12;
  s.infrastructure_frame_index = 11;
  s.vehicle_stamp = 1.6e9 + u(rng);
  s.infrastructure_stamp = 1.6e9 + u(rng);
  s.vehicle_lidar_to_world =
      Eigen::Translation3d(u(rng), u(rng), u(rng)) * Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ());
  s.infrastructure_to_vehicle =
      Eigen::Translation3d(u(rng), u(rng), u(rng)) * Eigen::AngleAxisd(-1.1, Eigen::Vector3d::UnitZ());
  s.vehicle.stamp = s.vehicle_stamp;
  s.infrastructure.stamp = s.infrastructure_stamp;
  for (int i = 0; i < 3; ++i)
  {
    s.vehicle.agents.push_back(query(rng, perception::kAgentFeatureDim));
    s.infrastructure.agents.push_back(query(rng, perception::kAgentFeatureDim));
    s.fused.agents.push_back(query(rng, fusion::kFusedFeatureDim));
    s.vehicle.lanes.push_back(lane(rng));
  }
  s.infrastructure.lanes.push_back(lane(rng));
  s.fused.lanes.push_back(lane(rng));
  s.fused.frame_stamp = s.vehicle_stamp;
  s.fused.time = s.vehicle_stamp + 0.01;
  s.ego.speed = 7.25;
  s.ego.acceleration = -1.5;
  s.ego.yaw_rate = 0.125;
  s.ego.velocity = {7.2, 0.3};
  for (int k = 0; k < kFutureSteps; ++k)
  {
    s.future.xy.emplace_back(u(rng), u(rng));
    s.future.yaw.push_back(u(rng) / 50);
    s.future.valid.push_back(k < 7 ? 1 : 0);
  }
  s.future.command = data::DrivingCommand::kRight;
  for (int i = 0; i < 4; ++i)
    s.agents.push_back(gt(rng));
  for (int k = 0; k < kFutureSteps; ++k)
  {
    s.future_agents[k].valid = k % 3 ? 1 : 0;
    for (int i = 0; i < k % 4; ++i)
      s.future_agents[k].agents.push_back(gt(rng));
  }
  BevGridConfig g;
  g.width = 13;  // not a multiple of 8: the last packed byte is partial
  g.height = 7;
  g.resolution = 0.5;
  g.x_min = -3.25;
  g.y_min = -1.75;
  s.occupancy.config = g;
  for (int i = 0; i < g.width * g.height; ++i)
    s.occupancy.cells.push_back(rng() % 3 == 0 ? 1 : 0);
  return s;
}

void expectAgentsEqual(const std::vector<perception::AgentQuery>& a, const std::vector<perception::AgentQuery>& b)
{
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
  {
    EXPECT_EQ(a[i].track_id, b[i].track_id);
    EXPECT_EQ(a[i].source, b[i].source);
    EXPECT_EQ(a[i].category, b[i].category);
    EXPECT_EQ(a[i].score, b[i].score);
    EXPECT_EQ(a[i].center, b[i].center);
    EXPECT_EQ(a[i].length, b[i].length);
    EXPECT_EQ(a[i].width, b[i].width);
    EXPECT_EQ(a[i].height, b[i].height);
    EXPECT_EQ(a[i].yaw, b[i].yaw);
    EXPECT_EQ(a[i].velocity, b[i].velocity);
    EXPECT_EQ(a[i].feature, b[i].feature);
  }
}

void expectLanesEqual(const std::vector<perception::LaneQuery>& a, const std::vector<perception::LaneQuery>& b)
{
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
  {
    EXPECT_EQ(a[i].lane_id, b[i].lane_id);
    EXPECT_EQ(a[i].lane_type, b[i].lane_type);
    EXPECT_EQ(a[i].turn_direction, b[i].turn_direction);
    EXPECT_EQ(a[i].is_intersection, b[i].is_intersection);
    EXPECT_EQ(a[i].has_traffic_control, b[i].has_traffic_control);
    EXPECT_EQ(a[i].centerline, b[i].centerline);
    EXPECT_EQ(a[i].length, b[i].length);
    EXPECT_EQ(a[i].distance, b[i].distance);
    EXPECT_EQ(a[i].feature, b[i].feature);
  }
}

void expectGtEqual(const std::vector<GtAgent>& a, const std::vector<GtAgent>& b)
{
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
  {
    EXPECT_EQ(a[i].track_id, b[i].track_id);
    EXPECT_EQ(a[i].type, b[i].type);
    EXPECT_EQ(a[i].box.center, b[i].box.center);
    EXPECT_EQ(a[i].box.l, b[i].box.l);
    EXPECT_EQ(a[i].box.w, b[i].box.w);
    EXPECT_EQ(a[i].box.h, b[i].box.h);
    EXPECT_EQ(a[i].box.yaw, b[i].box.yaw);
    EXPECT_EQ(a[i].velocity, b[i].velocity);
    EXPECT_EQ(a[i].seen_by, b[i].seen_by);
  }
}

void expectSamplesEqual(const Sample& a, const Sample& b)
{
  EXPECT_EQ(a.sequence_id, b.sequence_id);
  EXPECT_EQ(a.location, b.location);
  EXPECT_EQ(a.scenario, b.scenario);
  EXPECT_EQ(a.vehicle_frame, b.vehicle_frame);
  EXPECT_EQ(a.infrastructure_frame, b.infrastructure_frame);
  EXPECT_EQ(a.pair_infrastructure_frame, b.pair_infrastructure_frame);
  EXPECT_EQ(a.vehicle_frame_index, b.vehicle_frame_index);
  EXPECT_EQ(a.infrastructure_frame_index, b.infrastructure_frame_index);
  EXPECT_EQ(a.vehicle_stamp, b.vehicle_stamp);
  EXPECT_EQ(a.infrastructure_stamp, b.infrastructure_stamp);
  EXPECT_EQ(a.vehicle_lidar_to_world.matrix(), b.vehicle_lidar_to_world.matrix());
  EXPECT_EQ(a.infrastructure_to_vehicle.matrix(), b.infrastructure_to_vehicle.matrix());
  EXPECT_EQ(a.vehicle.stamp, b.vehicle.stamp);
  EXPECT_EQ(a.infrastructure.stamp, b.infrastructure.stamp);
  expectAgentsEqual(a.vehicle.agents, b.vehicle.agents);
  expectAgentsEqual(a.infrastructure.agents, b.infrastructure.agents);
  expectAgentsEqual(a.fused.agents, b.fused.agents);
  expectLanesEqual(a.vehicle.lanes, b.vehicle.lanes);
  expectLanesEqual(a.infrastructure.lanes, b.infrastructure.lanes);
  expectLanesEqual(a.fused.lanes, b.fused.lanes);
  EXPECT_EQ(a.fused.frame_stamp, b.fused.frame_stamp);
  EXPECT_EQ(a.fused.time, b.fused.time);
  EXPECT_EQ(a.ego.speed, b.ego.speed);
  EXPECT_EQ(a.ego.acceleration, b.ego.acceleration);
  EXPECT_EQ(a.ego.yaw_rate, b.ego.yaw_rate);
  EXPECT_EQ(a.ego.velocity, b.ego.velocity);
  EXPECT_EQ(a.future.xy, b.future.xy);
  EXPECT_EQ(a.future.yaw, b.future.yaw);
  EXPECT_EQ(a.future.valid, b.future.valid);
  EXPECT_EQ(a.future.command, b.future.command);
  expectGtEqual(a.agents, b.agents);
  for (int k = 0; k < kFutureSteps; ++k)
  {
    EXPECT_EQ(a.future_agents[k].valid, b.future_agents[k].valid) << k;
    expectGtEqual(a.future_agents[k].agents, b.future_agents[k].agents);
  }
  EXPECT_EQ(a.occupancy.config.width, b.occupancy.config.width);
  EXPECT_EQ(a.occupancy.config.height, b.occupancy.config.height);
  EXPECT_EQ(a.occupancy.config.x_min, b.occupancy.config.x_min);
  EXPECT_EQ(a.occupancy.config.y_min, b.occupancy.config.y_min);
  EXPECT_EQ(a.occupancy.config.resolution, b.occupancy.config.resolution);
  EXPECT_EQ(a.occupancy.cells, b.occupancy.cells);
}

std::string tempDir(const std::string& name)
{
  const std::string d =
      (std::filesystem::temp_directory_path() / ("dh_vlm_" + name + "_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(d);
  return d;
}

TEST(SampleFormat, RecordRoundTripKeepsEveryField)
{
  const Sample s = filledSample(3);
  const std::vector<std::uint8_t> bytes = encodeSample(s);
  expectSamplesEqual(s, decodeSample(bytes, "x.bin", 0));
}

TEST(SampleFormat, FolderRoundTripKeepsSamplesHeaderAndMaps)
{
  const std::string dir = tempDir("format");
  DatasetHeader h;
  h.source_root = "/data/spd";
  h.split = "val";
  h.queries = "perception";
  h.occupancy.resolution = 0.5;
  h.occupancy.width = 200;
  {
    SampleWriter w(dir, h);
    SequenceInfo a;
    a.sequence_id = "0001";
    a.location = "loc_a";
    a.scenario = "dense";
    a.control = "all_way_stop";
    a.lanes = 3;
    a.infrastructure_frames = {{"000010", 1.5}, {"000011", 1.6}};
    w.beginSequence(a);
    w.add(filledSample(1));
    w.add(filledSample(2));
    SequenceInfo b;
    b.sequence_id = "0002";
    w.beginSequence(b);
    w.add(filledSample(5));
    data::HdMap map;
    map.location = "loc_a";
    data::MapPolygon sl;
    sl.id = "stopline_0";
    sl.points = {{1, 2}, {3, 4}};
    map.stop_lines.push_back(sl);
    w.writeMap(map);
    w.finish();
  }
  const SampleSet set(dir);
  EXPECT_EQ(set.header().source_root, "/data/spd");
  EXPECT_EQ(set.header().split, "val");
  EXPECT_EQ(set.header().queries, "perception");
  EXPECT_EQ(set.header().occupancy.width, 200);
  EXPECT_EQ(set.header().occupancy.resolution, 0.5);
  EXPECT_EQ(set.header().num_samples, 3u);
  ASSERT_EQ(set.header().sequences.size(), 2u);
  const SequenceInfo& a = set.header().sequences[0];
  EXPECT_EQ(a.control, "all_way_stop");
  EXPECT_EQ(a.lanes, 3);
  EXPECT_EQ(a.scenario, "dense");
  ASSERT_EQ(a.infrastructure_frames.size(), 2u);
  EXPECT_EQ(a.infrastructure_frames[1].frame_id, "000011");
  EXPECT_EQ(a.infrastructure_frames[1].stamp, 1.6);
  const auto first = set.readSequence(0);
  ASSERT_EQ(first.size(), 2u);
  expectSamplesEqual(first[1], filledSample(2));
  const auto second = set.readSequence(1);
  ASSERT_EQ(second.size(), 1u);
  expectSamplesEqual(second[0], filledSample(5));
  EXPECT_EQ(set.loadMap("loc_a").stop_lines.at(0).points.at(1), Eigen::Vector2d(3, 4));
  EXPECT_THROW(set.loadMap("nowhere"), Error);
  EXPECT_THROW(set.readSequence(2), Error);
  std::filesystem::remove_all(dir);
}

// Writes one sequence, then lets `damage` change the file's bytes; the reader must throw
// naming the file.
void expectRefused(const std::function<void(std::vector<char>&)>& damage, const std::string& want)
{
  const std::string dir = tempDir("damage");
  {
    SampleWriter w(dir, DatasetHeader());
    SequenceInfo a;
    a.sequence_id = "0000";
    w.beginSequence(a);
    w.add(filledSample(4));
    w.finish();
  }
  const std::string file = dir + "/samples/0000.bin";
  std::vector<char> bytes;
  {
    std::ifstream in(file, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  damage(bytes);
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }
  const SampleSet set(dir);
  try
  {
    set.readSequence(0);
    ADD_FAILURE() << "accepted a damaged file (" << want << ")";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), file);
    EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(SampleFormat, ReaderRefusesDamagedFiles)
{
  expectRefused([](std::vector<char>& b) { b[0] = 'X'; }, "not a dh_vlm sample file");
  expectRefused([](std::vector<char>& b) { b[8] = 9; }, "unsupported version 9");
  expectRefused([](std::vector<char>& b) { b.resize(b.size() - 10); }, "truncated");
  expectRefused([](std::vector<char>& b) { b[12] = 2; }, "dataset.json says 1");
  // The record's length grows by 4 and 4 bytes are appended: the fields end before the record.
  expectRefused(
      [](std::vector<char>& b)
      {
        std::uint32_t len = 0;
        std::memcpy(&len, b.data() + 16, 4);
        len += 4;
        std::memcpy(b.data() + 16, &len, 4);
        b.insert(b.end(), 4, 0);
      },
      "bytes left after the last field");
  // A lane count far beyond the record.
  expectRefused(
      [](std::vector<char>& b)
      {
        // The first string (sequence id "0007") starts at 20: make its length huge.
        const std::uint32_t huge = 0x7fffffff;
        std::memcpy(b.data() + 20, &huge, 4);
      },
      "exceeds the record");
}

TEST(SampleFormat, HeaderErrorsNameTheField)
{
  const std::string dir = tempDir("header");
  std::filesystem::create_directories(dir);
  EXPECT_THROW(SampleSet{dir}, Error);
  {
    std::ofstream(dir + "/dataset.json") << "{\"format\": \"dh_vlm_samples\", \"version\": 2}";
  }
  try
  {
    SampleSet set(dir);
    ADD_FAILURE();
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "version");
  }
  {
    std::ofstream(dir + "/dataset.json") << "{\"format\": \"dh_vlm_samples\", \"version\": 1, \"source_root\": 3}";
  }
  try
  {
    SampleSet set(dir);
    ADD_FAILURE();
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "source_root");
  }
  std::filesystem::remove_all(dir);
}

GtAgent boxAgent(double x, double y, double l, double w, double yaw)
{
  GtAgent a;
  a.type = data::ObjectClass::kCar;
  a.box.center = {x, y, -1.0};
  a.box.l = l;
  a.box.w = w;
  a.box.h = 1.5;
  a.box.yaw = yaw;
  return a;
}

TEST(Occupancy, HandCountedCells)
{
  const BevGridConfig g;  // 100 x 100 cells of 1 m from (-50, -50)
  // A car at (10.3, -4.2), 4 x 2, axis-aligned: x in [8.3, 12.3] -> cells 58..62, y in
  // [-5.2, -3.2] -> cells 44..46: 15 cells.
  BevGrid grid = rasterizeOccupancy({boxAgent(10.3, -4.2, 4, 2, 0)}, g);
  EXPECT_EQ(grid.occupiedCount(), 15);
  for (int ix = 58; ix <= 62; ++ix)
    for (int iy = 44; iy <= 46; ++iy)
      EXPECT_TRUE(grid.at(ix, iy)) << ix << " " << iy;
  // A 0.5 m pedestrian inside one cell, and one across a cell corner (4 cells).
  EXPECT_EQ(rasterizeOccupancy({boxAgent(0.5, 0.5, 0.5, 0.5, 0)}, g).occupiedCount(), 1);
  EXPECT_TRUE(rasterizeOccupancy({boxAgent(0.5, 0.5, 0.5, 0.5, 0)}, g).at(50, 50));
  EXPECT_EQ(rasterizeOccupancy({boxAgent(1.0, 1.0, 0.5, 0.5, 0)}, g).occupiedCount(), 4);
  // A 2 x 2 m square centred on a cell centre, turned 45 deg: the diamond |dx| + |dy| <= 1.414.
  // Edge neighbours (nearest point at |dx| + |dy| = 0.5) and diagonal ones (1.0) are hit; cells
  // two steps out along an axis start at 1.5: 9 cells.
  EXPECT_EQ(rasterizeOccupancy({boxAgent(0.5, 0.5, 2, 2, M_PI / 4)}, g).occupiedCount(), 9);
  // Outside the grid: nothing; half outside: the inside part only (x in [48, 52] -> 48, 49).
  EXPECT_EQ(rasterizeOccupancy({boxAgent(80, 0, 4, 2, 0)}, g).occupiedCount(), 0);
  EXPECT_EQ(rasterizeOccupancy({boxAgent(50, 0.5, 4, 0.5, 0)}, g).occupiedCount(), 2);
  // Non-finite boxes are skipped.
  EXPECT_EQ(rasterizeOccupancy({boxAgent(NAN, 0, 4, 2, 0)}, g).occupiedCount(), 0);
  BevGridConfig bad;
  bad.resolution = 0;
  EXPECT_THROW(rasterizeOccupancy({}, bad), Error);
}

TEST(Schedule, FiveToOneUsesTheLatestScheduledSweepAtItsAge)
{
  SequenceInfo seq;
  for (int i = 0; i < 20; ++i)
    seq.infrastructure_frames.push_back({std::to_string(i), 100.0 + 0.1 * i});
  Sample s;
  s.infrastructure_frame_index = 13;
  s.vehicle_stamp = 101.33;
  const GuidanceSlot slot = scheduledGuidance(s, seq, 5);
  EXPECT_EQ(slot.infrastructure_frame_index, 10);
  EXPECT_NEAR(slot.age_s, 0.33, 1e-9);
  EXPECT_EQ(guidanceWindow(slot, 5, 5), (std::vector<int>{10, 5, 0}));
  EXPECT_EQ(guidanceWindow(slot, 5, 2), (std::vector<int>{10, 5}));
  s.infrastructure_frame_index = 15;
  EXPECT_EQ(scheduledGuidance(s, seq, 5).infrastructure_frame_index, 15);
  EXPECT_EQ(scheduledGuidance(s, seq, 1).infrastructure_frame_index, 15);
  s.infrastructure_frame_index = -1;
  EXPECT_EQ(scheduledGuidance(s, seq, 5).infrastructure_frame_index, -1);
  EXPECT_TRUE(guidanceWindow(scheduledGuidance(s, seq, 5), 5, 5).empty());
  EXPECT_THROW(scheduledGuidance(s, seq, 0), Error);
}

}  // namespace
}  // namespace dataset
}  // namespace dh_vlm
