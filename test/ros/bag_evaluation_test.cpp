// Plain gtest (no ROS master) of evaluate_bag's library (ros/bag_evaluation.h) and of the typed
// ground truth it reads: a synthetic SPD sequence converted to a bag, recordings of
// trajectories written here whose L2 error is known by construction (the truth itself, the
// truth shifted by 1 m), the agents moved through the bag's tf, and the error paths (no
// trajectory, a truth bag with markers only, an unknown class).
#include "dh_vlm/ros/bag_evaluation.h"

#include "bag_test_util.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/GroundTruthObjects.h>
#include <dh_vlm/Trajectory.h>
#include <gtest/gtest.h>
#include <nav_msgs/Path.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <visualization_msgs/MarkerArray.h>

#include <cmath>
#include <map>
#include <string>

namespace
{
using namespace dh_vlm;
namespace fs = std::filesystem;

struct Fixture
{
  static dh_vlm_test::SequenceBag& get()
  {
    static dh_vlm_test::SequenceBag bag("bag_evaluation_test", 40, false);
    return bag;
  }
};

// A recording with one trajectory per ego future of the truth bag: model waypoints = the truth
// waypoints + offset (the invalid steps at the origin), mode cooperative on even frames, plan
// kinds in a fixed pattern.
long writeRecording(const std::string& truth_path, const std::string& out_path, const Eigen::Vector2d& offset)
{
  rosbag::Bag truth(truth_path, rosbag::bagmode::Read);
  rosbag::Bag rec(out_path, rosbag::bagmode::Write);
  long n = 0;
  for (const rosbag::MessageInstance& m :
       rosbag::View(truth, rosbag::TopicQuery(std::string(rosglue::kGroundTruthEgoFutureTopic))))
  {
    const auto path = m.instantiate<nav_msgs::Path>();
    dh_vlm::Trajectory t;
    t.header = path->header;
    t.dt = 0.5f;
    t.model_waypoints.resize(10);
    for (std::size_t i = 1; i < path->poses.size(); ++i)
    {
      const auto& pose = path->poses[i];
      const int k = static_cast<int>(std::lround((pose.header.stamp - path->header.stamp).toSec() / 0.5));
      t.model_waypoints[k - 1].x = pose.pose.position.x + offset.x();
      t.model_waypoints[k - 1].y = pose.pose.position.y + offset.y();
    }
    t.waypoints = t.model_waypoints;
    t.mode = n % 2 == 0 ? dh_vlm::Trajectory::MODE_COOPERATIVE : dh_vlm::Trajectory::MODE_EGO_ONLY;
    // Every fourth plan from 1 speed-limited, from 3 a braking fallback.
    t.plan_kind = n % 4 == 1   ? dh_vlm::Trajectory::PLAN_SPEED_LIMITED
                  : n % 4 == 3 ? dh_vlm::Trajectory::PLAN_BRAKING_FALLBACK
                               : dh_vlm::Trajectory::PLAN_MODEL;
    t.fallback = t.plan_kind == dh_vlm::Trajectory::PLAN_BRAKING_FALLBACK;
    rec.write("/vehicle/trajectory", m.getTime(), t);
    ++n;
  }
  return n;
}

TEST(BagEvaluation, TruthScoresZeroAndAShiftScoresItsLength)
{
  auto& f = Fixture::get();
  rosglue::BagEvaluationOptions options;
  options.truth_path = f.bag_path;
  options.recording_path = (f.dir.path() / "exact.bag").string();
  const long n = writeRecording(f.bag_path, options.recording_path, Eigen::Vector2d::Zero());
  ASSERT_EQ(n, 40);
  const rosglue::BagEvaluation exact = rosglue::evaluateBag(options);
  EXPECT_EQ(exact.trajectories, n);
  EXPECT_EQ(exact.matched, n);
  EXPECT_EQ(exact.without_truth, 0);
  EXPECT_EQ(exact.cooperative, n / 2);
  EXPECT_EQ(exact.speed_limited, n / 4);
  EXPECT_EQ(exact.fallbacks, n / 4);
  for (double l2 : exact.metrics.l2)
  {
    EXPECT_NEAR(l2, 0.0, 1e-6);
  }
  // Horizons past the sequence have no sample at all: they read 0, not a score.
  EXPECT_EQ(exact.metrics.l2[4], 0.0);

  // Every valid waypoint 0.6 m / 0.8 m off: an L2 of exactly 1 m at each horizon with samples
  // (the 4 s sequence has futures up to 3 s).
  options.recording_path = (f.dir.path() / "shifted.bag").string();
  writeRecording(f.bag_path, options.recording_path, Eigen::Vector2d(0.6, 0.8));
  const rosglue::BagEvaluation shifted = rosglue::evaluateBag(options);
  EXPECT_EQ(shifted.matched, n);
  for (int k = 0; k < 3; ++k)
  {
    EXPECT_NEAR(shifted.metrics.l2[k], 1.0, 1e-6) << "horizon " << k + 1 << " s";
  }
  std::printf("bag_evaluation: %ld trajectories, L2 exact %.3g m, shifted %.3f m\n", n, exact.metrics.l2_avg,
              shifted.metrics.l2_avg);
}

TEST(BagEvaluation, AgentsComeFromTheTypedListMovedThroughTf)
{
  auto& f = Fixture::get();
  const rosglue::BagTruth truth = rosglue::readBagTruth(f.bag_path);
  ASSERT_EQ(truth.futures.size(), 40u);
  ASSERT_EQ(truth.objects.size(), 40u);
  // At the first sweep, step k's agents are the objects of the sweep nearest t0 + 0.5 k, moved
  // from that sweep's vehicle_lidar into the first's: recompute one box by hand from the tf.
  const rosglue::TruthFuture& first = truth.futures.begin()->second;
  const auto agents = rosglue::futureAgents(truth, first.stamp, first.frame, 0.1);
  const ros::Time t2 = first.stamp + ros::Duration(1.0);
  const rosglue::GroundTruthFrame* at2 = nullptr;
  for (const rosglue::GroundTruthFrame& o : truth.objects)
  {
    if (at2 == nullptr || std::abs((o.stamp - t2).toSec()) < std::abs((at2->stamp - t2).toSec()))
    {
      at2 = &o;
    }
  }
  ASSERT_NE(at2, nullptr);
  ASSERT_EQ(agents[1].valid, 1);
  ASSERT_EQ(agents[1].agents.size(), at2->agents.size());
  ASSERT_FALSE(at2->agents.empty());
  const Eigen::Isometry3d to_first = rosglue::fromTransformMsg(
      truth.tf->lookupTransform(first.frame, first.stamp, at2->frame, at2->stamp, rosglue::kWorldFrame).transform);
  const Eigen::Vector3d expected = to_first * at2->agents[0].box.center;
  EXPECT_LT((agents[1].agents[0].box.center - expected).norm(), 1e-9);
  EXPECT_EQ(agents[1].agents[0].type, at2->agents[0].type);
  EXPECT_EQ(agents[1].agents[0].track_id, at2->agents[0].track_id);
  // Past the sequence end no objects message lies within the tolerance.
  const rosglue::TruthFuture& last = truth.futures.rbegin()->second;
  const auto late = rosglue::futureAgents(truth, last.stamp, last.frame, 0.1);
  EXPECT_EQ(late[9].valid, 0);
}

TEST(BagEvaluation, ErrorsNameTheFileAndTopic)
{
  auto& f = Fixture::get();
  rosglue::BagEvaluationOptions options;
  options.truth_path = f.bag_path;
  options.recording_path = (f.dir.path() / "empty.bag").string();
  {
    rosbag::Bag empty(options.recording_path, rosbag::bagmode::Write);
    std_msgs::Header h;
    empty.write("/other", ros::Time(1.0), h);
  }
  try
  {
    rosglue::evaluateBag(options);
    ADD_FAILURE() << "a recording without trajectories must fail";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("/vehicle/trajectory"), std::string::npos) << e.what();
  }

  // A truth bag with the markers but not the typed list (converted before it existed).
  const std::string old_truth = (f.dir.path() / "markers_only.bag").string();
  {
    rosbag::Bag in(f.bag_path, rosbag::bagmode::Read);
    rosbag::Bag out(old_truth, rosbag::bagmode::Write);
    for (const rosbag::MessageInstance& m : rosbag::View(in))
    {
      if (m.getTopic() != rosglue::kGroundTruthObjectListTopic)
      {
        out.write(m.getTopic(), m.getTime(), m);
      }
    }
  }
  try
  {
    rosglue::readBagTruth(old_truth);
    ADD_FAILURE() << "a truth bag without the typed ground truth must fail";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find(rosglue::kGroundTruthObjectListTopic), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(old_truth), std::string::npos) << e.what();
  }

  // An object whose class is not a DAIR-V2X class is named, never turned into Unknown.
  const std::string bad_truth = (f.dir.path() / "bad_class.bag").string();
  {
    rosbag::Bag in(f.bag_path, rosbag::bagmode::Read);
    rosbag::Bag out(bad_truth, rosbag::bagmode::Write);
    bool changed = false;
    for (const rosbag::MessageInstance& m : rosbag::View(in))
    {
      auto list = m.instantiate<dh_vlm::GroundTruthObjects>();
      if (list && !changed && !list->objects.empty())
      {
        dh_vlm::GroundTruthObjects copy = *list;
        copy.objects[0].class_name = "Spaceship";
        out.write(m.getTopic(), m.getTime(), copy);
        changed = true;
        continue;
      }
      out.write(m.getTopic(), m.getTime(), m);
    }
    ASSERT_TRUE(changed);
  }
  try
  {
    rosglue::readBagTruth(bad_truth);
    ADD_FAILURE() << "an unknown class must fail";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("objects[0].class_name"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Spaceship"), std::string::npos) << e.what();
  }
}

TEST(GroundTruthConversions, RoundTripAndSeenBy)
{
  data::Label car;
  car.type = data::ObjectClass::kCar;
  car.type_name = "car";  // the casing of real files is kept
  car.track_id = "12";
  car.box.center = Eigen::Vector3d(1.5, -2.0, 0.8);
  car.box.l = 4.2;
  car.box.w = 1.9;
  car.box.h = 1.5;
  car.box.yaw = 0.3;
  data::Label cone = car;
  cone.type = data::ObjectClass::kTrafficCone;
  cone.type_name = "";
  cone.track_id = "";
  std::vector<data::Label> labels = {car, cone};
  std_msgs::Header header;
  header.frame_id = "vehicle_lidar";
  header.stamp = ros::Time(100.5);

  const auto msg = rosglue::toGroundTruthObjectsMsg(labels, header, rosglue::LabelSet::kVehicle);
  ASSERT_EQ(msg.objects.size(), 2u);
  EXPECT_EQ(msg.labels, dh_vlm::GroundTruthObjects::LABELS_VEHICLE);
  EXPECT_EQ(msg.objects[0].class_name, "car");
  EXPECT_EQ(msg.objects[1].class_name, "TrafficCone");
  EXPECT_EQ(msg.objects[0].seen_by, dh_vlm::GroundTruthObject::SEEN_BY_VEHICLE);
  const auto back = rosglue::fromGroundTruthObjectsMsg(msg);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].type, data::ObjectClass::kCar);
  EXPECT_EQ(back[0].track_id, "12");
  EXPECT_EQ(back[0].box.center, car.box.center);
  EXPECT_EQ(back[0].box.l, 4.2);
  EXPECT_EQ(back[0].box.yaw, 0.3);
  EXPECT_EQ(back[1].type, data::ObjectClass::kTrafficCone);

  // Cooperative labels: from_side decides.
  const std::map<std::string, std::uint8_t> sides = {{"veh", 1}, {"inf", 2}, {"coop", 3}, {"", 0}};
  for (const auto& [side, bits] : sides)
  {
    data::Label l = car;
    l.has_cooperative = !side.empty();
    l.cooperative.from_side = side;
    EXPECT_EQ(rosglue::labelSeenBy(l, rosglue::LabelSet::kCooperative), bits) << side;
  }
  EXPECT_EQ(rosglue::labelSeenBy(car, rosglue::LabelSet::kInfrastructure), 2);

  // Bad input is named.
  auto bad = msg;
  bad.objects[1].length = std::nan("");
  EXPECT_THROW(rosglue::fromGroundTruthObjectsMsg(bad), Error);
  bad = msg;
  bad.objects[1].seen_by = 7;
  try
  {
    rosglue::fromGroundTruthObjectsMsg(bad);
    ADD_FAILURE() << "seen_by 7 must fail";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("objects[1].seen_by"), std::string::npos) << e.what();
  }
  labels[0].box.center.x() = std::numeric_limits<double>::infinity();
  EXPECT_THROW(rosglue::toGroundTruthObjectsMsg(labels, header, rosglue::LabelSet::kVehicle), Error);
}

}  // namespace
