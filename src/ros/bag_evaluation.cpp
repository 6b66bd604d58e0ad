// evaluate_bag's library: the converted bag's ground truth read once, each recorded trajectory
// scored against it with dataset::PlanningMetrics (see include/dh_vlm/ros/bag_evaluation.h).
#include "dh_vlm/ros/bag_evaluation.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/GroundTruthObjects.h>
#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/Trajectory.h>
#include <nav_msgs/Path.h>
#include <ros/serialization.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <tf2/buffer_core.h>
#include <tf2/exceptions.h>
#include <tf2_msgs/TFMessage.h>

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr const char* kTrajectoryTopic = "/vehicle/trajectory";

void openBag(rosbag::Bag& bag, const std::string& path)
{
  try
  {
    bag.open(path, rosbag::bagmode::Read);
  }
  catch (const rosbag::BagException& e)
  {
    throw Error(path, "", std::string("cannot open: ") + e.what());
  }
}

// The Path's poses back into step slots: pose k sits at stamp + 0.5 k s.
data::EgoFuture egoFutureOf(const nav_msgs::Path& path)
{
  data::EgoFuture future;
  future.xy.assign(dataset::kFutureSteps, Eigen::Vector2d::Zero());
  future.yaw.assign(dataset::kFutureSteps, 0.0);
  future.valid.assign(dataset::kFutureSteps, 0);
  for (const auto& pose : path.poses)
  {
    const int k =
        static_cast<int>(std::lround((pose.header.stamp - path.header.stamp).toSec() / dataset::kStepSeconds));
    if (k < 1 || k > dataset::kFutureSteps)
    {
      continue;
    }
    future.xy[k - 1] = Eigen::Vector2d(pose.pose.position.x, pose.pose.position.y);
    future.yaw[k - 1] = 2.0 * std::atan2(pose.pose.orientation.z, pose.pose.orientation.w);
    future.valid[k - 1] = 1;
  }
  return future;
}

GroundTruthFrame groundTruthFrameOf(const dh_vlm::GroundTruthObjects& msg)
{
  GroundTruthFrame frame;
  frame.stamp = msg.header.stamp;
  frame.frame = msg.header.frame_id;
  for (const GroundTruthObjectData& o : fromGroundTruthObjectsMsg(msg))
  {
    dataset::GtAgent a;
    a.track_id = o.track_id;
    a.type = o.type;
    a.box = o.box;
    a.seen_by = o.seen_by;
    frame.agents.push_back(a);
  }
  return frame;
}
}  // namespace

BagTruth readBagTruth(const std::string& truth_path, double tf_cache_margin_s)
{
  rosbag::Bag bag;
  openBag(bag, truth_path);
  rosbag::View all(bag);
  const ros::Duration span = all.getEndTime() - all.getBeginTime();
  BagTruth truth;
  truth.tf = std::make_shared<tf2::BufferCore>(span + ros::Duration(tf_cache_margin_s));
  bool markers_only = false;
  for (const rosbag::MessageInstance& m : all)
  {
    const std::string& topic = m.getTopic();
    if (topic == kTfTopic || topic == kTfStaticTopic)
    {
      if (auto t = m.instantiate<tf2_msgs::TFMessage>())
      {
        for (const auto& ts : t->transforms)
        {
          truth.tf->setTransform(ts, "bag", topic == kTfStaticTopic);
        }
      }
    }
    else if (topic == kGroundTruthEgoFutureTopic)
    {
      if (auto p = m.instantiate<nav_msgs::Path>())
      {
        truth.futures[microsecondsFromTime(p->header.stamp)] = {p->header.stamp, p->header.frame_id, egoFutureOf(*p)};
      }
    }
    else if (topic == kGroundTruthObjectListTopic)
    {
      if (auto o = m.instantiate<dh_vlm::GroundTruthObjects>())
      {
        try
        {
          truth.objects.push_back(groundTruthFrameOf(*o));
        }
        catch (const Error& e)
        {
          throw Error(truth_path, std::string(kGroundTruthObjectListTopic) + ": " + e.what(), "malformed ground truth");
        }
      }
    }
    else if (topic == kGroundTruthObjectsTopic)
    {
      markers_only = true;
    }
  }
  if (truth.futures.empty())
  {
    throw Error(truth_path, kGroundTruthEgoFutureTopic, "no ground-truth ego future in the bag");
  }
  if (truth.objects.empty() && markers_only)
  {
    throw Error(truth_path, kGroundTruthObjectListTopic,
                std::string("missing (the bag has only the rviz markers of ") + kGroundTruthObjectsTopic +
                    "): convert it again with this dairv2x_to_bag");
  }
  std::sort(truth.objects.begin(), truth.objects.end(),
            [](const GroundTruthFrame& a, const GroundTruthFrame& b) { return a.stamp < b.stamp; });
  return truth;
}

std::array<dataset::FutureAgents, dataset::kFutureSteps> futureAgents(const BagTruth& truth, const ros::Time& t0,
                                                                      const std::string& frame, double tolerance_s)
{
  std::array<dataset::FutureAgents, dataset::kFutureSteps> out;
  for (int k = 1; k <= dataset::kFutureSteps; ++k)
  {
    const ros::Time tk = t0 + ros::Duration(k * dataset::kStepSeconds);
    // objects is sorted: the nearest lies next to the first one at or after tk.
    const auto after = std::lower_bound(truth.objects.begin(), truth.objects.end(), tk,
                                        [](const GroundTruthFrame& o, const ros::Time& t) { return o.stamp < t; });
    const GroundTruthFrame* best = nullptr;
    double best_gap = tolerance_s;
    for (auto it = after == truth.objects.begin() ? after : after - 1; it != truth.objects.end() && it <= after; ++it)
    {
      const double gap = std::abs((it->stamp - tk).toSec());
      if (gap <= best_gap)
      {
        best_gap = gap;
        best = &*it;
      }
    }
    if (best == nullptr)
    {
      continue;
    }
    Eigen::Isometry3d to_now;
    try
    {
      to_now = fromTransformMsg(truth.tf->lookupTransform(frame, t0, best->frame, best->stamp, kWorldFrame).transform);
    }
    catch (const tf2::TransformException&)
    {
      continue;
    }
    dataset::FutureAgents& fa = out[k - 1];
    fa.valid = 1;
    for (dataset::GtAgent a : best->agents)
    {
      a.box.center = to_now * a.box.center;
      const Eigen::Vector3d x = to_now.linear() * Eigen::Vector3d(std::cos(a.box.yaw), std::sin(a.box.yaw), 0.0);
      a.box.yaw = std::atan2(x.y(), x.x());
      fa.agents.push_back(a);
    }
  }
  return out;
}

BagEvaluation evaluateBag(const BagEvaluationOptions& options)
{
  const BagTruth truth = readBagTruth(options.truth_path);
  rosbag::Bag rec;
  openBag(rec, options.recording_path);
  BagEvaluation result;
  result.truth_frames = truth.futures.size();
  dataset::PlanningMetrics metrics;
  for (const rosbag::MessageInstance& m : rosbag::View(rec))
  {
    if (auto g = m.instantiate<dh_vlm::LatentGuidance>())
    {
      GuidanceTopicStats& stats = result.guidance[m.getTopic()];
      ++stats.messages;
      stats.bytes += static_cast<double>(ros::serialization::serializationLength(*g));
      continue;
    }
    if (m.getTopic() != kTrajectoryTopic)
    {
      continue;
    }
    const auto t = m.instantiate<dh_vlm::Trajectory>();
    if (!t)
    {
      if (m.getDataType() == ros::message_traits::DataType<dh_vlm::Trajectory>::value())
      {
        throw Error(options.recording_path, kTrajectoryTopic,
                    "recorded with another definition of dh_vlm/Trajectory (md5 " + m.getMD5Sum() +
                        "); record it again with this build");
      }
      continue;
    }
    ++result.trajectories;
    result.cooperative += t->mode == dh_vlm::Trajectory::MODE_COOPERATIVE ? 1 : 0;
    result.fallbacks += t->fallback ? 1 : 0;
    result.speed_limited += t->plan_kind == dh_vlm::Trajectory::PLAN_SPEED_LIMITED ? 1 : 0;
    const auto it = truth.futures.find(microsecondsFromTime(t->header.stamp));
    if (it == truth.futures.end())
    {
      ++result.without_truth;
      continue;
    }
    const TruthFuture& future = it->second;
    const auto agents = futureAgents(truth, future.stamp, future.frame, options.tolerance_s);
    const auto& points = options.waypoints == ScoredWaypoints::kModel ? t->model_waypoints : t->waypoints;
    std::vector<Eigen::Vector2d> planned;
    for (const auto& p : points)
    {
      planned.emplace_back(p.x, p.y);
    }
    metrics.add("", future.future, agents, planned);
    ++result.matched;
  }
  if (result.trajectories == 0)
  {
    throw Error(options.recording_path, kTrajectoryTopic, "no trajectory recorded");
  }
  rosbag::View span(rec);
  result.recording_s = (span.getEndTime() - span.getBeginTime()).toSec();
  result.metrics = metrics.overall();
  return result;
}

}  // namespace rosglue
}  // namespace dh_vlm
