// rostest of the DAIR-V2X -> rosbag conversion, the part that needs a ROS master: converts a
// synthetic SPD sequence (sim::synthesizeSpd) with the library behind dairv2x_to_bag, plays
// the bag with rosbag's own player (as `rosbag play --clock` does, /use_sim_time set by the
// .test file) and checks what live subscribers and a tf2_ros listener receive, /tf_static
// and the map topics included (latched). What needs no master (counts, tf lookups and contents
// read back through the rosbag API, skipped frames, roots without images) is the plain gtest
// dairv2x_bag_test.
#include "bag_test_util.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/dairv2x_bag.h"
#include "dh_vlm/ros/names.h"

#include <gtest/gtest.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_listener.h>
#include <topic_tools/shape_shifter.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace
{
namespace fs = std::filesystem;
using namespace dh_vlm;
using dh_vlm_test::countTopics;
using dh_vlm_test::expectSameTransform;

// Enough frames for several cooperative pairs and a few seconds of playback at rate 4.
constexpr int kFrames = 20;

// The synthetic data set and its bag, written once for all tests of this process.
struct Fixture
{
  static dh_vlm_test::SequenceBag& get()
  {
    static dh_vlm_test::SequenceBag bag("dairv2x_bag_node", kFrames, false);
    return bag;
  }
};

std::int64_t vehicleTime(const data::SpdDataset& ds, const data::SpdCooperativePair& pair)
{
  return ds.vehicleFrame(pair.vehicle_frame).pointcloud_timestamp_us;
}
std::int64_t infraTime(const data::SpdDataset& ds, const data::SpdCooperativePair& pair)
{
  return ds.infrastructureFrame(pair.infrastructure_frame).pointcloud_timestamp_us;
}

// Live playback through rosbag's player on simulated time.
TEST(DairV2xBag, PlaybackDeliversEveryMessageAndTheTfTree)
{
  auto& f = Fixture::get();
  ros::NodeHandle nh;
  ASSERT_TRUE(ros::Time::isSimTime()) << "the .test file sets /use_sim_time";

  // Every topic the bag holds gets a subscriber: rosbag's --wait-for-subscribers waits for one
  // on each of them, so a topic added to the converter and missing here would stall playback.
  const auto expected = countTopics(f.bag_path);
  std::mutex mutex;
  std::map<std::string, std::size_t> received;
  std::vector<ros::Subscriber> subscribers;
  for (const auto& [name, count] : expected)
  {
    (void)count;
    subscribers.push_back(
        nh.subscribe<topic_tools::ShapeShifter>(name, 1000,
                                                [&mutex, &received, name](const topic_tools::ShapeShifter::ConstPtr&)
                                                {
                                                  std::lock_guard<std::mutex> lock(mutex);
                                                  ++received[name];
                                                }));
  }
  // The topics this test is about must be among them.
  for (const char* topic :
       {rosglue::kVehiclePointsTopic, rosglue::kInfrastructurePointsTopic, rosglue::kVehicleCommandTopic,
        rosglue::kGroundTruthObjectsTopic, rosglue::kGroundTruthEgoFutureTopic, rosglue::kTfTopic,
        rosglue::kTfStaticTopic, rosglue::kMapTopic, rosglue::kMapMarkersTopic})
  {
    EXPECT_EQ(expected.count(topic), 1u) << topic << " is not in the bag";
  }
  tf2_ros::Buffer buffer(ros::Duration(60.0));
  tf2_ros::TransformListener listener(buffer);
  ros::AsyncSpinner spinner(2);
  spinner.start();

  // The real `rosbag play`, as play_dairv2x.launch starts it (in-process rosbag::Player would
  // call ros::shutdown() on this node when it ends). `timeout` bounds it well inside the
  // .test file's limit: a player that never starts must fail this test, not outlive it and
  // hold ctest's output pipe open.
  const std::string command = "timeout --kill-after=5 30 rosbag play --quiet --clock --rate=4 --delay=0.5 "
                              "--wait-for-subscribers '" +
                              f.bag_path + "' __name:=dairv2x_bag_player";
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  // Let the last messages arrive.
  const ros::WallTime deadline = ros::WallTime::now() + ros::WallDuration(5.0);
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
