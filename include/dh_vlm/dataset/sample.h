// Training and evaluation samples of DH-VLM, one per cooperative frame (a vehicle sweep with a
// cooperative pair): both sides' perception queries, the fused queries, the ego state and
// command, the planning label, the infrastructure frame for the 5:1 schedule, the BEV
// occupancy target and the ground-truth agents over the next 5 s for the collision metric.
// On disk: sample_io.h. Built from an SPD root by builder.h.
//
// Frames and units (m, s, rad, m/s; LiDAR frames x forward, y left, z up):
//   - vehicle queries: vehicle_lidar at the vehicle stamp (velocities relative to the sensor,
//     as the tracker gives them);
//   - infrastructure queries: infrastructure_lidar at the infrastructure stamp;
//   - fused queries: vehicle_lidar at the vehicle stamp (fusion/query_fusion.h), velocities
//     over ground;
//   - ego state, planning label, ground-truth agents, occupancy: vehicle_lidar at the vehicle
//     stamp; agent velocities over ground in its axes;
//   - stamps: seconds of the data set's clock (pointcloud_timestamp / 1e6).
#pragma once

#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/data/types.h"
#include "dh_vlm/fusion/query_fusion.h"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace dataset
{
// Future steps of the planning label and of the ground-truth agents (0.5 s apart, 5 s).
constexpr int kFutureSteps = 10;
constexpr double kStepSeconds = 0.5;

// Which side labelled an agent (cooperative from_side): bit 0 vehicle, bit 1 infrastructure.
enum SeenBy : std::uint8_t
{
  kSeenByVehicle = 1,
  kSeenByInfrastructure = 2
};

// One labelled agent (cooperative labels: the union of both sides' labels).
struct GtAgent
{
  std::string track_id;  // cooperative track id (stable over a sequence)
  data::ObjectClass type = data::ObjectClass::kUnknown;
  data::Box3d box;  // vehicle_lidar at the sample's vehicle stamp
  // Over-ground velocity (m/s, vehicle_lidar axes) by finite difference of the track over the
  // neighbouring labelled frames; zero when the track has a single frame.
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  std::uint8_t seen_by = 0;  // SeenBy bits
};

// The labelled agents at t0 + k * 0.5 s (k = 1..10), boxes in the current vehicle_lidar frame.
// valid = 0 when no labelled vehicle frame lies within the planning label's tolerance of that
// time (past the sequence end, or a frame without a cooperative pair).
struct FutureAgents
{
  std::uint8_t valid = 0;
  std::vector<GtAgent> agents;
};

// Ego state at the vehicle stamp from the ego poses up to it (backward differences, what the
// vehicle knows then: builder.h egoStateAt).
struct EgoState
{
  double speed = 0.0;                                  // m/s
  double acceleration = 0.0;                           // m/s^2, along the heading
  double yaw_rate = 0.0;                               // rad/s, about +z
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  // m/s, vehicle_lidar axes, over ground
};

// BEV grid, ego-centred in vehicle_lidar: cell (ix, iy) covers x in [x_min + ix * res,
// x_min + (ix + 1) * res), y likewise; cells are stored row-major by y (index iy * width + ix),
// as nav_msgs/OccupancyGrid.
struct BevGridConfig
{
  double x_min = -50.0;
  double y_min = -50.0;
  double resolution = 1.0;  // m per cell
  int width = 100;          // cells along x
  int height = 100;         // cells along y
};

struct BevGrid
{
  BevGridConfig config;
  std::vector<std::uint8_t> cells;  // width * height, 1 = occupied by a labelled agent

  bool at(int ix, int iy) const
  {
    return cells[static_cast<std::size_t>(iy) * config.width + ix] != 0;
  }
  int occupiedCount() const;
};

struct Sample
{
  std::string sequence_id;
  std::string location;  // intersection_loc (map name)
  std::string scenario;  // scenario family, "" when unknown
  std::string vehicle_frame;
  // The infrastructure sweep used: the latest one at or before the vehicle sweep, which may
  // differ from the cooperative pair's (nearest) frame; "" when there is none yet.
  std::string infrastructure_frame;
  std::string pair_infrastructure_frame;  // the cooperative pair's infrastructure frame
  int vehicle_frame_index = 0;            // in the sequence's vehicle frames
  // Index in the sequence's infrastructure frames (SequenceInfo::infrastructure_frames); -1
  // when no infrastructure sweep precedes the vehicle sweep.
  int infrastructure_frame_index = -1;
  double vehicle_stamp = 0.0;
  double infrastructure_stamp = 0.0;

  // vehicle_lidar -> world at the vehicle stamp, and infrastructure_lidar -> vehicle_lidar
  // (SPD system_error_offset applied) for the infrastructure sweep used.
  Eigen::Isometry3d vehicle_lidar_to_world = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d infrastructure_to_vehicle = Eigen::Isometry3d::Identity();

  fusion::SideQueries vehicle;         // agents + lanes, vehicle_lidar
  fusion::SideQueries infrastructure;  // agents + lanes, infrastructure_lidar (empty without a sweep)
  fusion::FusedQueries fused;          // vehicle_lidar at the vehicle stamp (counters not stored)

  EgoState ego;
  data::EgoFuture future;  // planning label: 10 waypoints, mask, command

  std::vector<GtAgent> agents;                           // labelled agents now
  std::array<FutureAgents, kFutureSteps> future_agents;  // steps 1..10 at index 0..9
  BevGrid occupancy;                                     // of `agents`
};

// The infrastructure sweeps of a sequence (for the schedule and the temporal window).
struct InfraFrameRef
{
  std::string frame_id;
  double stamp = 0.0;
};

struct SequenceInfo
{
  std::string sequence_id;
  std::string location;
  std::string scenario;
  std::string control = "unknown";  // signal, all_way_stop, unknown (data/scenario_info.h)
  int lanes = 0;
  std::vector<InfraFrameRef> infrastructure_frames;
  std::size_t num_samples = 0;
};

// Which infrastructure frame feeds a vehicle frame at a communication ratio of `ratio`:1. The
// roadside model runs on every ratio-th infrastructure sweep of the sequence (index % ratio ==
// 0, i.e. 2 Hz for 10 Hz sweeps at 5:1); the guidance a sample sees is the one of the latest
// such sweep at or before its own infrastructure sweep, at its true age.
struct GuidanceSlot
{
  int infrastructure_frame_index = -1;  // -1: no guidance yet
  double age_s = 0.0;                   // vehicle stamp - that sweep's stamp
};
GuidanceSlot scheduledGuidance(const Sample& sample, const SequenceInfo& sequence, int ratio);
// The temporal window of that guidance: the scheduled sweeps ending with it, newest first, at
// most `window` of them (k = 5 in the paper).
std::vector<int> guidanceWindow(const GuidanceSlot& slot, int ratio, int window);

// Rasterises boxes (vehicle_lidar, BEV footprint) into a grid: a cell is occupied when the box
// footprint and the cell square overlap with positive area, so that every agent inside the grid
// occupies at least one cell however small it is.
BevGrid rasterizeOccupancy(const std::vector<GtAgent>& agents, const BevGridConfig& config);

}  // namespace dataset
}  // namespace dh_vlm
