// One side's perception (vehicle or infrastructure) in one class: LiDAR detection, tracking and
// the HD-map queries of every sweep. The Perception nodelet and the evaluation / benchmark
// tools all run this, so that what is measured is what runs.
//
// process() per sweep: detect (lidar_detector.h) -> track (tracker.h) -> agent queries of the
// confirmed tracks (agent_query.h) -> lane, stop-line, crosswalk and junction queries around the
// sensor (lane_query.h) when a map is given. Everything comes out in the sensor frame at the
// sweep stamp; the sensor-to-map pose only places the map. The agents are the confirmed tracks
// whose score reaches tracker.confirm_score.
#pragma once

#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/types.h"
#include "dh_vlm/perception/agent_query.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/detection.h"
#include "dh_vlm/perception/lane_query.h"
#include "dh_vlm/perception/lidar_detector.h"
#include "dh_vlm/perception/tracker.h"

#include <Eigen/Geometry>

#include <memory>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
enum class Side
{
  kVehicle,
  kInfrastructure
};

// "vehicle" / "infrastructure".
const char* sideName(Side side);
// Accepts "vehicle" / "veh" and "infrastructure" / "inf" (case-insensitive); throws
// dh_vlm::Error naming `field` otherwise.
Side parseSide(const std::string& text, const std::string& field = "side");
// The agent query source of a side's own queries.
QuerySource sideSource(Side side);

// Score thresholds of defaults() (the learned classifier's 1 - P(clutter)).
constexpr double kDefaultMinDetectionScore = 0.3;
constexpr double kDefaultConfirmScore = 0.7;
constexpr double kDefaultInstantConfirmScore = 0.9;

struct SidePerceptionConfig
{
  Side side = Side::kVehicle;
  DetectorConfig detector;
  TrackerConfig tracker;
  LaneQueryConfig lanes;
  // Also output confirmed tracks without a detection in this sweep (their predicted boxes are
  // not moved: the box is the last update's).
  bool include_coasting = false;
  // Compute the map queries (when a map is given); false skips them (the tools that score
  // detection only).
  bool map_queries = true;
  // Track in the map frame (detections moved there with sensor_to_map) so that the ego's own
  // motion, turns included, does not enter the tracks' motion model; the output is brought back
  // into the sensor frame. false: track in the sensor frame (sensor_to_map unused for tracking).
  bool track_in_map_frame = true;
  // With a background model set (setBackground; the fixed roadside LiDAR), each sweep is also
  // learned into it after detection; false uses the model as it is.
  bool background_update = true;

  // The defaults of a side (the same detector and tracker defaults for both; only `side`
  // differs today, so that a side-specific default has one place to go).
  static SidePerceptionConfig defaults(Side side);
};

// Wall time of each stage of one process() call (ms, steady clock).
struct SideTiming
{
  double detect_ms = 0.0;
  double track_ms = 0.0;
  double queries_ms = 0.0;  // agent queries
  double map_ms = 0.0;      // map queries
  // Learning the sweep into the background model (its lookup is in the detector's time).
  double background_ms = 0.0;
  double total_ms = 0.0;
};

struct SideOutput
{
  Side side = Side::kVehicle;
  // Sweep time (s).
  double stamp = 0.0;
  // This sweep's detections before tracking (sensor frame).
  std::vector<Detection> detections;
  // Queries of the confirmed tracks (sensor frame, velocities relative to the sensor; source =
  // sideSource(side), track ids stable per side).
  std::vector<AgentQuery> agents;
  // Lanes, stop lines, crosswalks and junctions near the sensor (sensor frame); empty without
  // a map or with map_queries false.
  MapQueries map;
  // Over-ground velocity of the sensor (m/s, sensor axes) from this and the previous sweep's
  // sensor_to_map; zero (and ego_velocity_known false) on the first sweep and when either pose is not usable.
  // QueryFusion's ego_velocity for the vehicle side.
  Eigen::Vector3d ego_velocity = Eigen::Vector3d::Zero();
  // False when ego_velocity could not be measured (the first sweep with a pose, or a pose that
  // did not advance in time): it then reads zero and must not be taken for a standstill.
  bool ego_velocity_known = false;
  // Sweeps so far whose sensor_to_map was not finite; with track_in_map_frame the previous
  // usable pose stood in for it (identity before the first one).
  int bad_poses = 0;
  DetectorStats detector;
  SideTiming timing;
  // Why the map queries were not made ("" when they were or none were asked for): a
  // non-finite sensor_to_map pose, say. The agents are still output.
  std::string map_error;
};

class SidePerception
{
public:
  // Loads the detector's cluster classifier (lidar_detector.h) unless it is given.
  explicit SidePerception(const SidePerceptionConfig& config = SidePerceptionConfig());
  SidePerception(const SidePerceptionConfig& config, std::shared_ptr<const ClusterClassifier> model);

  // Processes one sweep taken at `stamp` (s). sensor_to_map maps sensor points into the map
  // frame (p_map = sensor_to_map * p_sensor); it places the map and, with track_in_map_frame,
  // the tracks. map may be nullptr (no map queries). Agent velocities are relative to the
  // sensor (over-ground velocity minus ego_velocity, sensor axes), as QueryFusion expects.
  // Never throws on cloud content, a bad stamp (the tracker skips and counts it) or a bad pose
  // (counted in bad_poses; map_error says why the map queries are missing).
  SideOutput process(const data::PointCloud& cloud, double stamp, const Eigen::Isometry3d& sensor_to_map,
                     const data::HdMap* map);

  // Forgets every track (a new sequence); the background model stays.
  void reset();

  // The static background removed before clustering (nullptr: none). Shared, so that one model
  // per intersection outlives the per-sequence front ends of an evaluation.
  void setBackground(std::shared_ptr<BackgroundModel> background)
  {
    background_ = std::move(background);
  }
  const BackgroundModel* background() const
  {
    return background_.get();
  }

  const SidePerceptionConfig& config() const
  {
    return config_;
  }
  const LidarDetector& detector() const
  {
    return detector_;
  }
  const Tracker& tracker() const
  {
    return tracker_;
  }

private:
  SidePerceptionConfig config_;
  LidarDetector detector_;
  Tracker tracker_;
  // The pose the tracks were kept in at the previous sweep, and its stamp.
  Eigen::Isometry3d last_pose_ = Eigen::Isometry3d::Identity();
  double last_pose_stamp_ = 0.0;
  bool has_last_pose_ = false;
  int bad_poses_ = 0;
  std::shared_ptr<BackgroundModel> background_;
};

}  // namespace perception
}  // namespace dh_vlm
