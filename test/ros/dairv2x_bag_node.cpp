// rostest of the DAIR-V2X -> rosbag conversion: writes the hand-built SPD example, converts it
// with the library behind dairv2x_to_bag, then
//  1. reads the bag back (rosbag API + tf2 BufferCore) and checks per-topic counts, the tf
//     lookup vehicle_lidar <- infrastructure_lidar at every cooperative pair against the core
//     alignment function (SPD devkit convention), and message contents against the data set;
//  2. plays it with rosbag's own player (as `rosbag play --clock` does, /use_sim_time set by
//     the .test file) and checks what live subscribers and a tf2_ros listener receive.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/example_sequence.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/dairv2x_bag.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/DrivingCommand.h>
#include <gtest/gtest.h>
#include <nav_msgs/Path.h>
#include <ros/ros.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <sensor_msgs/PointCloud2.h>
#include <tf2/buffer_core.h>
#include <tf2_msgs/TFMessage.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>
#include <topic_tools/shape_shifter.h>
#include <visualization_msgs/MarkerArray.h>

#include <Eigen/Geometry>

#include <unistd.h>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <string>

namespace
{
namespace fs = std::filesystem;
using namespace dh_vlm;

constexpr int kFrames = 40;

// Rotation angle (rad) and translation distance (m) between two transforms.
void expectSameTransform(const Eigen::Isometry3d& expected, const Eigen::Isometry3d& actual, double tol_m,
                         double tol_rad, const std::string& what)
{
  const Eigen::Isometry3d d = expected.inverse() * actual;
  EXPECT_LT(d.translation().norm(), tol_m) << what << "\nexpected\n"
                                           << expected.matrix() << "\nactual\n"
                                           << actual.matrix();
  EXPECT_LT(Eigen::AngleAxisd(d.rotation()).angle(), tol_rad) << what;
}

// The example data set and its bag, written once for all tests of this process.
class Fixture
{
public:
  static Fixture& get()
  {
    static Fixture fixture;
    return fixture;
  }

  fs::path dir;
  std::string sequence_id;
  std::unique_ptr<data::SpdDataset> dataset;
  std::string bag_path;
  rosglue::BagSummary summary;

private:
  Fixture()
  {
    dir = fs::temp_directory_path() / ("dh_vlm_dairv2x_bag_test_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    sequence_id = data::writeExampleSpd((dir / "spd").string(), kFrames);
    dataset = std::make_unique<data::SpdDataset>((dir / "spd").string());
    bag_path = (dir / "example.bag").string();
    rosglue::BagWriterOptions options;
    summary = rosglue::writeSpdSequenceBag(*dataset, sequence_id, bag_path, options);
  }
  ~Fixture()
  {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

std::map<std::string, std::size_t> countTopics(const std::string& bag_path)
{
  rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
  rosbag::View view(bag);
  std::map<std::string, std::size_t> counts;
  for (const rosbag::MessageInstance& m : view)
  {
    ++counts[m.getTopic()];
  }
  return counts;
}

// Fills a tf2 buffer from the bag's /tf and /tf_static, as a tf2_ros listener would.
void fillBuffer(const std::string& bag_path, tf2::BufferCore& buffer)
{
  rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
  rosbag::View view(bag, rosbag::TopicQuery(std::vector<std::string>{rosglue::kTfTopic, rosglue::kTfStaticTopic}));
  for (const rosbag::MessageInstance& m : view)
  {
    const auto msg = m.instantiate<tf2_msgs::TFMessage>();
    ASSERT_TRUE(msg != nullptr);
    const bool is_static = m.getTopic() == rosglue::kTfStaticTopic;
    for (const auto& t : msg->transforms)
    {
      buffer.setTransform(t, "bag", is_static);
    }
  }
}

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
  Fixture& f = Fixture::get();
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
      {rosglue::kGroundTruthEgoFutureTopic, nv},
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
  EXPECT_EQ(f.summary.skipped_frames, 0u);
  EXPECT_EQ(f.summary.file_bytes, fs::file_size(f.bag_path));
}

TEST(DairV2xBag, TfLookupEqualsDevkitCorrectedTransformAtEveryPair)
{
  Fixture& f = Fixture::get();
  tf2::BufferCore buffer(ros::Duration(3600.0));
  fillBuffer(f.bag_path, buffer);
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  ASSERT_FALSE(seq.cooperative_pairs.empty());

  // A single world-frame correction (rotated once with the ego's first heading) would only be
  // right while the ego keeps that heading; the example turns, so the per-frame treatment is
  // exercised: check that some pair really needs it.
  const data::SpdCooperativePair& first_pair = f.dataset->cooperativePairs()[seq.cooperative_pairs.front()];
  const Eigen::Matrix3d first_rotation =
      f.dataset->loadVehicleCalib(f.dataset->vehicleFrame(first_pair.vehicle_frame)).lidarToWorld().rotation();
  double largest_static_error = 0.0;

  for (std::size_t index : seq.cooperative_pairs)
  {
    const data::SpdCooperativePair& pair = f.dataset->cooperativePairs()[index];
    const Eigen::Isometry3d expected = f.dataset->infraToVehicleLidar(pair);  // core alignment
    const ros::Time tv = rosglue::timeFromMicroseconds(vehicleTime(*f.dataset, pair));
    const ros::Time ti = rosglue::timeFromMicroseconds(infraTime(*f.dataset, pair));
    // Time travel: target at the vehicle sweep time, source at the infrastructure sweep time.
    const auto stamped = buffer.lookupTransform(rosglue::kVehicleLidarFrame, tv, rosglue::kInfrastructureLidarFrame, ti,
                                                rosglue::kWorldFrame);
    expectSameTransform(expected, rosglue::fromTransformMsg(stamped.transform), 1e-6, 1e-8,
                        "pair " + pair.vehicle_frame + "/" + pair.infrastructure_frame);
    if (f.summary.infrastructure_pose_static)
    {
      // Same result at a single time when infrastructure_lidar is static.
      const auto same_time =
          buffer.lookupTransform(rosglue::kVehicleLidarFrame, rosglue::kInfrastructureLidarFrame, tv);
      expectSameTransform(expected, rosglue::fromTransformMsg(same_time.transform), 1e-6, 1e-8,
                          "pair " + pair.vehicle_frame + " at the vehicle time");
    }

    const data::VehicleCalib calib = f.dataset->loadVehicleCalib(f.dataset->vehicleFrame(pair.vehicle_frame));
    const Eigen::Vector3d d(pair.system_error_offset.delta_x, pair.system_error_offset.delta_y, 0.0);
    const Eigen::Vector3d static_world_shift = first_rotation * d;
    const Eigen::Vector3d true_world_shift = calib.lidarToWorld().rotation() * d;
    largest_static_error = std::max(largest_static_error, (static_world_shift - true_world_shift).norm());
  }
  EXPECT_GT(largest_static_error, 1e-3) << "the example should turn, so that a static correction would be wrong";
}

TEST(DairV2xBag, MessagesCarryTheDataSetContent)
{
  Fixture& f = Fixture::get();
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

TEST(DairV2xBag, MissingFramesAreSkippedAndCountedOrNamed)
{
  Fixture& f = Fixture::get();
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  // Truncate one vehicle point cloud after the data set was read: the writer hits it.
  const fs::path broken = f.dir / "broken";
  fs::remove_all(broken);
  fs::copy(f.dir / "spd", broken, fs::copy_options::recursive);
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
// nonzero offsets, side data_info.json files with the timestamps.
fs::path writeDairV2xC(const fs::path& root)
{
  fs::remove_all(root);
  writeText(root / "cooperative/data_info.json", R"([
    {"infrastructure_pointcloud_path": "infrastructure-side/velodyne/000009.pcd",
     "vehicle_pointcloud_path": "vehicle-side/velodyne/015344.pcd",
     "cooperative_label_path": "cooperative/label_world/015344.json",
     "system_error_offset": {"delta_x": 0.5, "delta_y": -0.25}},
    {"infrastructure_pointcloud_path": "infrastructure-side/velodyne/000020.pcd",
     "vehicle_pointcloud_path": "vehicle-side/velodyne/015300.pcd",
     "cooperative_label_path": "cooperative/label_world/015300.json",
     "system_error_offset": {"delta_x": -0.3, "delta_y": 0.7}}
  ])");
  // 015300 is recorded before 015344: the bag must come out in vehicle-time order.
  writeText(root / "vehicle-side/data_info.json", R"([
    {"frame_id": "015344", "pointcloud_timestamp": "1626155200100000", "image_timestamp": "1626155200090000"},
    {"frame_id": "015300", "pointcloud_timestamp": "1626155100100000", "image_timestamp": "1626155100090000"}])");
  writeText(root / "infrastructure-side/data_info.json", R"([
    {"frame_id": "000009", "pointcloud_timestamp": "1626155200130000", "image_timestamp": "1626155200120000"},
    {"frame_id": "000020", "pointcloud_timestamp": "1626155100160000", "image_timestamp": "1626155100150000"}])");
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
  }
  for (const std::string f : {"000009", "000020"})
  {
    data::writePcd((root / ("infrastructure-side/velodyne/" + f + ".pcd")).string(), i,
                   data::PcdLayout::kInfrastructure);
    data::writeTransform((root / ("infrastructure-side/calib/virtuallidar_to_world/" + f + ".json")).string(),
                         f == "000009" ? pose(35.0, 25.0, 2.0) : pose(-40.0, 0.0, 0.3));
  }
  return root;
}

TEST(DairV2xBag, DairV2xCFramesInTimeOrderWithWorldFrameOffset)
{
  Fixture& f = Fixture::get();
  const fs::path root = writeDairV2xC(f.dir / "dair_v2x_c");
  const data::DairV2xCDataset dataset(root.string());
  ASSERT_EQ(dataset.frames().size(), 2u);
  const std::string bag_path = (f.dir / "c.bag").string();
  const rosglue::BagSummary s = rosglue::writeDairV2xCBag(dataset, bag_path, rosglue::BagWriterOptions());
  EXPECT_EQ(s.cooperative_frames, 2u);
  const std::map<std::string, std::size_t> expected = {{rosglue::kVehiclePointsTopic, 2},
                                                       {rosglue::kInfrastructurePointsTopic, 2},
                                                       {rosglue::kTfTopic, 4},
                                                       {rosglue::kGroundTruthObjectsTopic, 2}};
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

  // A frame without a timestamp record is named (file and frame), or skipped on request.
  writeText(root / "infrastructure-side/data_info.json",
            R"([{"frame_id": "000009", "pointcloud_timestamp": "1626155200130000"}])");
  try
  {
    rosglue::writeDairV2xCBag(dataset, bag_path, rosglue::BagWriterOptions());
    ADD_FAILURE() << "a frame without timestamps must fail";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("infrastructure-side/data_info.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("000020"), std::string::npos) << e.what();
  }
  rosglue::BagWriterOptions lenient;
  lenient.skip_missing = true;
  const rosglue::BagSummary skipped = rosglue::writeDairV2xCBag(dataset, bag_path, lenient);
  EXPECT_EQ(skipped.skipped_frames, 1u);
  EXPECT_EQ(skipped.cooperative_frames, 1u);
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

// Live playback through rosbag's player on simulated time.
TEST(DairV2xBag, PlaybackDeliversEveryMessageAndTheTfTree)
{
  Fixture& f = Fixture::get();
  ros::NodeHandle nh;
  ASSERT_TRUE(ros::Time::isSimTime()) << "the .test file sets /use_sim_time";

  std::mutex mutex;
  std::map<std::string, std::size_t> received;
  std::vector<ros::Subscriber> subscribers;
  for (const char* topic : {rosglue::kVehiclePointsTopic, rosglue::kInfrastructurePointsTopic,
                            rosglue::kVehicleCommandTopic, rosglue::kGroundTruthObjectsTopic,
                            rosglue::kGroundTruthEgoFutureTopic, rosglue::kTfTopic, rosglue::kTfStaticTopic})
  {
    const std::string name = topic;
    subscribers.push_back(
        nh.subscribe<topic_tools::ShapeShifter>(name, 1000,
                                                [&mutex, &received, name](const topic_tools::ShapeShifter::ConstPtr&)
                                                {
                                                  std::lock_guard<std::mutex> lock(mutex);
                                                  ++received[name];
                                                }));
  }
  tf2_ros::Buffer buffer(ros::Duration(60.0));
  tf2_ros::TransformListener listener(buffer);
  ros::AsyncSpinner spinner(2);
  spinner.start();

  // The real `rosbag play`, as play_dairv2x.launch starts it (in-process rosbag::Player would
  // call ros::shutdown() on this node when it ends).
  const std::string command = "rosbag play --quiet --clock --rate=4 --delay=0.5 --wait-for-subscribers '" + f.bag_path +
                              "' __name:=dairv2x_bag_player";
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  // Let the last messages arrive.
  const ros::WallTime deadline = ros::WallTime::now() + ros::WallDuration(5.0);
  const auto expected = countTopics(f.bag_path);
  while (ros::WallTime::now() < deadline)
  {
    {
      std::lock_guard<std::mutex> lock(mutex);
      if (received == expected)
      {
        break;
      }
    }
    ros::WallDuration(0.05).sleep();
  }
  {
    std::lock_guard<std::mutex> lock(mutex);
    EXPECT_EQ(received, expected);
  }
  // The simulated clock followed the bag.
  EXPECT_GE(ros::Time::now(), f.summary.end - ros::Duration(0.5));

  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  for (std::size_t index : seq.cooperative_pairs)
  {
    const data::SpdCooperativePair& pair = f.dataset->cooperativePairs()[index];
    const ros::Time tv = rosglue::timeFromMicroseconds(vehicleTime(*f.dataset, pair));
    const ros::Time ti = rosglue::timeFromMicroseconds(infraTime(*f.dataset, pair));
    geometry_msgs::TransformStamped t;
    ASSERT_NO_THROW(t = buffer.lookupTransform(rosglue::kVehicleLidarFrame, tv, rosglue::kInfrastructureLidarFrame, ti,
                                               rosglue::kWorldFrame))
        << "pair " << pair.vehicle_frame;
    expectSameTransform(f.dataset->infraToVehicleLidar(pair), rosglue::fromTransformMsg(t.transform), 1e-6, 1e-8,
                        "live pair " + pair.vehicle_frame);
  }
  spinner.stop();
}

}  // namespace

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "dairv2x_bag_test");
  ros::NodeHandle nh;  // keeps the node alive across the tests
  return RUN_ALL_TESTS();
}
