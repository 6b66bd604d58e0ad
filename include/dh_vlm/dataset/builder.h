// Builds a sample set (sample.h, sample_io.h) from a V2X-Seq-SPD root: one sample per vehicle
// frame with a cooperative pair. Each side's queries come either from its labels (with that
// side's visibility: a side's queries hold exactly what it labelled) or from the LiDAR front
// end (LidarDetector + Tracker + makeAgentQueries per side, run over every sweep in time
// order); the infrastructure side contributes its latest sweep at or before the vehicle sweep.
// Deterministic: equal inputs and options give byte-identical output.
#pragma once

#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/perception/lane_query.h"
#include "dh_vlm/perception/side_perception.h"

#include <functional>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
class SpdDataset;
struct Label;
struct PointCloud;
}  // namespace data

namespace dataset
{
enum class QueryMode
{
  kLabels,     // each side's labels, with that side's visibility
  kPerception  // the LiDAR front end on each side's clouds
};
const char* queryModeName(QueryMode mode);  // "labels", "perception"
// Throws dh_vlm::Error naming the field "queries" for anything but the two names.
QueryMode parseQueryMode(const std::string& name);

struct BuildOptions
{
  std::string root;
  std::string out_dir;
  // "train", "val", "test" (cooperative_split of the root's split file) or "all".
  std::string split = "all";
  QueryMode queries = QueryMode::kLabels;
  BevGridConfig occupancy;
  // Lane queries of each side (radius, at most N lanes); the map plane lies this far below
  // each side's LiDAR origin (m): vehicle roof LiDAR ~1.95 m, the roadside's level virtual
  // LiDAR frame ~1.7 m above the road (README, "Synthetic data").
  perception::LaneQueryConfig lanes;
  double vehicle_sensor_height = 1.95;
  double infrastructure_sensor_height = 1.7;
  // Labels mode: fill the point statistics of each label query (points after a voxel grid of
  // the detector's size, their height above the box bottom) from the side's cloud, as the
  // detector would; false leaves them 0 and reads no cloud.
  bool label_point_stats = true;
  // Perception mode: each side's front end (its map queries are not used: the lanes above
  // serve both modes). The label queries' voxel grid is the vehicle detector's.
  perception::SidePerceptionConfig vehicle_perception =
      perception::SidePerceptionConfig::defaults(perception::Side::kVehicle);
  perception::SidePerceptionConfig infrastructure_perception =
      perception::SidePerceptionConfig::defaults(perception::Side::kInfrastructure);
  fusion::FusionConfig fusion;
  data::EgoFutureOptions future;
  // Every sequence at most this many samples (0: all); for quick runs and tests.
  int max_samples_per_sequence = 0;
};

struct BuildSummary
{
  std::size_t sequences = 0;
  std::size_t vehicle_frames = 0;
  std::size_t samples = 0;
  std::size_t frames_without_pair = 0;              // vehicle frames without a cooperative pair
  std::size_t samples_without_infra = 0;            // no infrastructure sweep at or before the vehicle's
  std::size_t samples_full_future = 0;              // all 10 waypoints valid
  double vehicle_agents = 0.0;                      // per sample
  double infrastructure_agents = 0.0;               // per sample
  double fused_agents = 0.0;                        // per sample
  double gt_agents = 0.0;                           // per sample
  double hidden_agents = 0.0;                       // labelled by the roadside only, per sample
  double occupied_cells = 0.0;                      // per sample
  std::map<std::string, std::size_t> per_scenario;  // samples per family ("" unknown)
  fusion::FusionCounters fusion;
  double seconds = 0.0;
};

// Progress: sweeps done and total (both sides), called after each vehicle frame.
using BuildProgress = std::function<void(std::size_t done, std::size_t total)>;

// Builds options.out_dir. Throws dh_vlm::Error on a bad root, split or option.
BuildSummary buildDataset(const BuildOptions& options, const BuildProgress& progress = BuildProgress());

// ---------------------------------------------------------------- pieces (tests, other tools)
// The queries a side would send for its labels: one confirmed track per label with the label's
// box and class (probability 1), score 1, velocity from the same track's previous labelled
// sweep of this side (sensor frame, as the tracker gives it), age and hits over the side's
// labelled sweeps, point statistics as given. Feature layout: perception/agent_query.h.
class LabelQuerySource
{
public:
  explicit LabelQuerySource(perception::QuerySource source, double voxel_size = 0.3);

  // One sweep: labels in the sensor frame at `stamp` (s); cloud for the point statistics, or
  // nullptr. A stamp before the previous one restarts the history.
  std::vector<perception::AgentQuery> update(double stamp, const std::vector<data::Label>& labels,
                                             const data::PointCloud* cloud);

private:
  struct History
  {
    Eigen::Vector3d center = Eigen::Vector3d::Zero();
    double first_seen = 0.0;
    double last_seen = 0.0;
    int hits = 0;
    int id = -1;
  };
  perception::QuerySource source_;
  double voxel_size_;
  std::map<std::string, History> tracks_;
  double last_stamp_ = -1e300;
  int next_id_ = 0;
};

// Points of a cloud inside a box after a voxel grid of voxel_size (one point per occupied
// voxel, the voxel's first point in cloud order), and their heights above the box bottom.
struct BoxPointStats
{
  int num_points = 0;
  double height_mean = 0.0;
  double height_std = 0.0;
};
BoxPointStats boxPointStats(const data::PointCloud& cloud, const data::Box3d& box, double voxel_size);

// Ego state at `current` from the poses of a sequence (sample.h EgoState).
EgoState egoStateAt(const std::vector<data::TimedPose>& poses, std::size_t current);

}  // namespace dataset
}  // namespace dh_vlm
