// evaluate_bag: open-loop planning metrics of trajectories recorded off the ROS pipeline
// (dh_vlm/Trajectory on /vehicle/trajectory) against the ground truth of the converted bag
// they were planned on (dairv2x_to_bag output), with dataset::PlanningMetrics (L2 at 1..5 s,
// collision rate in both protocols), plus what the recording says about the run: frames
// planned, share cooperative, safety fallbacks, guidance rate and bits per second on the wire.
//
// Ground truth from the converted bag:
//   - the ego future: /ground_truth/ego_future (nav_msgs/Path in vehicle_lidar at the sweep
//     stamp; pose k at stamp + 0.5 k s, invalid steps left out, the origin first);
//   - the agents at t + 0.5 k: the /ground_truth/objects message (MarkerArray: "boxes" CUBEs and
//     "labels" texts "Class #track") nearest to that time within --tolerance, its boxes moved
//     into vehicle_lidar at t through the bag's /tf and /tf_static (world); a step without such
//     a message has no valid agents (not counted for collisions), as dataset::FutureAgents.
// A trajectory is matched to the sweep with the same stamp (to the microsecond).
//
//   rosrun dh_vlm evaluate_bag --bag RECORDED --truth CONVERTED [--waypoints model|driven] [--json]
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/types.h"
#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/Trajectory.h>
#include <nav_msgs/Path.h>
#include <ros/serialization.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <tf2/buffer_core.h>
#include <tf2/exceptions.h>
#include <tf2_msgs/TFMessage.h>
#include <visualization_msgs/MarkerArray.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <string>
#include <vector>

namespace
{
using dh_vlm::Error;
namespace dataset = dh_vlm::dataset;
namespace rosglue = dh_vlm::rosglue;

constexpr const char* kTrajectoryTopic = "/vehicle/trajectory";

struct ObjectsFrame
{
  ros::Time stamp;
  std::string frame;
  std::vector<dataset::GtAgent> agents;  // in `frame` at `stamp`
};

std::vector<dataset::GtAgent> agentsOf(const visualization_msgs::MarkerArray& msg)
{
  std::map<int, dataset::GtAgent> by_id;
  std::map<int, std::string> labels;
  for (const auto& m : msg.markers)
  {
    if (m.ns == "boxes" && m.type == visualization_msgs::Marker::CUBE)
    {
      dataset::GtAgent a;
      a.box.center = Eigen::Vector3d(m.pose.position.x, m.pose.position.y, m.pose.position.z);
      a.box.l = m.scale.x;
      a.box.w = m.scale.y;
      a.box.h = m.scale.z;
      const auto& q = m.pose.orientation;
      a.box.yaw = std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
      by_id[m.id] = a;
    }
    else if (m.ns == "labels")
    {
      labels[m.id] = m.text;
    }
  }
  std::vector<dataset::GtAgent> out;
  for (auto& [id, a] : by_id)
  {
    const std::string text = labels.count(id) ? labels[id] : "";
    const std::size_t hash = text.find(" #");
    const std::string name = hash == std::string::npos ? text : text.substr(0, hash);
    a.track_id = hash == std::string::npos ? "" : text.substr(hash + 2);
    try
    {
      a.type = dh_vlm::data::parseObjectClass(name);
    }
    catch (const Error&)
    {
      a.type = dh_vlm::data::ObjectClass::kUnknown;
    }
    out.push_back(a);
  }
  return out;
}

Eigen::Isometry3d lookup(const tf2::BufferCore& tf, const std::string& target, const ros::Time& target_time,
                         const std::string& source, const ros::Time& source_time)
{
  return rosglue::fromTransformMsg(
      tf.lookupTransform(target, target_time, source, source_time, rosglue::kWorldFrame).transform);
}

}  // namespace

int main(int argc, char** argv)
{
  CLI::App app{
      "Open-loop planning metrics of trajectories recorded off the cooperative pipeline against the "
      "converted bag's ground truth",
      "evaluate_bag"};
  dh_vlm::tools::configureApp(app);
  std::string bag_path, truth_path, waypoints = "model";
  double tolerance = 0.1;
  bool json = false;
  app.add_option("--bag", bag_path, "bag recorded off the pipeline (/vehicle/trajectory, optionally /v2x/guidance)")
      ->required();
  app.add_option("--truth", truth_path, "the converted bag it was played from (dairv2x_to_bag)")->required();
  app.add_option("--waypoints", waypoints,
                 "score the planner head's waypoints (model) or the driven ones after the "
                 "safety check (driven)")
      ->check(CLI::IsMember({"model", "driven"}));
  app.add_option("--tolerance", tolerance, "max time between a future step and its ground-truth objects (s)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--json", json, "one JSON line instead of the table");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *code;
  }
  try
  {
    // ---- ground truth
    rosbag::Bag truth;
    try
    {
      truth.open(truth_path, rosbag::bagmode::Read);
    }
    catch (const rosbag::BagException& e)
    {
      throw Error(truth_path, "", std::string("cannot open: ") + e.what());
    }
    rosbag::View all(truth);
    const ros::Duration span = all.getEndTime() - all.getBeginTime();
    tf2::BufferCore tf(span + ros::Duration(60.0));
    std::map<int64_t, nav_msgs::Path> futures;  // by stamp (us)
    std::vector<ObjectsFrame> objects;
    for (const rosbag::MessageInstance& m : all)
    {
      if (m.getTopic() == rosglue::kTfTopic || m.getTopic() == rosglue::kTfStaticTopic)
      {
        const bool is_static = m.getTopic() == rosglue::kTfStaticTopic;
        if (auto t = m.instantiate<tf2_msgs::TFMessage>())
        {
          for (const auto& ts : t->transforms)
          {
            tf.setTransform(ts, "bag", is_static);
          }
        }
      }
      else if (m.getTopic() == rosglue::kGroundTruthEgoFutureTopic)
      {
        if (auto p = m.instantiate<nav_msgs::Path>())
        {
          futures[rosglue::microsecondsFromTime(p->header.stamp)] = *p;
        }
      }
      else if (m.getTopic() == rosglue::kGroundTruthObjectsTopic)
      {
        if (auto o = m.instantiate<visualization_msgs::MarkerArray>())
        {
          if (!o->markers.empty())
          {
            objects.push_back({o->markers.front().header.stamp, o->markers.front().header.frame_id, agentsOf(*o)});
          }
        }
      }
    }
    if (futures.empty())
    {
      throw Error(truth_path, rosglue::kGroundTruthEgoFutureTopic, "no ground-truth ego future in the bag");
    }
    std::sort(objects.begin(), objects.end(), [](const auto& a, const auto& b) { return a.stamp < b.stamp; });

    // ---- recording
    rosbag::Bag rec;
    try
    {
      rec.open(bag_path, rosbag::bagmode::Read);
    }
    catch (const rosbag::BagException& e)
    {
      throw Error(bag_path, "", std::string("cannot open: ") + e.what());
    }
    dataset::PlanningMetrics metrics;
    long trajectories = 0, matched = 0, cooperative = 0, fallbacks = 0, no_truth = 0;
    std::vector<double> guidance_ages;
    std::map<std::string, std::pair<long, double>> guidance_bytes;  // topic -> (messages, bytes)
    ros::Time g_first, g_last;
    for (const rosbag::MessageInstance& m : rosbag::View(rec))
    {
      if (auto g = m.instantiate<dh_vlm::LatentGuidance>())
      {
        auto& [n, bytes] = guidance_bytes[m.getTopic()];
        ++n;
        bytes += static_cast<double>(ros::serialization::serializationLength(*g));
        continue;
      }
      if (m.getTopic() != kTrajectoryTopic)
      {
        continue;
      }
      const auto t = m.instantiate<dh_vlm::Trajectory>();
      if (!t)
      {
        continue;
      }
      ++trajectories;
      if (t->mode == dh_vlm::Trajectory::MODE_COOPERATIVE)
      {
        ++cooperative;
        guidance_ages.push_back(t->guidance_age);
      }
      if (t->fallback)
      {
        ++fallbacks;
      }
      const auto it = futures.find(rosglue::microsecondsFromTime(t->header.stamp));
      if (it == futures.end())
      {
        ++no_truth;
        continue;
      }
      const nav_msgs::Path& path = it->second;
      const ros::Time t0 = path.header.stamp;
      dh_vlm::data::EgoFuture truth_future;
      truth_future.xy.assign(dataset::kFutureSteps, Eigen::Vector2d::Zero());
      truth_future.yaw.assign(dataset::kFutureSteps, 0.0);
      truth_future.valid.assign(dataset::kFutureSteps, 0);
      for (const auto& pose : path.poses)
      {
        const int k = static_cast<int>(std::lround((pose.header.stamp - t0).toSec() / dataset::kStepSeconds));
        if (k < 1 || k > dataset::kFutureSteps)
        {
          continue;
        }
        truth_future.xy[k - 1] = Eigen::Vector2d(pose.pose.position.x, pose.pose.position.y);
        truth_future.yaw[k - 1] = 2.0 * std::atan2(pose.pose.orientation.z, pose.pose.orientation.w);
        truth_future.valid[k - 1] = 1;
      }
      std::array<dataset::FutureAgents, dataset::kFutureSteps> future_agents;
      for (int k = 1; k <= dataset::kFutureSteps; ++k)
      {
        const ros::Time tk = t0 + ros::Duration(k * dataset::kStepSeconds);
        const ObjectsFrame* best = nullptr;
        double best_gap = tolerance;
        for (const ObjectsFrame& o : objects)
        {
          const double gap = std::abs((o.stamp - tk).toSec());
          if (gap <= best_gap)
          {
            best_gap = gap;
            best = &o;
          }
        }
        if (best == nullptr)
        {
          continue;
        }
        Eigen::Isometry3d to_now;
        try
        {
          to_now = lookup(tf, path.header.frame_id, t0, best->frame, best->stamp);
        }
        catch (const tf2::TransformException&)
        {
          continue;
        }
        dataset::FutureAgents& fa = future_agents[k - 1];
        fa.valid = 1;
        for (dataset::GtAgent a : best->agents)
        {
          a.box.center = to_now * a.box.center;
          const Eigen::Vector3d x = to_now.linear() * Eigen::Vector3d(std::cos(a.box.yaw), std::sin(a.box.yaw), 0.0);
          a.box.yaw = std::atan2(x.y(), x.x());
          fa.agents.push_back(a);
        }
      }
      const auto& pts = waypoints == "model" ? t->model_waypoints : t->waypoints;
      std::vector<Eigen::Vector2d> planned;
      for (const auto& p : pts)
      {
        planned.emplace_back(p.x, p.y);
      }
      metrics.add("", truth_future, future_agents, planned);
      ++matched;
    }
    if (trajectories == 0)
    {
      throw Error(bag_path, kTrajectoryTopic, "no trajectory recorded");
    }
    const double duration = (rosbag::View(rec).getEndTime() - rosbag::View(rec).getBeginTime()).toSec();
    const dataset::MetricsRow row = metrics.overall();
    nlohmann::json j;
    j["trajectories"] = trajectories;
    j["matched"] = matched;
    j["without_truth"] = no_truth;
    j["truth_frames"] = futures.size();
    j["cooperative_share"] = static_cast<double>(cooperative) / static_cast<double>(trajectories);
    j["fallbacks"] = fallbacks;
    j["waypoints"] = waypoints;
    j["l2_m"] = row.l2;
    j["l2_avg_m"] = row.l2_avg;
    for (int p = 0; p < dataset::kNumProtocols; ++p)
    {
      const char* name = dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p));
      j[std::string("collision_") + name] = row.collision[p];
      j[std::string("collision_avg_") + name] = row.collision_avg[p];
    }
    j["recording_s"] = duration;
    for (const auto& [topic, nb] : guidance_bytes)
    {
      j["guidance"][topic] = {{"messages", nb.first},
                              {"mean_bytes", nb.second / static_cast<double>(nb.first)},
                              {"rate_hz", duration > 0 ? nb.first / duration : 0.0},
                              {"bits_per_second", duration > 0 ? 8.0 * nb.second / duration : 0.0}};
    }
    if (json)
    {
      std::cout << j.dump() << "\n";
      return 0;
    }
    std::printf(
        "evaluate_bag: %ld trajectories, %ld matched to ground truth (%zu truth frames), %.0f %% cooperative, "
        "%ld safety fallbacks; scoring the %s waypoints\n",
        trajectories, matched, futures.size(), 100.0 * j["cooperative_share"].get<double>(), fallbacks,
        waypoints.c_str());
    std::printf("  L2 (m)           1s %.3f  2s %.3f  3s %.3f  4s %.3f  5s %.3f  avg %.3f\n", row.l2[0], row.l2[1],
                row.l2[2], row.l2[3], row.l2[4], row.l2_avg);
    for (int p = 0; p < dataset::kNumProtocols; ++p)
    {
      const auto& c = row.collision[p];
      std::printf("  collision %-8s 1s %.3f  2s %.3f  3s %.3f  4s %.3f  5s %.3f  avg %.3f\n",
                  dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p)), c[0], c[1], c[2], c[3],
                  c[4], row.collision_avg[p]);
    }
    for (const auto& [topic, nb] : guidance_bytes)
    {
      std::printf("  guidance on %s: %ld messages, %.0f bytes each, %.2f Hz, %.0f bit/s over %.1f s\n", topic.c_str(),
                  nb.first, nb.second / nb.first, duration > 0 ? nb.first / duration : 0.0,
                  duration > 0 ? 8.0 * nb.second / duration : 0.0, duration);
    }
    return 0;
  }
  catch (const std::exception& e)
  {
    std::cerr << "evaluate_bag: " << e.what() << "\n";
    return 1;
  }
}
