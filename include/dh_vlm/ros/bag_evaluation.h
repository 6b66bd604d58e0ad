// Open-loop planning metrics of trajectories recorded off the ROS pipeline (dh_vlm/Trajectory on
// /vehicle/trajectory) against the ground truth of the converted bag they were planned on
// (dairv2x_to_bag output, SPD or DAIR-V2X-C), with dataset::PlanningMetrics (L2 at 1..5 s,
// collision rate in both protocols), plus what the recording says about the run: frames
// planned, share cooperative, the plans of each kind (the model's, speed-limited, braking
// fallback), guidance rate and bits per second on the wire.
// The library behind the evaluate_bag tool.
//
// Ground truth from the converted bag:
//   - the ego future: /ground_truth/ego_future (nav_msgs/Path in vehicle_lidar at the sweep
//     stamp; pose k at stamp + 0.5 k s, invalid steps left out, the origin first);
//   - the agents at t + 0.5 k: the /ground_truth/object_list message (dh_vlm/GroundTruthObjects:
//     class, track id, box, who saw it) nearest to that time within `tolerance_s`, its boxes
//     moved into vehicle_lidar at t through the bag's /tf and /tf_static (world); a step without
//     such a message, or without the transform, has no valid agents (not counted for
//     collisions), as dataset::FutureAgents.
// A trajectory is matched to the sweep with the same stamp (to the microsecond).
#pragma once

#include "dh_vlm/dataset/planning_metrics.h"
#include "dh_vlm/dataset/sample.h"

#include <ros/time.h>

#include <array>
#include <memory>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace tf2
{
class BufferCore;
}

namespace dh_vlm
{
namespace rosglue
{
// Which waypoints of a Trajectory are scored.
enum class ScoredWaypoints
{
  kModel,  // Trajectory.model_waypoints: the planner head's own (what evaluate_planning scores)
  kDriven  // Trajectory.waypoints: after the safety check (the braking fallback where it failed)
};

struct BagEvaluationOptions
{
  std::string recording_path;  // bag recorded off the pipeline
  std::string truth_path;      // the converted bag it was played from
  ScoredWaypoints waypoints = ScoredWaypoints::kModel;
  double tolerance_s = 0.1;  // max time between a future step and its ground-truth objects
};

// The labelled objects of one frame in `frame` at `stamp`.
struct GroundTruthFrame
{
  ros::Time stamp;
  std::string frame;
  std::vector<dataset::GtAgent> agents;
};

// The ego's future at one sweep, in `frame` (vehicle_lidar) at `stamp`.
struct TruthFuture
{
  ros::Time stamp;
  std::string frame;
  data::EgoFuture future;
};

// What the evaluation reads from a converted bag.
struct BagTruth
{
  std::map<std::int64_t, TruthFuture> futures;  // by sweep stamp (us)
  std::vector<GroundTruthFrame> objects;        // sorted by stamp
  std::shared_ptr<tf2::BufferCore> tf;          // every /tf and /tf_static of the bag
};

// The agents at t0 + 0.5 k (k = 1..10) in `frame` at t0: for each step the objects message
// nearest in time within tolerance_s, moved through truth.tf; steps without one stay invalid.
std::array<dataset::FutureAgents, dataset::kFutureSteps> futureAgents(const BagTruth& truth, const ros::Time& t0,
                                                                      const std::string& frame, double tolerance_s);

// Throws dh_vlm::Error naming the file (and topic / field) when the bag does not open, has no
// ego future, or a ground-truth message is malformed (e.g. a class that is not a DAIR-V2X
// class); a bag converted before the typed ground truth existed (markers only) is named as such.
BagTruth readBagTruth(const std::string& truth_path, double tf_cache_margin_s = 60.0);

struct GuidanceTopicStats
{
  long messages = 0;
  double bytes = 0.0;  // serialized
};

struct BagEvaluation
{
  long trajectories = 0;
  long matched = 0;        // with a ground-truth future at their stamp
  long without_truth = 0;  // trajectories whose stamp has no ground-truth future
  std::size_t truth_frames = 0;
  long cooperative = 0;
  long fallbacks = 0;      // braking fallbacks (Trajectory.plan_kind PLAN_BRAKING_FALLBACK)
  long speed_limited = 0;  // the model's path re-timed by the planner's speed limit (PLAN_SPEED_LIMITED)
  double recording_s = 0.0;
  dataset::MetricsRow metrics;
  std::map<std::string, GuidanceTopicStats> guidance;  // by topic
};

// Throws dh_vlm::Error naming the file and topic when a bag does not open, the recording holds
// no trajectory, or its trajectories were recorded with another dh_vlm/Trajectory definition.
BagEvaluation evaluateBag(const BagEvaluationOptions& options);

}  // namespace rosglue
}  // namespace dh_vlm
