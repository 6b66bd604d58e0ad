// rostest of the perception and fusion nodelets (perception_fusion.test starts
// launch/perception.launch: both sides' dh_vlm/Perception and dh_vlm/QueryFusion in their two
// managers). This node converts a synthetic SPD sequence (sim::synthesizeSpd) to a bag with the
// library behind dairv2x_to_bag, subscribes only the fused queries (the lazy chain must wake the
// rest), plays the bag with `rosbag play --clock` and checks that fused queries come out at the
// infrastructure rate, in vehicle_lidar at vehicle stamps, with lanes from the bag's /map, and
// with agents that only the roadside sees (source INFRASTRUCTURE near a cooperative label with
// from_side "inf"). Then the start-up errors (a missing or invalid required parameter makes the
// nodelet refuse to load) and the missing-tf path of the fusion wrapper (counted, no output).
#include "bag_test_util.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"
#include "dh_vlm/ros/query_fusion_ros.h"

#include <dh_vlm/DrivingCommand.h>
#include <dh_vlm/PerceptionQueries.h>
#include <gtest/gtest.h>
#include <nodelet/loader.h>
#include <ros/ros.h>
#include <xmlrpcpp/XmlRpcValue.h>

#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <vector>

namespace
{
using namespace dh_vlm;

// Frames of the synthetic sequence: enough for tracks to confirm (3 hits) and for several
// cooperative pairs; playback at kRate leaves each side 1 / (10 kRate) s per sweep on a loaded
// host.
constexpr int kFrames = 30;
constexpr double kRate = 0.5;

struct Fixture
{
  static dh_vlm_test::SequenceBag& get()
  {
    static dh_vlm_test::SequenceBag bag("perception_fusion_node", kFrames, false);
    return bag;
  }
};

// Whether `topic` has a subscriber anywhere in the graph (master's system state).
bool hasSubscriber(const std::string& topic)
{
  XmlRpc::XmlRpcValue args, result, payload;
  args[0] = ros::this_node::getName();
  if (!ros::master::execute("getSystemState", args, result, payload, true))
  {
    return false;
  }
  XmlRpc::XmlRpcValue& subscribers = payload[1];
  for (int i = 0; i < subscribers.size(); ++i)
  {
    if (static_cast<std::string>(subscribers[i][0]) == topic && subscribers[i][1].size() > 0)
    {
      return true;
    }
  }
  return false;
}

bool waitFor(const std::function<bool()>& condition, double seconds)
{
  const ros::WallTime deadline = ros::WallTime::now() + ros::WallDuration(seconds);
  while (ros::WallTime::now() < deadline)
  {
    if (condition())
    {
      return true;
    }
    ros::WallDuration(0.05).sleep();
  }
  return condition();
}

TEST(PerceptionFusion, FusedQueriesAtInfrastructureRateWithRoadsideOnlyAgents)
{
  auto& f = Fixture::get();
  ros::NodeHandle nh;
  ASSERT_TRUE(ros::Time::isSimTime());
  // Nothing subscribes the clouds before anyone wants an output (lazy).
  EXPECT_FALSE(hasSubscriber(rosglue::kVehiclePointsTopic));
  EXPECT_FALSE(hasSubscriber(rosglue::kInfrastructurePointsTopic));

  std::mutex mutex;
  std::vector<dh_vlm::PerceptionQueries::ConstPtr> fused;
  ros::Subscriber sub = nh.subscribe<dh_vlm::PerceptionQueries>(rosglue::kFusedQueriesTopic, 1000,
                                                                [&](const dh_vlm::PerceptionQueries::ConstPtr& msg)
                                                                {
                                                                  std::lock_guard<std::mutex> lock(mutex);
                                                                  fused.push_back(msg);
                                                                });
  ros::AsyncSpinner spinner(2);
  spinner.start();
  // The fused subscriber wakes QueryFusion, whose input subscribers wake both Perceptions.
  ASSERT_TRUE(waitFor([]() { return hasSubscriber(rosglue::kInfrastructurePointsTopic); }, 20.0));
  ASSERT_TRUE(waitFor([]() { return hasSubscriber(rosglue::kVehiclePointsTopic); }, 20.0));

  const std::string command = "rosbag play --quiet --clock --rate=" + std::to_string(kRate) + " --delay=0.5 '" +
                              f.bag_path + "' __name:=perception_fusion_player";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  const data::SpdSequence& seq = f.dataset->sequence(f.sequence_id);
  const std::size_t ni = seq.infrastructure_frames.size();
  // The last sweeps are still being processed when the player ends.
  waitFor(
      [&]()
      {
        std::lock_guard<std::mutex> lock(mutex);
        return fused.size() >= ni;
      },
      5.0);
  spinner.stop();
  std::lock_guard<std::mutex> lock(mutex);

  // One output per infrastructure sweep (the first few may wait for the ego's tf; none come at
  // a rate of their own).
  EXPECT_LE(fused.size(), ni);
  EXPECT_GE(fused.size(), ni * 8 / 10) << "fused " << fused.size() << " of " << ni << " infrastructure sweeps";

  // Vehicle frames by stamp: the fused frame is vehicle_lidar at a vehicle sweep time.
  std::map<ros::Time, const data::SpdVehicleFrame*> vehicle_by_stamp;
  for (std::size_t i : seq.vehicle_frames)
  {
    const data::SpdVehicleFrame& frame = f.dataset->vehicleFrames()[i];
    vehicle_by_stamp[rosglue::timeFromMicroseconds(frame.pointcloud_timestamp_us)] = &frame;
  }
  // The ego's speed at each vehicle sweep, as the bag's driving command carries it (from the
  // data set's poses, independent of the nodelets).
  std::map<ros::Time, double> ego_speed;
  {
    rosbag::Bag bag(f.bag_path, rosbag::bagmode::Read);
    for (const rosbag::MessageInstance& m :
         rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kVehicleCommandTopic))))
    {
      const auto command = m.instantiate<dh_vlm::DrivingCommand>();
      ASSERT_TRUE(command);
      ego_speed[command->header.stamp] = command->ego_speed;
    }
  }
  std::size_t infrastructure_only = 0;
  std::size_t speed_mismatches = 0;
  std::size_t with_lanes = 0;
  std::size_t roadside_only_labels = 0;
  std::size_t roadside_only_found = 0;
  std::size_t complemented = 0;
  std::size_t matched = 0;
  ros::Time previous;
  for (const auto& msg : fused)
  {
    EXPECT_EQ(msg->header.frame_id, rosglue::kVehicleLidarFrame);
    EXPECT_EQ(msg->source, dh_vlm::PerceptionQueries::SOURCE_FUSED);
    EXPECT_EQ(msg->agent_feature_dim, 68u);
    EXPECT_EQ(msg->lane_feature_dim, 32u);
    EXPECT_EQ(msg->boxes_stamp, msg->header.stamp);  // fusion_time: vehicle
    EXPECT_GE(msg->header.stamp, previous);
    previous = msg->header.stamp;
    ASSERT_NO_THROW(rosglue::fromPerceptionQueriesMsg(*msg));
    with_lanes += msg->lanes.empty() ? 0 : 1;
    const auto frame = vehicle_by_stamp.find(msg->header.stamp);
    if (frame == vehicle_by_stamp.end())
    {
      // No vehicle queries yet: infrastructure-only output at the roadside stamp.
      ++infrastructure_only;
      continue;
    }
    // The ego's velocity that the vehicle's agent velocities are relative to came along.
    const double speed = std::hypot(msg->sensor_velocity.x, msg->sensor_velocity.y);
    if (std::abs(speed - ego_speed.at(msg->header.stamp)) > 0.5)
    {
      ++speed_mismatches;
    }
    for (const auto& a : msg->agents)
    {
      complemented += a.source == dh_vlm::AgentQuery::SOURCE_INFRASTRUCTURE ? 1 : 0;
      matched += a.source == dh_vlm::AgentQuery::SOURCE_FUSED ? 1 : 0;
    }
    const data::SpdCooperativePair* pair = f.dataset->pairOfVehicleFrame(frame->second->frame_id);
    if (pair == nullptr)
    {
      continue;
    }
    // Cooperative labels are in vehicle_lidar at the vehicle time, the fused frame.
    for (const data::Label& label : f.dataset->loadCooperativeLabels(*pair))
    {
      if (label.cooperative.from_side != "inf")
      {
        continue;
      }
      ++roadside_only_labels;
      for (const auto& a : msg->agents)
      {
        const double d = std::hypot(a.center.x - label.box.center.x(), a.center.y - label.box.center.y());
        if (a.source == dh_vlm::AgentQuery::SOURCE_INFRASTRUCTURE && d < 2.0)
        {
          ++roadside_only_found;
          break;
        }
      }
    }
  }
  // Only before the first vehicle queries arrive.
  EXPECT_LE(infrastructure_only, 2u);
  // The first vehicle sweep has no previous pose (zero velocity).
  EXPECT_LE(speed_mismatches, 1u);
  // The bag's latched /map reached both Perceptions.
  EXPECT_GE(with_lanes, fused.size() * 8 / 10);
  EXPECT_GT(complemented, 0u);
  // Both sides see the cars near the ego: some pairs must match (a wrong transform matches none).
  EXPECT_GT(matched, 0u);
  ASSERT_GT(roadside_only_labels, 0u) << "the synthetic sequence has agents only the roadside sees";
  // Tracks need a few hits and the detector does not find every roadside-only agent (48-58 %
  // of them on this sequence when written); what matters here is that they come through the
  // fusion, in the right place, as INFRASTRUCTURE: at least a quarter of them.
  EXPECT_GE(4 * roadside_only_found, roadside_only_labels)
      << roadside_only_found << " of " << roadside_only_labels
      << " roadside-only labels matched by a complemented agent within 2 m";
  std::printf(
      "[ perception_fusion ] %zu fused messages for %zu infrastructure sweeps; %zu complemented, %zu fused "
      "agents; %zu of %zu roadside-only labels matched within 2 m\n",
      fused.size(), ni, complemented, matched, roadside_only_found, roadside_only_labels);
}

// Copies every parameter of `from` (a namespace) to `to`.
void copyParams(const std::string& from, const std::string& to)
{
  XmlRpc::XmlRpcValue value;
  ASSERT_TRUE(ros::param::get(from, value)) << from;
  ros::param::set(to, value);
}

TEST(PerceptionFusion, MissingOrInvalidRequiredParameterRefusesToLoad)
{
  nodelet::Loader loader(false);
  const nodelet::M_string remappings;
  const nodelet::V_string argv;
  // No parameters at all: `side` is missing.
  EXPECT_FALSE(loader.load("/bad_perception", "dh_vlm/Perception", remappings, argv));
  // A complete set loads (so the refusals below are about the parameter, not the plugin).
  copyParams("/perception_vehicle", "/good_perception");
  EXPECT_TRUE(loader.load("/good_perception", "dh_vlm/Perception", remappings, argv));
  copyParams("/perception_vehicle", "/no_topic_perception");
  ros::param::del("/no_topic_perception/input_topic");
  EXPECT_FALSE(loader.load("/no_topic_perception", "dh_vlm/Perception", remappings, argv));
  copyParams("/perception_vehicle", "/bad_side_perception");
  ros::param::set("/bad_side_perception/side", std::string("sideways"));
  EXPECT_FALSE(loader.load("/bad_side_perception", "dh_vlm/Perception", remappings, argv));
  copyParams("/perception_vehicle", "/bad_map_perception");
  ros::param::set("/bad_map_perception/map_source", std::string("file"));
  ros::param::set("/bad_map_perception/map_file", std::string("/nonexistent/maps/x.json"));
  EXPECT_FALSE(loader.load("/bad_map_perception", "dh_vlm/Perception", remappings, argv));

  // The map from a file (maps/{location}.json) instead of the topic.
  auto& f = Fixture::get();
  const std::string map_file =
      (f.dir.path() / "spd" / "maps" / (f.dataset->sequence(f.sequence_id).intersection_loc + ".json")).string();
  copyParams("/perception_infrastructure", "/file_map_perception");
  ros::param::set("/file_map_perception/map_source", std::string("file"));
  ros::param::set("/file_map_perception/map_file", map_file);
  EXPECT_TRUE(loader.load("/file_map_perception", "dh_vlm/Perception", remappings, argv)) << map_file;

  copyParams("/query_fusion", "/good_fusion");
  EXPECT_TRUE(loader.load("/good_fusion", "dh_vlm/QueryFusion", remappings, argv));
  copyParams("/query_fusion", "/bad_fusion");
  ros::param::set("/bad_fusion/fusion_time", std::string("later"));
  EXPECT_FALSE(loader.load("/bad_fusion", "dh_vlm/QueryFusion", remappings, argv));
  copyParams("/query_fusion", "/no_frame_fusion");
  ros::param::del("/no_frame_fusion/fixed_frame");
  EXPECT_FALSE(loader.load("/no_frame_fusion", "dh_vlm/QueryFusion", remappings, argv));
  const auto loaded = loader.listLoadedNodelets();
  EXPECT_EQ(std::set<std::string>(loaded.begin(), loaded.end()),
            (std::set<std::string>{"/good_perception", "/file_map_perception", "/good_fusion"}));
}

TEST(PerceptionFusion, MissingTransformIsCountedAndNeverFused)
{
  copyParams("/query_fusion", "/fusion_no_tf");
  ros::NodeHandle nh;
  ros::NodeHandle pnh("/fusion_no_tf");
  rosglue::QueryFusionRos fusion(nh, pnh);
  int outputs = 0;
  ros::Subscriber out = nh.subscribe<dh_vlm::PerceptionQueries>(
      "/fusion_no_tf/fused_queries", 10, [&](const dh_vlm::PerceptionQueries::ConstPtr&) { ++outputs; });
  ros::Publisher in = nh.advertise<dh_vlm::PerceptionQueries>("/fusion_no_tf/infrastructure_queries", 100);
  ros::AsyncSpinner spinner(2);
  spinner.start();
  ASSERT_TRUE(waitFor([&]() { return in.getNumSubscribers() > 0; }, 10.0)) << "the fused subscriber wakes the inputs";
  int queue_size = 0;
  ASSERT_TRUE(pnh.getParam("queue_size", queue_size));
  const int sent = queue_size + 5;
  for (int i = 0; i < sent; ++i)
  {
    dh_vlm::PerceptionQueries msg;
    msg.header.frame_id = "nowhere_lidar";  // no such frame in tf
    msg.header.stamp = ros::Time(100.0 + 0.1 * i);
    msg.agent_feature_dim = 32;
    msg.lane_feature_dim = 32;
    in.publish(msg);
    // Spaced so that the subscription's own queue (queue_size) does not drop them first.
    ros::WallDuration(0.02).sleep();
  }
  // Each message pushed out of the tf filter's queue is counted; none is fused.
  EXPECT_TRUE(waitFor([&]() { return fusion.counters().missing_tf >= sent - queue_size; }, 10.0))
      << fusion.counters().missing_tf;
  EXPECT_EQ(fusion.counters().published, 0);
  EXPECT_EQ(outputs, 0);
  spinner.stop();
}

}  // namespace

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "perception_fusion_test");
  ros::NodeHandle nh;
  return RUN_ALL_TESTS();
}
