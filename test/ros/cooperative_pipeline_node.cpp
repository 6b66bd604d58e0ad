// rostest of the cooperative nodelets (cooperative_pipeline.test). The node writes a random
// infrastructure model and an ego model that names it (fingerprint, layers), loads
// dh_vlm/InfraVlm, dh_vlm/EgoVlm and dh_vlm/Planner in-process with the parameters of
// config/cooperative.yaml, and stands between the V2X channel and the ego: it relays
// /vehicle/v2x/guidance to the ego's input except in a window of source stamps, where it drops
// the genuine guidance and sends forged (tag altered) and replayed (an earlier accepted message)
// guidance instead. Then it plays a generated bag and checks:
//   - EgoVlm and Planner idle (lazy) until the trajectory has a subscriber, then connected;
//   - no trajectory for the first vehicle sweep (its ego speed is unknown: the first-sweep
//     rule, counted as ego_state_unknown), one for every later sweep that the EgoVlm did not
//     drop as busy (counted), each in vehicle_lidar at a sweep stamp: every sweep accounted for;
//   - guidance exactly on the infrastructure sweeps that dataset::scheduledGuidance schedules,
//     sequence numbers increasing from 1, every scheduled sweep either sent or counted skipped;
//   - cooperative frames before the window, ego-only (stale) frames inside it once the last
//     genuine guidance is older than max_guidance_age, cooperative again after it;
//   - the forged and replayed guidance rejected and counted (the EgoVlm's /diagnostics), never
//     used (no cooperative frame whose guidance sequence was only forged);
//   - a missing required parameter makes each nodelet refuse to load.
// Every wait is on a condition with a deadline, and a wait that times out fails the test.
#include "bag_test_util.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/PerceptionQueries.h>
#include <dh_vlm/Trajectory.h>
#include <diagnostic_msgs/DiagnosticArray.h>
#include <gtest/gtest.h>
#include <nodelet/loader.h>
#include <ros/package.h>
#include <ros/ros.h>
#include <rosgraph_msgs/Clock.h>

#include <atomic>
#include <cstdlib>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

namespace
{
using namespace dh_vlm;

constexpr int kFrames = 60;
constexpr double kRate = 0.5;
constexpr int kRatio = 5;
// Genuine guidance with a source stamp in [start + kCutFrom, start + kCutTo) is withheld.
constexpr double kCutFrom = 2.0;
constexpr double kCutTo = 3.5;

struct Models
{
  dh_vlm_test::TempDir dir{"cooperative_models"};
  std::string infra, ego;
  Models()
  {
    const std::string cfg = ros::package::getPath("dh_vlm") + "/config/models/";
    auto infra_model = model::newInfraModel(model::loadDhVlmConfig(cfg + "dhvlm-infra-tiny.yaml"), "", 11);
    auto ego_model = model::newEgoModel(model::loadDhVlmConfig(cfg + "dhvlm-ego-tiny.yaml"), "", 12);
    ego_model->setGuidanceSource(infra_model->fingerprint(), infra_model->config().hla.layers);
    infra = (dir.path() / "infra").string();
    ego = (dir.path() / "ego").string();
    model::saveModelFolder(*infra_model, infra);
    model::saveModelFolder(*ego_model, ego);
  }
};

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

// The latest /diagnostics entry of one wrapper (status name "<node>: <name>").
struct Diagnostics
{
  bool seen = false;
  std::string message;
  std::map<std::string, double> values;
  double at(const std::string& key) const
  {
    const auto it = values.find(key);
    return it == values.end() ? 0.0 : it->second;
  }
};

// After the bag, nothing drives the simulated clock and the 1 Hz diagnostics timers stop: this
// keeps /clock going on from the last bag time while the test waits for final counts.
class ClockPump
{
public:
  explicit ClockPump(ros::NodeHandle& nh) : pub_(nh.advertise<rosgraph_msgs::Clock>("/clock", 10)) {}
  ~ClockPump()
  {
    stop();
  }
  void start()
  {
    thread_ = std::thread(
        [this]()
        {
          ros::Time t = ros::Time::now();
          while (running_ && ros::ok())
          {
            t += ros::Duration(0.05);
            rosgraph_msgs::Clock c;
            c.clock = t;
            pub_.publish(c);
            ros::WallDuration(0.05).sleep();
          }
        });
  }
  void stop()
  {
    running_ = false;
    if (thread_.joinable())
    {
      thread_.join();
    }
  }

private:
  ros::Publisher pub_;
  std::atomic<bool> running_{true};
  std::thread thread_;
};

void copyParams(const std::string& from, const std::string& to)
{
  XmlRpc::XmlRpcValue value;
  ASSERT_TRUE(ros::param::get(from, value)) << from;
  ros::param::set(to, value);
}

TEST(CooperativePipeline, PlansAtTheVehicleRateFallsBackWithoutGuidanceAndRejectsForgeries)
{
  Models models;
  dh_vlm_test::SequenceBag bag("cooperative_pipeline_node", kFrames, false);
  const data::SpdSequence& seq = bag.dataset->sequence(bag.sequence_id);
  std::vector<ros::Time> vehicle_stamps, infra_stamps;
  for (std::size_t i : seq.vehicle_frames)
  {
    vehicle_stamps.push_back(rosglue::timeFromMicroseconds(bag.dataset->vehicleFrames()[i].pointcloud_timestamp_us));
  }
  for (std::size_t i : seq.infrastructure_frames)
  {
    infra_stamps.push_back(
        rosglue::timeFromMicroseconds(bag.dataset->infrastructureFrames()[i].pointcloud_timestamp_us));
  }
  std::sort(vehicle_stamps.begin(), vehicle_stamps.end());
  std::sort(infra_stamps.begin(), infra_stamps.end());
  const ros::Time start = vehicle_stamps.front();
  const ros::Time cut_from = start + ros::Duration(kCutFrom);
  const ros::Time cut_to = start + ros::Duration(kCutTo);

  ros::NodeHandle nh;
  ros::param::set("/infra_vlm/model", models.infra);
  ros::param::set("/infra_vlm/ratio", kRatio);
  ros::param::set("/ego_vlm/model", models.ego);
  ros::param::set("/planner/model", models.ego);

  std::mutex mutex;
  std::vector<dh_vlm::Trajectory::ConstPtr> trajectories;
  std::vector<dh_vlm::LatentGuidance::ConstPtr> guidance;   // as sent by InfraVlm
  std::vector<std::pair<ros::Time, bool>> vehicle_queries;  // stamp, sensor_velocity_known
  std::map<std::string, Diagnostics> diagnostics;           // by wrapper: EgoVlm, Planner, InfraVlm
  std::set<uint32_t> withheld;                              // sequence numbers whose genuine message was cut
  long forged_sent = 0, replayed_sent = 0;
  dh_vlm::LatentGuidance::ConstPtr first_accepted;
  const auto locked = [&](const std::function<bool()>& condition)
  {
    return [&mutex, condition]()
    {
      std::lock_guard<std::mutex> lock(mutex);
      return condition();
    };
  };
  ros::Publisher to_ego = nh.advertise<dh_vlm::LatentGuidance>("/test/ego_guidance", 10);
  ros::Subscriber sent = nh.subscribe<dh_vlm::LatentGuidance>(rosglue::kGuidanceTopic, 100,
                                                              [&](const dh_vlm::LatentGuidance::ConstPtr& m)
                                                              {
                                                                std::lock_guard<std::mutex> lock(mutex);
                                                                guidance.push_back(m);
                                                              });
  ros::Subscriber queries =
      nh.subscribe<dh_vlm::PerceptionQueries>(rosglue::kVehicleQueriesTopic, 1000,
                                              [&](const dh_vlm::PerceptionQueries::ConstPtr& m)
                                              {
                                                std::lock_guard<std::mutex> lock(mutex);
                                                vehicle_queries.emplace_back(m->header.stamp, m->sensor_velocity_known);
                                              });
  ros::Subscriber relay =
      nh.subscribe<dh_vlm::LatentGuidance>(rosglue::kVehicleGuidanceTopic, 100,
                                           [&](const dh_vlm::LatentGuidance::ConstPtr& m)
                                           {
                                             std::lock_guard<std::mutex> lock(mutex);
                                             if (m->source_stamp >= cut_from && m->source_stamp < cut_to)
                                             {
                                               withheld.insert(m->sequence);
                                               auto forged = boost::make_shared<dh_vlm::LatentGuidance>(*m);
                                               forged->auth_tag[0] ^= 0x01;
                                               to_ego.publish(forged);
                                               ++forged_sent;
                                               if (first_accepted)
                                               {
                                                 to_ego.publish(first_accepted);
                                                 ++replayed_sent;
                                               }
                                               return;
                                             }
                                             if (!first_accepted)
                                             {
                                               first_accepted = m;
                                             }
                                             to_ego.publish(m);
                                           });
  ros::Subscriber diag =
      nh.subscribe<diagnostic_msgs::DiagnosticArray>("/diagnostics", 100,
                                                     [&](const diagnostic_msgs::DiagnosticArray::ConstPtr& m)
                                                     {
                                                       std::lock_guard<std::mutex> lock(mutex);
                                                       for (const auto& s : m->status)
                                                       {
                                                         for (const char* name : {"EgoVlm", "Planner", "InfraVlm"})
                                                         {
                                                           if (s.name.find(name) == std::string::npos)
                                                           {
                                                             continue;
                                                           }
                                                           Diagnostics& d = diagnostics[name];
                                                           d.seen = true;
                                                           d.message = s.message;
                                                           for (const auto& kv : s.values)
                                                           {
                                                             d.values[kv.key] = std::atof(kv.value.c_str());
                                                           }
                                                         }
                                                       }
                                                     });
  ros::AsyncSpinner spinner(4);
  spinner.start();
  ClockPump clock(nh);

  nodelet::Loader loader(false);
  const nodelet::V_string argv;
  ASSERT_TRUE(loader.load("/infra_vlm", "dh_vlm/InfraVlm",
                          {{"/infra_vlm/fused_queries", rosglue::kFusedQueriesTopic},
                           {"/infra_vlm/infrastructure_queries", rosglue::kInfrastructureQueriesTopic},
                           {"/infra_vlm/command", rosglue::kVehicleCommandTopic},
                           {"/infra_vlm/guidance", rosglue::kGuidanceTopic}},
                          argv));
  ASSERT_TRUE(loader.load("/ego_vlm", "dh_vlm/EgoVlm",
                          {{"/ego_vlm/queries", rosglue::kVehicleQueriesTopic},
                           {"/ego_vlm/command", rosglue::kVehicleCommandTopic},
                           {"/ego_vlm/guidance", "/test/ego_guidance"},
                           {"/ego_vlm/planning_latent", "/test/planning_latent"}},
                          argv));
  ASSERT_TRUE(loader.load("/planner", "dh_vlm/Planner",
                          {{"/planner/planning_latent", "/test/planning_latent"},
                           {"/planner/queries", rosglue::kVehicleQueriesTopic},
                           {"/planner/trajectory", "/test/trajectory"}},
                          argv));
  ASSERT_TRUE(waitFor([&]() { return to_ego.getNumSubscribers() > 0; }, 20.0)) << "EgoVlm never subscribed guidance";

  // Lazy: nobody watches the planner yet, so it and the EgoVlm say they are idle (the clock
  // does not run before the bag: the pump drives the diagnostics timers meanwhile).
  clock.start();
  const auto idle = [&](const char* name)
  { return diagnostics[name].seen && diagnostics[name].message.rfind("idle", 0) == 0; };
  ASSERT_TRUE(waitFor(locked([&]() { return idle("EgoVlm") && idle("Planner"); }), 20.0))
      << "EgoVlm / Planner not idle without subscribers: '" << diagnostics["EgoVlm"].message << "', '"
      << diagnostics["Planner"].message << "'";
  ros::Subscriber traj = nh.subscribe<dh_vlm::Trajectory>("/test/trajectory", 1000,
                                                          [&](const dh_vlm::Trajectory::ConstPtr& m)
                                                          {
                                                            std::lock_guard<std::mutex> lock(mutex);
                                                            trajectories.push_back(m);
                                                          });
  ASSERT_TRUE(waitFor(locked([&]() { return !idle("EgoVlm") && !idle("Planner"); }), 20.0))
      << "EgoVlm / Planner still idle with a trajectory subscriber";
  clock.stop();

  const std::string command = "rosbag play --quiet --clock --rate=" + std::to_string(kRate) + " --delay=1 '" +
                              bag.bag_path + "' __name:=cooperative_pipeline_player";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  ClockPump after(nh);
  after.start();
  // Every vehicle sweep accounted for: published, dropped (worker busy), not planned (ego speed
  // unknown), bad, or failed; every latent planned; every trajectory received; every scheduled
  // infrastructure sweep sent or skipped for a counted reason.
  const auto settled = [&]()
  {
    const Diagnostics& e = diagnostics["EgoVlm"];
    const Diagnostics& p = diagnostics["Planner"];
    const Diagnostics& i = diagnostics["InfraVlm"];
    const double received = e.at("queries received");
    return !vehicle_queries.empty() && received == static_cast<double>(vehicle_queries.size()) &&
           e.at("published") + e.at("dropped (worker busy)") + e.at("not planned: ego_state_unknown") +
                   e.at("bad messages") + e.at("model errors") ==
               received &&
           p.at("planned") + p.at("bad messages") == e.at("published") &&
           static_cast<double>(trajectories.size()) == p.at("planned") &&
           i.at("scheduled sweeps") == i.at("guidance published") + i.at("dropped (worker busy)") + i.at("missing tf") +
                                           i.at("bad messages") + i.at("model errors") &&
           static_cast<double>(guidance.size()) == i.at("guidance published");
  };
  const bool all_accounted = waitFor(locked(settled), 30.0);
  after.stop();
  spinner.stop();
  std::lock_guard<std::mutex> lock(mutex);
  const Diagnostics& ego = diagnostics["EgoVlm"];
  const Diagnostics& planner = diagnostics["Planner"];
  const Diagnostics& infra = diagnostics["InfraVlm"];
  ASSERT_TRUE(all_accounted) << vehicle_queries.size() << " vehicle queries; EgoVlm received "
                             << ego.at("queries received") << ", published " << ego.at("published") << ", dropped "
                             << ego.at("dropped (worker busy)") << ", not planned "
                             << ego.at("not planned: ego_state_unknown") << ", bad " << ego.at("bad messages")
                             << ", errors " << ego.at("model errors") << "; Planner planned " << planner.at("planned")
                             << ", bad " << planner.at("bad messages") << "; " << trajectories.size()
                             << " trajectories; InfraVlm scheduled " << infra.at("scheduled sweeps") << ", published "
                             << infra.at("guidance published") << "; " << guidance.size() << " guidance received";

  // The first-sweep rule: the stream's first sweep (ego speed unknown) has no trajectory; every
  // later sweep has one unless the EgoVlm dropped it as busy (counted above).
  ASSERT_GE(vehicle_queries.size(), vehicle_stamps.size() / 2) << "perception published too few vehicle queries";
  EXPECT_FALSE(vehicle_queries.front().second) << "the first vehicle sweep claims a known ego speed";
  long unknown = 0;
  std::set<ros::Time> planned_stamps;
  for (const auto& t : trajectories)
  {
    planned_stamps.insert(t->header.stamp);
  }
  for (const auto& [stamp, known] : vehicle_queries)
  {
    unknown += !known;
    if (!known)
    {
      EXPECT_FALSE(planned_stamps.count(stamp)) << "sweep " << stamp << " planned without the ego's speed";
    }
  }
  EXPECT_EQ(unknown, 1);
  EXPECT_EQ(ego.at("not planned: ego_state_unknown"), static_cast<double>(unknown));
  EXPECT_EQ(ego.at("bad messages"), 0.0);
  EXPECT_EQ(ego.at("model errors"), 0.0);
  EXPECT_EQ(planner.at("bad messages"), 0.0);
  EXPECT_EQ(static_cast<double>(trajectories.size()),
            static_cast<double>(vehicle_queries.size() - unknown) - ego.at("dropped (worker busy)"));

  const std::set<ros::Time> vehicle_set(vehicle_stamps.begin(), vehicle_stamps.end());
  for (const auto& t : trajectories)
  {
    EXPECT_EQ(t->header.frame_id, rosglue::kVehicleLidarFrame);
    EXPECT_TRUE(vehicle_set.count(t->header.stamp)) << t->header.stamp;
    EXPECT_EQ(t->waypoints.size(), 10u);
    EXPECT_EQ(t->model_waypoints.size(), 10u);
    EXPECT_FLOAT_EQ(t->dt, 0.5f);
    if (t->mode == dh_vlm::Trajectory::MODE_COOPERATIVE)
    {
      EXPECT_GE(t->guidance_age, 0.0f);
      EXPECT_LE(t->guidance_age, 0.5f + 1e-4f);
      EXPECT_FALSE(withheld.count(t->guidance_sequence))
          << "frame " << t->header.stamp << " used forged guidance " << t->guidance_sequence;
    }
    else
    {
      EXPECT_LT(t->guidance_age, 0.0f);
    }
  }

  // Guidance on the sweeps the data set's rule schedules (dataset::scheduledGuidance: the slot of
  // a sample on sweep i is i itself exactly when i is scheduled).
  ASSERT_GE(guidance.size(), 3u);
  dataset::SequenceInfo sequence;
  for (const ros::Time& t : infra_stamps)
  {
    sequence.infrastructure_frames.push_back(dataset::InfraFrameRef{"", t.toSec()});
  }
  std::set<ros::Time> scheduled;
  for (std::size_t i = 0; i < infra_stamps.size(); ++i)
  {
    dataset::Sample sample;
    sample.infrastructure_frame_index = static_cast<int>(i);
    if (dataset::scheduledGuidance(sample, sequence, kRatio).infrastructure_frame_index == static_cast<int>(i))
    {
      scheduled.insert(infra_stamps[i]);
    }
  }
  uint32_t previous = 0;
  for (const auto& g : guidance)
  {
    EXPECT_TRUE(scheduled.count(g->source_stamp)) << "guidance " << g->sequence << " from an unscheduled sweep";
    EXPECT_EQ(g->sequence, previous + 1);
    previous = g->sequence;
  }

  // Mode switching: cooperative before the cut, ego-only inside it once stale, back after it.
  int coop_before = 0, coop_inside = 0, ego_inside = 0, coop_after = 0;
  const ros::Time stale_from = cut_from + ros::Duration(0.5 + 0.05);
  for (const auto& t : trajectories)
  {
    const bool coop = t->mode == dh_vlm::Trajectory::MODE_COOPERATIVE;
    if (t->header.stamp < cut_from)
    {
      coop_before += coop;
    }
    else if (t->header.stamp >= stale_from && t->header.stamp < cut_to)
    {
      coop_inside += coop;
      ego_inside += !coop;
    }
    else if (t->header.stamp >= cut_to + ros::Duration(0.5))
    {
      coop_after += coop;
    }
  }
  EXPECT_GT(coop_before, 0);
  EXPECT_EQ(coop_inside, 0);
  EXPECT_GT(ego_inside, 0);
  EXPECT_GT(coop_after, 0);

  // The forgeries and replays were rejected and counted.
  EXPECT_GT(forged_sent, 0);
  EXPECT_GE(ego.at("guidance rejected: bad_tag"), static_cast<double>(forged_sent));
  if (replayed_sent > 0)
  {
    EXPECT_GE(ego.at("guidance rejected: replayed") + ego.at("guidance rejected: stale_source"),
              static_cast<double>(replayed_sent));
  }
  std::printf(
      "[ cooperative_pipeline ] %zu vehicle queries (%ld without ego speed), %zu trajectories, %.0f dropped busy; "
      "%zu guidance for %zu scheduled sweeps (%.0f skipped); cooperative before/inside/after the cut %d/%d/%d "
      "(ego-only inside %d); %ld forged, %ld replayed\n",
      vehicle_queries.size(), unknown, trajectories.size(), ego.at("dropped (worker busy)"), guidance.size(),
      scheduled.size(), infra.at("scheduled sweeps") - infra.at("guidance published"), coop_before, coop_inside,
      coop_after, ego_inside, forged_sent, replayed_sent);
}

TEST(CooperativePipeline, MissingRequiredParameterRefusesToLoad)
{
  Models models;
  nodelet::Loader loader(false);
  const nodelet::M_string remappings;
  const nodelet::V_string argv;
  for (const std::string name : {"infra_vlm", "ego_vlm", "planner"})
  {
    const std::string type = name == "infra_vlm" ? "dh_vlm/InfraVlm"
                             : name == "ego_vlm" ? "dh_vlm/EgoVlm"
                                                 : "dh_vlm/Planner";
    const std::string model = name == "infra_vlm" ? models.infra : models.ego;
    copyParams("/" + name, "/good_" + name);
    ros::param::set("/good_" + name + "/model", model);
    EXPECT_TRUE(loader.load("/good_" + name, type, remappings, argv)) << name;
    copyParams("/" + name, "/missing_" + name);
    ros::param::set("/missing_" + name + "/model", model);
    ros::param::del("/missing_" + name + "/queue_size");
    EXPECT_FALSE(loader.load("/missing_" + name, type, remappings, argv)) << name << " without queue_size";
    copyParams("/" + name, "/no_model_" + name);
    ros::param::set("/no_model_" + name + "/model", std::string("/nonexistent/model"));
    EXPECT_FALSE(loader.load("/no_model_" + name, type, remappings, argv)) << name << " with a missing model folder";
  }
  copyParams("/ego_vlm", "/no_key_ego_vlm");
  ros::param::set("/no_key_ego_vlm/model", models.ego);
  ros::param::del("/no_key_ego_vlm/guidance_key_file");
  EXPECT_FALSE(loader.load("/no_key_ego_vlm", "dh_vlm/EgoVlm", remappings, argv));
  loader.clear();
}

}  // namespace

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "cooperative_pipeline_node");
  ros::NodeHandle nh;
  return RUN_ALL_TESTS();
}
