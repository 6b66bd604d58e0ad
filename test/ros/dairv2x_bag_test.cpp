// Plain gtest (no ROS master) of the DAIR-V2X -> rosbag conversion and the message
// conversions: converts a synthetic SPD sequence (sim::synthesizeSpd) and a hand-written
// DAIR-V2X-C root with the library behind dairv2x_to_bag, reads the bags back through the
// rosbag API and a tf2 BufferCore, and checks per-topic counts, the tf lookup
// vehicle_lidar <- infrastructure_lidar at every cooperative pair against the core alignment
// function (devkit conventions), message contents against the data set, skipped frames, and
// roots laid out as the releases ship them without camera images. Playback through a master
// is in the rostest (dairv2x_bag.test, dairv2x_bag_node.cpp).
#include "dh_vlm/ros/dairv2x_bag.h"
#include "../core/spd_hand_fixture.h"
#include "bag_test_util.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/DrivingCommand.h>
#include <dh_vlm/HdMap.h>
#include <gtest/gtest.h>
#include <nav_msgs/Path.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2/buffer_core.h>
#include <visualization_msgs/MarkerArray.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <Eigen/Geometry>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>

namespace
{
namespace fs = std::filesystem;
using namespace dh_vlm;
using dh_vlm_test::countTopics;
using dh_vlm_test::expectSameTransform;
using dh_vlm_test::fillBuffer;

constexpr int kFrames = 40;

// A synthetic SPD sequence (with small camera images) and its bag without images, made once
// for all tests of this process.
struct Fixture
{
  static dh_vlm_test::SequenceBag& get()
  {
    static dh_vlm_test::SequenceBag bag("dairv2x_bag_test", kFrames, true);
    return bag;
  }
};

// Whether virtuallidar_to_world is one value (1 mm, 1e-4 rad) over the sequence, computed here
// from the calibration files.
bool infrastructurePoseIsConstant(const data::SpdDataset& ds, const data::SpdSequence& seq)
{
  const Eigen::Isometry3d first =
      ds.loadInfrastructureCalib(ds.infrastructureFrames()[seq.infrastructure_frames.front()]).virtuallidar_to_world;
  for (std::size_t i : seq.infrastructure_frames)
  {
    const Eigen::Isometry3d d =
        first.inverse() * ds.loadInfrastructureCalib(ds.infrastructureFrames()[i]).virtuallidar_to_world;
    if (d.translation().norm() >= 1e-3 || Eigen::AngleAxisd(d.rotation()).angle() >= 1e-4)
    {
      return false;
    }
  }
  return true;
}

std::int64_t vehicleTime(const data::SpdDataset& ds, const data::SpdCooperativePair& pair)
{
  return ds.vehicleFrame(pair.vehicle_frame).pointcloud_timestamp_us;
}
std::int64_t infraTime(const data::SpdDataset& ds, const data::SpdCooperativePair& pair)
{
  return ds.infrastructureFrame(pair.infrastructure_frame).pointcloud_timestamp_us;
}

TEST(DairV2xBag, TopicCountsMatchTheDataSet)
{
  auto& f = Fixture::get();
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  const std::size_t nv = seq.vehicle_frames.size();
  const std::size_t ni = seq.infrastructure_frames.size();
  ASSERT_EQ(nv, static_cast<std::size_t>(kFrames));
  ASSERT_GT(ni, 0u);

  // One /tf message per vehicle sweep (world -> vehicle_novatel), plus one per
  // infrastructure sweep when the roadside calibration varies within the sequence.
  const bool infra_static = infrastructurePoseIsConstant(*f.dataset, seq);
  EXPECT_EQ(f.summary.infrastructure_pose_static, infra_static);
  const auto counts = countTopics(f.bag_path);
  const std::map<std::string, std::size_t> expected = {
      {rosglue::kVehiclePointsTopic, nv},
      {rosglue::kInfrastructurePointsTopic, ni},
      {rosglue::kTfTopic, nv + (infra_static ? 0 : ni)},
      {rosglue::kTfStaticTopic, 1},
      {rosglue::kVehicleCommandTopic, nv},
      {rosglue::kGroundTruthObjectsTopic, nv},
      {rosglue::kGroundTruthObjectListTopic, nv},
      {rosglue::kGroundTruthEgoFutureTopic, nv},
      {rosglue::kMapTopic, 1},
      {rosglue::kMapMarkersTopic, 1},
  };
  EXPECT_EQ(counts, expected);
  // The converter's own summary agrees with what is in the file.
  std::map<std::string, std::size_t> reported;
  for (const auto& [topic, stats] : f.summary.topics)
  {
    reported[topic] = stats.messages;
  }
  EXPECT_EQ(reported, expected);
  EXPECT_EQ(f.summary.vehicle_frames, nv);
  EXPECT_EQ(f.summary.infrastructure_frames, ni);
  EXPECT_EQ(f.summary.cooperative_frames, seq.cooperative_pairs.size());
  // Cooperative labels on the paired frames, the vehicle's own on the others.
  EXPECT_EQ(f.summary.cooperative_label_frames, seq.cooperative_pairs.size());
  EXPECT_EQ(f.summary.vehicle_label_frames, nv - seq.cooperative_pairs.size());
  EXPECT_EQ(f.summary.skipped_frames, 0u);
  EXPECT_EQ(f.summary.file_bytes, fs::file_size(f.bag_path));
}

// Checks the tf lookup vehicle_lidar (vehicle sweep time) <- infrastructure_lidar (paired
// infrastructure sweep time) of a converted sequence against the core alignment at every
// cooperative pair. Returns how far a single world-frame correction (the offset rotated once
// with the ego's first heading) would be off at worst: nonzero only when the ego turns.
double checkTfAtEveryPair(const data::SpdDataset& dataset, const std::string& sequence_id, const std::string& bag_path,
                          const rosglue::BagSummary& summary)
{
  tf2::BufferCore buffer(ros::Duration(3600.0));
  fillBuffer(bag_path, buffer);
  const data::SpdSequence& seq = dataset.sequence(sequence_id);
  EXPECT_FALSE(seq.cooperative_pairs.empty());
  if (seq.cooperative_pairs.empty())
  {
    return 0.0;
  }
  const data::SpdCooperativePair& first_pair = dataset.cooperativePairs()[seq.cooperative_pairs.front()];
  const Eigen::Matrix3d first_rotation =
      dataset.loadVehicleCalib(dataset.vehicleFrame(first_pair.vehicle_frame)).lidarToWorld().rotation();
  double largest_static_error = 0.0;
  for (std::size_t index : seq.cooperative_pairs)
  {
    const data::SpdCooperativePair& pair = dataset.cooperativePairs()[index];
    const Eigen::Isometry3d expected = dataset.infraToVehicleLidar(pair);  // core alignment
    const ros::Time tv = rosglue::timeFromMicroseconds(vehicleTime(dataset, pair));
    const ros::Time ti = rosglue::timeFromMicroseconds(infraTime(dataset, pair));
    // Time travel: target at the vehicle sweep time, source at the infrastructure sweep time.
    const auto stamped = buffer.lookupTransform(rosglue::kVehicleLidarFrame, tv, rosglue::kInfrastructureLidarFrame, ti,
                                                rosglue::kWorldFrame);
    expectSameTransform(expected, rosglue::fromTransformMsg(stamped.transform), 1e-6, 1e-8,
                        "pair " + pair.vehicle_frame + "/" + pair.infrastructure_frame);
    if (summary.infrastructure_pose_static)
    {
      // Same result at a single time when infrastructure_lidar is static.
      const auto same_time =
          buffer.lookupTransform(rosglue::kVehicleLidarFrame, rosglue::kInfrastructureLidarFrame, tv);
      expectSameTransform(expected, rosglue::fromTransformMsg(same_time.transform), 1e-6, 1e-8,
                          "pair " + pair.vehicle_frame + " at the vehicle time");
    }

    const data::VehicleCalib calib = dataset.loadVehicleCalib(dataset.vehicleFrame(pair.vehicle_frame));
    const Eigen::Vector3d d(pair.system_error_offset.delta_x, pair.system_error_offset.delta_y, 0.0);
    const Eigen::Vector3d static_world_shift = first_rotation * d;
    const Eigen::Vector3d true_world_shift = calib.lidarToWorld().rotation() * d;
    largest_static_error = std::max(largest_static_error, (static_world_shift - true_world_shift).norm());
  }
  return largest_static_error;
}

TEST(DairV2xBag, TfLookupEqualsDevkitCorrectedTransformAtEveryPair)
{
  auto& f = Fixture::get();
  checkTfAtEveryPair(*f.dataset, f.sequence_id, f.bag_path, f.summary);
}

TEST(DairV2xBag, TfLookupStaysRightWhileTheEgoTurns)
{
  // A single world-frame correction would only be right while the ego keeps its heading. The
  // synthetic ego drives straight for its first ~10 s, so this uses the hand-built sequence,
  // whose ego turns left within 6 s, to exercise the per-frame treatment.
  auto& f = Fixture::get();
  const fs::path root = f.dir.path() / "hand_spd";
  dh_vlm_test::hand_spd::write(root.string(), 60);
  const data::SpdDataset dataset(root.string());
  const std::string bag_path = (f.dir.path() / "hand_spd.bag").string();
  const rosglue::BagSummary summary =
      rosglue::writeSpdSequenceBag(dataset, dh_vlm_test::hand_spd::kSequenceId, bag_path, rosglue::BagWriterOptions());
  // The written roadside pose varies with the ego's pose (it carries the calibration error in
  // the vehicle frame), so world -> infrastructure_lidar goes per sweep on /tf.
  EXPECT_FALSE(summary.infrastructure_pose_static);
  const double largest_static_error =
      checkTfAtEveryPair(dataset, dh_vlm_test::hand_spd::kSequenceId, bag_path, summary);
  EXPECT_GT(largest_static_error, 1e-3) << "the hand-built ego should turn, so that a static correction would be wrong";
}

TEST(DairV2xBag, MessagesCarryTheDataSetContent)
{
  auto& f = Fixture::get();
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  const data::SpdVehicleFrame& v0 = f.dataset->vehicleFrames()[seq.vehicle_frames.front()];
  const data::SpdInfraFrame& i0 = f.dataset->infrastructureFrames()[seq.infrastructure_frames.front()];
  const ros::Time tv0 = rosglue::timeFromMicroseconds(v0.pointcloud_timestamp_us);
  const ros::Time ti0 = rosglue::timeFromMicroseconds(i0.pointcloud_timestamp_us);

  std::vector<data::TimedPose> poses = f.dataset->vehiclePoses(f.sequence_id);
  const data::EgoFuture future0 = data::computeEgoFuture(poses, 0);

  rosbag::Bag bag(f.bag_path, rosbag::bagmode::Read);
  bool seen_vehicle = false;
  bool seen_infra = false;
  bool seen_markers = false;
  bool seen_path = false;
  bool seen_command = false;
  for (const rosbag::MessageInstance& m : rosbag::View(bag))
  {
    if (m.getTopic() == rosglue::kVehiclePointsTopic && !seen_vehicle)
    {
      seen_vehicle = true;
      const auto msg = m.instantiate<sensor_msgs::PointCloud2>();
      ASSERT_TRUE(msg);
      EXPECT_EQ(msg->header.frame_id, rosglue::kVehicleLidarFrame);
      EXPECT_EQ(msg->header.stamp, tv0);
      EXPECT_EQ(m.getTime(), tv0);
      std::vector<std::string> names;
      for (const auto& field : msg->fields)
      {
        names.push_back(field.name);
      }
      EXPECT_EQ(names, (std::vector<std::string>{"x", "y", "z", "intensity", "timestamp"}));
      const data::PointCloud expected = f.dataset->loadVehicleCloud(v0);
      const data::PointCloud actual = rosglue::fromPointCloud2(*msg);
      ASSERT_EQ(actual.size(), expected.size());
      ASSERT_TRUE(actual.hasTimestamp());
      for (std::size_t k = 0; k < expected.size(); ++k)
      {
        ASSERT_EQ(actual.points[k], expected.points[k]) << "point " << k;
        ASSERT_EQ(actual.intensity[k], expected.intensity[k]) << "point " << k;
        ASSERT_EQ(actual.timestamp[k], expected.timestamp[k]) << "point " << k;
      }
    }
    else if (m.getTopic() == rosglue::kInfrastructurePointsTopic && !seen_infra)
    {
      seen_infra = true;
      const auto msg = m.instantiate<sensor_msgs::PointCloud2>();
      ASSERT_TRUE(msg);
      EXPECT_EQ(msg->header.frame_id, rosglue::kInfrastructureLidarFrame);
      EXPECT_EQ(msg->header.stamp, ti0);  // its own sweep time, not the vehicle's
      EXPECT_EQ(msg->fields.size(), 4u);
      const data::PointCloud expected = f.dataset->loadInfrastructureCloud(i0);
      EXPECT_EQ(rosglue::fromPointCloud2(*msg).points, expected.points);
    }
    else if (m.getTopic() == rosglue::kGroundTruthObjectsTopic && !seen_markers)
    {
      seen_markers = true;
      const auto msg = m.instantiate<visualization_msgs::MarkerArray>();
      ASSERT_TRUE(msg);
      const data::SpdCooperativePair* pair = f.dataset->pairOfVehicleFrame(v0.frame_id);
      const std::vector<data::Label> labels =
          pair ? f.dataset->loadCooperativeLabels(*pair) : f.dataset->loadVehicleLidarLabels(v0);
      ASSERT_FALSE(labels.empty());
      ASSERT_EQ(msg->markers.size(), 1 + 3 * labels.size());
      EXPECT_EQ(msg->markers[0].action, visualization_msgs::Marker::DELETEALL);
      const auto& cube = msg->markers[1];
      EXPECT_EQ(cube.type, visualization_msgs::Marker::CUBE);
      EXPECT_EQ(cube.header.frame_id, rosglue::kVehicleLidarFrame);
      EXPECT_DOUBLE_EQ(cube.pose.position.x, labels[0].box.center.x());
      EXPECT_DOUBLE_EQ(cube.scale.x, labels[0].box.l);
      EXPECT_NEAR(2.0 * std::atan2(cube.pose.orientation.z, cube.pose.orientation.w), labels[0].box.yaw, 1e-9);
      EXPECT_NE(msg->markers[3].text.find(labels[0].track_id), std::string::npos);
    }
    else if (m.getTopic() == rosglue::kGroundTruthEgoFutureTopic && !seen_path)
    {
      seen_path = true;
      const auto msg = m.instantiate<nav_msgs::Path>();
      ASSERT_TRUE(msg);
      EXPECT_EQ(msg->header.frame_id, rosglue::kVehicleLidarFrame);
      ASSERT_EQ(msg->poses.size(), 1u + static_cast<std::size_t>(future0.numValid()));
      ASSERT_GE(future0.numValid(), 1);
      EXPECT_NEAR(msg->poses[1].pose.position.x, future0.xy[0].x(), 1e-9);
      EXPECT_NEAR(msg->poses[1].pose.position.y, future0.xy[0].y(), 1e-9);
      EXPECT_EQ(msg->poses[1].header.stamp, tv0 + ros::Duration(0.5));
    }
    else if (m.getTopic() == rosglue::kVehicleCommandTopic && !seen_command)
    {
      seen_command = true;
      const auto msg = m.instantiate<dh_vlm::DrivingCommand>();
      ASSERT_TRUE(msg);
      EXPECT_EQ(msg->command, static_cast<std::uint8_t>(future0.command));
      EXPECT_NEAR(msg->ego_speed, data::egoSpeed(poses, 0), 1e-4);
    }
  }
  EXPECT_TRUE(seen_vehicle && seen_infra && seen_markers && seen_path && seen_command);
}

// Segments (point pairs) a LINE_LIST of these polylines holds, counted from the map.
std::size_t segmentPoints(const std::vector<const std::vector<Eigen::Vector2d>*>& lines, bool closed)
{
  std::size_t n = 0;
  for (const auto* line : lines)
  {
    if (line->size() >= 2)
    {
      n += 2 * (closed && line->size() > 2 ? line->size() : line->size() - 1);
    }
  }
  return n;
}

TEST(DairV2xBag, MapTopicsAreLatchedAndRoundTripTheMapFile)
{
  auto& f = Fixture::get();
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  ASSERT_FALSE(seq.intersection_loc.empty());
  const data::HdMap expected = f.dataset->loadMap(seq.intersection_loc);
  ASSERT_FALSE(expected.lanes.empty());
  ASSERT_FALSE(expected.crosswalks.empty());
  EXPECT_EQ(f.summary.map_location, seq.intersection_loc);

  rosbag::Bag bag(f.bag_path, rosbag::bagmode::Read);
  std::size_t maps = 0;
  for (const rosbag::MessageInstance& m : rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kMapTopic))))
  {
    ++maps;
    // Latched, so that a node started after the first second of playback still gets it.
    EXPECT_EQ(m.getConnectionHeader()->at("latching"), "1");
    EXPECT_EQ(m.getTime(), f.summary.start);
    const auto msg = m.instantiate<dh_vlm::HdMap>();
    ASSERT_TRUE(msg);
    EXPECT_EQ(msg->header.frame_id, rosglue::kWorldFrame);
    EXPECT_EQ(msg->location, seq.intersection_loc);
    // Back in core types it is the map file, element for element.
    const data::HdMap back = rosglue::fromHdMapMsg(*msg);
    ASSERT_EQ(back.lanes.size(), expected.lanes.size());
    for (std::size_t i = 0; i < back.lanes.size(); ++i)
    {
      const data::MapLane& a = back.lanes[i];
      const data::MapLane& b = expected.lanes[i];
      EXPECT_EQ(a.id, b.id);
      EXPECT_EQ(a.lane_type, b.lane_type);
      EXPECT_EQ(a.turn_direction, b.turn_direction);
      EXPECT_EQ(a.is_intersection, b.is_intersection);
      EXPECT_EQ(a.has_traffic_control, b.has_traffic_control);
      EXPECT_EQ(a.centerline, b.centerline) << a.id;
      EXPECT_EQ(a.left_boundary, b.left_boundary) << a.id;
      EXPECT_EQ(a.right_boundary, b.right_boundary) << a.id;
      EXPECT_EQ(a.predecessors, b.predecessors) << a.id;
      EXPECT_EQ(a.successors, b.successors) << a.id;
      EXPECT_EQ(a.l_neighbor_id, b.l_neighbor_id) << a.id;
      EXPECT_EQ(a.r_neighbor_id, b.r_neighbor_id) << a.id;
    }
    const std::pair<const std::vector<data::MapPolygon>*, const std::vector<data::MapPolygon>*> kinds[] = {
        {&back.stop_lines, &expected.stop_lines},
        {&back.crosswalks, &expected.crosswalks},
        {&back.junctions, &expected.junctions}};
    for (const auto& [a, b] : kinds)
    {
      ASSERT_EQ(a->size(), b->size());
      for (std::size_t i = 0; i < a->size(); ++i)
      {
        EXPECT_EQ((*a)[i].id, (*b)[i].id);
        EXPECT_EQ((*a)[i].points, (*b)[i].points) << (*a)[i].id;
      }
    }
  }
  EXPECT_EQ(maps, 1u);

  // The rviz line lists: one LINE_LIST per kind with every segment of the map, at the road
  // height below the ego's first LiDAR pose.
  const double road_z = f.dataset->loadVehicleCalib(f.dataset->vehicleFrames()[seq.vehicle_frames.front()])
                            .lidarToWorld()
                            .translation()
                            .z() -
                        1.95;
  std::vector<const std::vector<Eigen::Vector2d>*> centerlines, boundaries, stop_lines, crosswalks, junctions;
  for (const auto& lane : expected.lanes)
  {
    centerlines.push_back(&lane.centerline);
    boundaries.push_back(&lane.left_boundary);
    boundaries.push_back(&lane.right_boundary);
  }
  for (const auto& p : expected.stop_lines)
  {
    stop_lines.push_back(&p.points);
  }
  for (const auto& p : expected.crosswalks)
  {
    crosswalks.push_back(&p.points);
  }
  for (const auto& p : expected.junctions)
  {
    junctions.push_back(&p.points);
  }
  const std::map<std::string, std::size_t> expected_points = {{"lane_centerlines", segmentPoints(centerlines, false)},
                                                              {"lane_boundaries", segmentPoints(boundaries, false)},
                                                              {"stop_lines", segmentPoints(stop_lines, false)},
                                                              {"crosswalks", segmentPoints(crosswalks, true)},
                                                              {"junctions", segmentPoints(junctions, true)}};
  std::size_t marker_messages = 0;
  for (const rosbag::MessageInstance& m : rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kMapMarkersTopic))))
  {
    ++marker_messages;
    EXPECT_EQ(m.getConnectionHeader()->at("latching"), "1");
    const auto msg = m.instantiate<visualization_msgs::MarkerArray>();
    ASSERT_TRUE(msg);
    std::map<std::string, std::size_t> points;
    for (const auto& marker : msg->markers)
    {
      EXPECT_EQ(marker.type, visualization_msgs::Marker::LINE_LIST);
      EXPECT_EQ(marker.header.frame_id, rosglue::kWorldFrame);
      points[marker.ns] += marker.points.size();
      for (const auto& p : marker.points)
      {
        ASSERT_NEAR(p.z, road_z, 1e-9);
      }
    }
    std::map<std::string, std::size_t> nonzero;
    for (const auto& [ns, n] : expected_points)
    {
      if (n > 0)
      {
        nonzero[ns] = n;
      }
    }
    EXPECT_EQ(points, nonzero);
  }
  EXPECT_EQ(marker_messages, 1u);
}

bool someReasonNames(const std::vector<std::string>& reasons, const std::vector<std::string>& parts);

TEST(DairV2xBag, SequenceWithoutMapFileWarnsAndWritesNoMapTopics)
{
  auto& f = Fixture::get();
  const fs::path root = f.dir.path() / "spd_no_map";
  fs::remove_all(root);
  fs::copy(f.dir.path() / "spd", root, fs::copy_options::recursive);
  fs::remove_all(root / "maps");
  const data::SpdDataset dataset(root.string());
  const std::string bag_path = (f.dir.path() / "spd_no_map.bag").string();
  const rosglue::BagSummary s =
      rosglue::writeSpdSequenceBag(dataset, f.sequence_id, bag_path, rosglue::BagWriterOptions());
  EXPECT_TRUE(s.map_location.empty());
  EXPECT_TRUE(someReasonNames(s.warnings, {"no HD map", dataset.sequence(f.sequence_id).intersection_loc}));
  const auto counts = countTopics(bag_path);
  EXPECT_EQ(counts.count(rosglue::kMapTopic), 0u);
  EXPECT_EQ(counts.count(rosglue::kMapMarkersTopic), 0u);
  EXPECT_EQ(counts.at(rosglue::kVehiclePointsTopic), dataset.sequence(f.sequence_id).vehicle_frames.size());
}

TEST(DairV2xBag, MissingFramesAreSkippedAndCountedOrNamed)
{
  auto& f = Fixture::get();
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  // Truncate one vehicle point cloud after the data set was read: the writer hits it.
  const fs::path broken = f.dir.path() / "broken";
  fs::remove_all(broken);
  fs::copy(f.dir.path() / "spd", broken, fs::copy_options::recursive);
  const data::SpdDataset dataset(broken.string());
  const data::SpdVehicleFrame& victim = dataset.vehicleFrames()[seq.vehicle_frames[3]];
  const std::string cloud_path = dataset.resolve("vehicle-side", victim.pointcloud_path);
  fs::resize_file(cloud_path, fs::file_size(cloud_path) / 2);
  rosglue::BagWriterOptions strict;
  try
  {
    rosglue::writeSpdSequenceBag(dataset, f.sequence_id, (broken / "strict.bag").string(), strict);
    ADD_FAILURE() << "a broken point cloud must fail without skip_missing";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find(victim.frame_id), std::string::npos) << e.what();
  }
  rosglue::BagWriterOptions lenient;
  lenient.skip_missing = true;
  const rosglue::BagSummary s =
      rosglue::writeSpdSequenceBag(dataset, f.sequence_id, (broken / "lenient.bag").string(), lenient);
  EXPECT_EQ(s.skipped_frames, 1u);
  ASSERT_EQ(s.skip_reasons.size(), 1u);
  EXPECT_NE(s.skip_reasons[0].find(victim.frame_id), std::string::npos);
  EXPECT_EQ(s.vehicle_frames, seq.vehicle_frames.size() - 1);
  EXPECT_EQ(countTopics((broken / "lenient.bag").string()).at(rosglue::kVehiclePointsTopic),
            seq.vehicle_frames.size() - 1);
}

Eigen::Isometry3d pose(double x, double y, double yaw)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, 0.5);
  return t;
}

void writeText(const fs::path& path, const std::string& text)
{
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
}

// A two-frame DAIR-V2X-C root written here: two intersections (different roadside poses),
// nonzero offsets, side data_info.json files with the timestamps. Laid out as the release is
// when only the point clouds are downloaded: data_info names camera images, none exists.
fs::path writeDairV2xC(const fs::path& root)
{
  fs::remove_all(root);
  writeText(root / "cooperative/data_info.json", R"([
    {"infrastructure_image_path": "infrastructure-side/image/000009.jpg",
     "infrastructure_pointcloud_path": "infrastructure-side/velodyne/000009.pcd",
     "vehicle_image_path": "vehicle-side/image/015344.jpg",
     "vehicle_pointcloud_path": "vehicle-side/velodyne/015344.pcd",
     "cooperative_label_path": "cooperative/label_world/015344.json",
     "system_error_offset": {"delta_x": 0.5, "delta_y": -0.25}},
    {"infrastructure_image_path": "infrastructure-side/image/000020.jpg",
     "infrastructure_pointcloud_path": "infrastructure-side/velodyne/000020.pcd",
     "vehicle_image_path": "vehicle-side/image/015300.jpg",
     "vehicle_pointcloud_path": "vehicle-side/velodyne/015300.pcd",
     "cooperative_label_path": "cooperative/label_world/015300.json",
     "system_error_offset": {"delta_x": -0.3, "delta_y": 0.7}}
  ])");
  // 015300 is recorded before 015344: the bag must come out in vehicle-time order. No batch_id:
  // one record of both (a root written by other tools).
  writeText(root / "vehicle-side/data_info.json", R"([
    {"frame_id": "015344", "pointcloud_timestamp": "1626155200100000", "image_timestamp": "1626155200090000",
     "image_path": "image/015344.jpg"},
    {"frame_id": "015300", "pointcloud_timestamp": "1626155100100000", "image_timestamp": "1626155100090000",
     "image_path": "image/015300.jpg"}])");
  writeText(root / "infrastructure-side/data_info.json", R"([
    {"frame_id": "000009", "pointcloud_timestamp": "1626155200130000", "image_timestamp": "1626155200120000",
     "image_path": "image/000009.jpg"},
    {"frame_id": "000020", "pointcloud_timestamp": "1626155100160000", "image_timestamp": "1626155100150000",
     "image_path": "image/000020.jpg"}])");
  data::PointCloud v;
  v.points = {{1, 2, 0}, {4, 5, 1}};
  v.intensity = {10, 20};
  v.timestamp = {1.5, 1.6};
  data::PointCloud i = v;
  i.timestamp.clear();
  data::Label box;
  box.type = data::ObjectClass::kCar;
  box.track_id = "7";
  box.box.center = Eigen::Vector3d(30, 40, 1);
  box.box.l = 4;
  box.box.w = 2;
  box.box.h = 1.5;
  for (const std::string f : {"015344", "015300"})
  {
    data::writePcd((root / ("vehicle-side/velodyne/" + f + ".pcd")).string(), v, data::PcdLayout::kVehicle);
    data::writeTransform((root / ("vehicle-side/calib/lidar_to_novatel/" + f + ".json")).string(), pose(1.0, 0.0, 0.01),
                         true);
    data::writeTransform((root / ("vehicle-side/calib/novatel_to_world/" + f + ".json")).string(),
                         f == "015344" ? pose(20.0, 30.0, 1.2) : pose(-50.0, 10.0, -0.4));
    data::writeLabels((root / ("cooperative/label_world/" + f + ".json")).string(), {box});
    data::writeLabels((root / ("vehicle-side/label/lidar/" + f + ".json")).string(), {box});
  }
  for (const std::string f : {"000009", "000020"})
  {
    data::writePcd((root / ("infrastructure-side/velodyne/" + f + ".pcd")).string(), i,
                   data::PcdLayout::kInfrastructure);
    data::writeTransform((root / ("infrastructure-side/calib/virtuallidar_to_world/" + f + ".json")).string(),
                         f == "000009" ? pose(35.0, 25.0, 2.0) : pose(-40.0, 0.0, 0.3));
    data::writeLabels((root / ("infrastructure-side/label/virtuallidar/" + f + ".json")).string(), {box, box});
  }
  return root;
}

// What writeDairV2xC's record converts to: every frame of each side with its own labels or the
// pair's, tf per sweep (the two roadside frames have different poses), ego future and command
// per vehicle frame.
const std::map<std::string, std::size_t> kDairV2xCFixtureTopics = {
    {rosglue::kVehiclePointsTopic, 2},
    {rosglue::kInfrastructurePointsTopic, 2},
    {rosglue::kTfTopic, 4},
    {rosglue::kTfStaticTopic, 1},
    {rosglue::kGroundTruthObjectsTopic, 2},
    {rosglue::kGroundTruthObjectListTopic, 2},
    {rosglue::kInfrastructureGroundTruthObjectsTopic, 2},
    {rosglue::kInfrastructureGroundTruthObjectListTopic, 2},
    {rosglue::kVehicleCommandTopic, 2},
    {rosglue::kGroundTruthEgoFutureTopic, 2}};

TEST(DairV2xBag, DairV2xCFramesInTimeOrderWithWorldFrameOffset)
{
  auto& f = Fixture::get();
  const fs::path root = writeDairV2xC(f.dir.path() / "dair_v2x_c");
  const data::DairV2xCDataset dataset(root.string());
  ASSERT_EQ(dataset.frames().size(), 2u);
  const std::string bag_path = (f.dir.path() / "c.bag").string();
  const rosglue::BagSummary s = rosglue::writeDairV2xCBag(dataset, bag_path, rosglue::BagWriterOptions());
  EXPECT_EQ(s.cooperative_frames, 2u);
  const std::map<std::string, std::size_t> expected = kDairV2xCFixtureTopics;
  EXPECT_EQ(countTopics(bag_path), expected);

  // Vehicle clouds in time order: 015300 first.
  {
    rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
    std::vector<ros::Time> stamps;
    for (const rosbag::MessageInstance& m :
         rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kVehiclePointsTopic))))
    {
      stamps.push_back(m.getTime());
    }
    ASSERT_EQ(stamps.size(), 2u);
    EXPECT_EQ(stamps[0], rosglue::timeFromMicroseconds(1626155100100000));
    EXPECT_EQ(stamps[1], rosglue::timeFromMicroseconds(1626155200100000));
  }

  tf2::BufferCore buffer(ros::Duration(3600.0));
  fillBuffer(bag_path, buffer);
  const std::map<std::string, std::pair<std::int64_t, std::int64_t>> times = {
      {"015344", {1626155200100000, 1626155200130000}}, {"015300", {1626155100100000, 1626155100160000}}};
  for (const data::DairV2xCFrame& frame : dataset.frames())
  {
    const auto& [tv, ti] = times.at(frame.vehicle_frame);
    const auto t = buffer.lookupTransform(rosglue::kVehicleLidarFrame, rosglue::timeFromMicroseconds(tv),
                                          rosglue::kInfrastructureLidarFrame, rosglue::timeFromMicroseconds(ti),
                                          rosglue::kWorldFrame);
    expectSameTransform(dataset.infraToVehicleLidar(frame), rosglue::fromTransformMsg(t.transform), 1e-6, 1e-8,
                        "DAIR-V2X-C frame " + frame.vehicle_frame);
    // The offset is a world-frame shift of the roadside pose (DAIR-V2X-C convention).
    const auto w = buffer.lookupTransform(rosglue::kWorldFrame, rosglue::kInfrastructureLidarFrame,
                                          rosglue::timeFromMicroseconds(ti));
    const Eigen::Isometry3d raw = data::readTransform(
        (root / ("infrastructure-side/calib/virtuallidar_to_world/" + frame.infrastructure_frame + ".json")).string());
    const Eigen::Vector3d shift = rosglue::fromTransformMsg(w.transform).translation() - raw.translation();
    EXPECT_NEAR(shift.x(), frame.system_error_offset.delta_x, 1e-9);
    EXPECT_NEAR(shift.y(), frame.system_error_offset.delta_y, 1e-9);
    EXPECT_NEAR(shift.z(), 0.0, 1e-9);
  }

  // A pair whose roadside frame has no record in its side's data_info.json is named (file and
  // frame), or left out of the record on request: its vehicle frame then carries the vehicle's
  // own labels and the roadside frame is not written.
  writeText(root / "infrastructure-side/data_info.json",
            R"([{"frame_id": "000009", "pointcloud_timestamp": "1626155200130000"}])");
  try
  {
    const data::DairV2xCDataset strict(root.string());
    ADD_FAILURE() << "a pair without a roadside record must fail";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("infrastructure-side/data_info.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("000020"), std::string::npos) << e.what();
  }
  data::DatasetOptions lenient_reading;
  lenient_reading.skip_missing = true;
  const data::DairV2xCDataset lenient(root.string(), lenient_reading);
  EXPECT_EQ(lenient.skipped().count(), 1u);
  ASSERT_EQ(lenient.records().size(), 1u);
  EXPECT_EQ(lenient.records()[0].pairs.size(), 1u);
  const rosglue::BagSummary skipped = rosglue::writeDairV2xCBag(lenient, bag_path, rosglue::BagWriterOptions());
  EXPECT_EQ(skipped.vehicle_frames, 2u);
  EXPECT_EQ(skipped.infrastructure_frames, 1u);
  EXPECT_EQ(skipped.cooperative_frames, 1u);
  EXPECT_EQ(skipped.cooperative_label_frames, 1u);
  EXPECT_EQ(skipped.vehicle_label_frames, 1u);
}

// Whether some entry of reasons contains every given part.
bool someReasonNames(const std::vector<std::string>& reasons, const std::vector<std::string>& parts)
{
  for (const std::string& r : reasons)
  {
    bool all = true;
    for (const std::string& p : parts)
    {
      all = all && r.find(p) != std::string::npos;
    }
    if (all)
    {
      return true;
    }
  }
  return false;
}

TEST(DairV2xBag, DairV2xCRootWithoutImagesConvertsWithAndWithoutImages)
{
  auto& f = Fixture::get();
  const fs::path root = writeDairV2xC(f.dir.path() / "dair_v2x_c_no_images");
  const std::map<std::string, std::size_t> expected = kDairV2xCFixtureTopics;
  for (const bool skip_missing : {false, true})
  {
    data::DatasetOptions dataset_options;
    dataset_options.skip_missing = skip_missing;
    const data::DairV2xCDataset dataset(root.string(), dataset_options);
    ASSERT_EQ(dataset.frames().size(), 2u);
    EXPECT_EQ(dataset.skipped().count(), 0u);
    const std::string suffix = skip_missing ? "_skip" : "";

    // Without images nothing looks for the image files.
    rosglue::BagWriterOptions plain;
    plain.skip_missing = skip_missing;
    const std::string plain_bag = (f.dir.path() / ("c_no_images" + suffix + ".bag")).string();
    const rosglue::BagSummary a = rosglue::writeDairV2xCBag(dataset, plain_bag, plain);
    EXPECT_EQ(a.cooperative_frames, 2u);
    EXPECT_EQ(a.skipped_frames, 0u);
    EXPECT_EQ(a.missing_images, 0u);
    EXPECT_TRUE(a.skip_reasons.empty());
    EXPECT_EQ(countTopics(plain_bag), expected);

    // With images every frame is still written, without its images, each missing file named.
    rosglue::BagWriterOptions images = plain;
    images.images = true;
    const std::string images_bag = (f.dir.path() / ("c_images" + suffix + ".bag")).string();
    const rosglue::BagSummary b = rosglue::writeDairV2xCBag(dataset, images_bag, images);
    EXPECT_EQ(b.cooperative_frames, 2u);
    EXPECT_EQ(b.vehicle_frames, 2u);
    EXPECT_EQ(b.infrastructure_frames, 2u);
    EXPECT_EQ(b.skipped_frames, 0u);
    EXPECT_EQ(b.missing_images, 4u);
    ASSERT_EQ(b.skip_reasons.size(), 4u);
    for (const std::string file : {"vehicle-side/image/015344.jpg", "vehicle-side/image/015300.jpg",
                                   "infrastructure-side/image/000009.jpg", "infrastructure-side/image/000020.jpg"})
    {
      EXPECT_TRUE(someReasonNames(b.skip_reasons, {(root / file).string(), "not found"})) << file;
    }
    EXPECT_EQ(countTopics(images_bag), expected);
  }
}

TEST(DairV2xBag, SpdRootWithoutImagesConvertsWithAndWithoutImages)
{
  auto& f = Fixture::get();
  // The fixture's data set with every image file removed; data_info still names them.
  const fs::path root = f.dir.path() / "spd_no_images";
  fs::remove_all(root);
  fs::copy(f.dir.path() / "spd", root, fs::copy_options::recursive);
  ASSERT_TRUE(fs::is_directory(root / "vehicle-side/image"));
  fs::remove_all(root / "vehicle-side/image");
  fs::remove_all(root / "infrastructure-side/image");
  const data::SpdSequence& fixture_seq = f.dataset->sequence(f.sequence_id);
  const std::size_t nv = fixture_seq.vehicle_frames.size();
  const std::size_t ni = fixture_seq.infrastructure_frames.size();
  const auto expected = countTopics(f.bag_path);

  for (const bool skip_missing : {false, true})
  {
    data::DatasetOptions dataset_options;
    dataset_options.skip_missing = skip_missing;
    const data::SpdDataset dataset(root.string(), dataset_options);
    EXPECT_EQ(dataset.skipped().count(), 0u);
    ASSERT_EQ(dataset.sequence(f.sequence_id).vehicle_frames.size(), nv);
    ASSERT_FALSE(dataset.vehicleFrames()[0].image_path.empty());
    const std::string suffix = skip_missing ? "_skip" : "";

    rosglue::BagWriterOptions plain;
    plain.skip_missing = skip_missing;
    const std::string plain_bag = (f.dir.path() / ("spd_no_images" + suffix + ".bag")).string();
    const rosglue::BagSummary a = rosglue::writeSpdSequenceBag(dataset, f.sequence_id, plain_bag, plain);
    EXPECT_EQ(a.vehicle_frames, nv);
    EXPECT_EQ(a.infrastructure_frames, ni);
    EXPECT_EQ(a.skipped_frames, 0u);
    EXPECT_EQ(a.missing_images, 0u);
    EXPECT_EQ(countTopics(plain_bag), expected);

    rosglue::BagWriterOptions images = plain;
    images.images = true;
    const std::string images_bag = (f.dir.path() / ("spd_images" + suffix + ".bag")).string();
    const rosglue::BagSummary b = rosglue::writeSpdSequenceBag(dataset, f.sequence_id, images_bag, images);
    EXPECT_EQ(b.vehicle_frames, nv);
    EXPECT_EQ(b.infrastructure_frames, ni);
    EXPECT_EQ(b.skipped_frames, 0u);
    EXPECT_EQ(b.missing_images, nv + ni);
    EXPECT_EQ(b.skip_reasons.size(), nv + ni);
    const data::SpdVehicleFrame& v0 = dataset.vehicleFrames()[dataset.sequence(f.sequence_id).vehicle_frames[0]];
    EXPECT_TRUE(someReasonNames(b.skip_reasons, {dataset.resolve("vehicle-side", v0.image_path), "not found"}));
    // Clouds, labels, commands and tf as without images: only the image topics are absent.
    EXPECT_EQ(countTopics(images_bag), expected);
  }
}

TEST(DairV2xBag, SpdImagesAreWrittenAndAMissingOneLeavesOnlyThatImageOut)
{
  auto& f = Fixture::get();
  const fs::path root = f.dir.path() / "spd_one_image_missing";
  fs::remove_all(root);
  fs::copy(f.dir.path() / "spd", root, fs::copy_options::recursive);
  const data::SpdDataset dataset(root.string());
  const data::SpdSequence& seq = dataset.sequence(f.sequence_id);
  const data::SpdVehicleFrame& victim = dataset.vehicleFrames()[seq.vehicle_frames[2]];
  const std::string image = dataset.resolve("vehicle-side", victim.image_path);
  ASSERT_TRUE(fs::remove(image));

  rosglue::BagWriterOptions options;
  options.images = true;
  const std::string bag_path = (f.dir.path() / "spd_one_image_missing.bag").string();
  const rosglue::BagSummary s = rosglue::writeSpdSequenceBag(dataset, f.sequence_id, bag_path, options);
  EXPECT_EQ(s.vehicle_frames, seq.vehicle_frames.size());
  EXPECT_EQ(s.skipped_frames, 0u);
  EXPECT_EQ(s.missing_images, 1u);
  ASSERT_EQ(s.skip_reasons.size(), 1u);
  EXPECT_NE(s.skip_reasons[0].find(image), std::string::npos) << s.skip_reasons[0];
  EXPECT_NE(s.skip_reasons[0].find(victim.frame_id), std::string::npos) << s.skip_reasons[0];
  const auto counts = countTopics(bag_path);
  EXPECT_EQ(counts.at(rosglue::kVehiclePointsTopic), seq.vehicle_frames.size());
  EXPECT_EQ(counts.at(rosglue::kVehicleImageTopic), seq.vehicle_frames.size() - 1);
  EXPECT_EQ(counts.at(rosglue::kInfrastructureImageTopic), seq.infrastructure_frames.size());

  // The images that are there come through at their own stamps in the camera frames.
  rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
  const data::SpdVehicleFrame& v0 = dataset.vehicleFrames()[seq.vehicle_frames[0]];
  for (const rosbag::MessageInstance& m :
       rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kVehicleImageTopic))))
  {
    const auto msg = m.instantiate<sensor_msgs::Image>();
    ASSERT_TRUE(msg);
    EXPECT_EQ(msg->header.frame_id, rosglue::kVehicleCameraFrame);
    EXPECT_EQ(msg->header.stamp, rosglue::timeFromMicroseconds(v0.image_timestamp_us));
    EXPECT_EQ(msg->width, 64u);
    EXPECT_EQ(msg->height, 36u);
    break;
  }
}

TEST(Conversions, PointCloudRoundTripAndBadFields)
{
  data::PointCloud cloud;
  cloud.points = {{1.5f, -2.0f, 0.25f}, {100.0f, 0.0f, -3.0f}};
  cloud.intensity = {0.5f, 255.0f};
  std_msgs::Header header;
  header.frame_id = "infrastructure_lidar";
  sensor_msgs::PointCloud2 msg = rosglue::toPointCloud2(cloud, header);
  EXPECT_EQ(msg.point_step, 16u);
  EXPECT_EQ(msg.data.size(), 32u);
  // Hand-checked layout: the second point's x (100.0f) at byte offset 16.
  float x1 = 0.0f;
  std::memcpy(&x1, msg.data.data() + 16, sizeof(float));
  EXPECT_EQ(x1, 100.0f);
  const data::PointCloud back = rosglue::fromPointCloud2(msg);
  EXPECT_EQ(back.points, cloud.points);
  EXPECT_EQ(back.intensity, cloud.intensity);
  EXPECT_FALSE(back.hasTimestamp());

  msg.fields[1].name = "v";
  try
  {
    rosglue::fromPointCloud2(msg);
    ADD_FAILURE() << "a cloud without y must be rejected";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("fields.y"), std::string::npos) << e.what();
  }
}

TEST(Conversions, TimeAndTransformAndBoxEdges)
{
  const ros::Time t = rosglue::timeFromMicroseconds(1626155123800001);
  EXPECT_EQ(t.sec, 1626155123u);
  EXPECT_EQ(t.nsec, 800001000u);
  EXPECT_EQ(rosglue::microsecondsFromTime(t), 1626155123800001);

  const Eigen::Isometry3d a = pose(3.0, -4.0, 0.7);
  const auto stamped = rosglue::toTransformStamped(a, t, "world", "vehicle_novatel");
  EXPECT_EQ(stamped.header.frame_id, "world");
  EXPECT_EQ(stamped.child_frame_id, "vehicle_novatel");
  EXPECT_DOUBLE_EQ(stamped.transform.translation.x, 3.0);
  EXPECT_NEAR(stamped.transform.rotation.z, std::sin(0.35), 1e-12);
  EXPECT_TRUE(rosglue::fromTransformMsg(stamped.transform).isApprox(a, 1e-12));

  // A 4 x 2 x 1.5 box at yaw 90 deg: its edges span 2 m in x and 4 m in y.
  data::Label label;
  label.type = data::ObjectClass::kPedestrian;
  label.box.center = Eigen::Vector3d(10, 0, 1);
  label.box.l = 4;
  label.box.w = 2;
  label.box.h = 1.5;
  label.box.yaw = M_PI / 2;
  std_msgs::Header header;
  const auto markers = rosglue::toBoxMarkers({label}, header);
  ASSERT_EQ(markers.markers.size(), 4u);
  const auto& edges = markers.markers[2];
  ASSERT_EQ(edges.points.size(), 24u);
  double xmin = 1e9, xmax = -1e9, ymin = 1e9, ymax = -1e9;
  for (const auto& p : edges.points)
  {
    xmin = std::min(xmin, p.x);
    xmax = std::max(xmax, p.x);
    ymin = std::min(ymin, p.y);
    ymax = std::max(ymax, p.y);
  }
  EXPECT_NEAR(xmax - xmin, 2.0, 1e-9);
  EXPECT_NEAR(ymax - ymin, 4.0, 1e-9);
  EXPECT_NEAR(xmin, 9.0, 1e-9);
  EXPECT_EQ(markers.markers[3].text, "Pedestrian");
}

}  // namespace
