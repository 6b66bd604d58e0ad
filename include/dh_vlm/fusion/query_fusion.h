// V2X query fusion (late fusion of agent queries, as the DAIR-V2X late-fusion baseline):
// the vehicle's queries (vehicle_lidar, vehicle sweep time) and the infrastructure's
// (infrastructure_lidar, its own sweep time) are moved to one fusion time with their track
// velocities, brought into vehicle_lidar, paired by optimal assignment on centre distance under
// a size-normalised gate per class, and merged: matched pairs fuse (source FUSED), unmatched
// infrastructure agents complement the vehicle's view (source INFRASTRUCTURE), unmatched
// vehicle agents stay (source VEHICLE). The infrastructure's detection of the ego vehicle
// itself is dropped. Lanes are the union of both sides', de-duplicated by lane id.
//
// Output frame: vehicle_lidar at the vehicle stamp (ego-centric), boxes at the fusion time.
// Velocities in the output are over ground, in vehicle_lidar axes.
//
// Fused feature layout (kFusedFeatureDim = 68 floats), used by every output agent whatever its
// source, so that one message carries one feature_dim:
//   0..31   the vehicle side's agent feature (agent_query.h layout), zeros when that side has
//           no box in the pair
//  32..63   the infrastructure side's agent feature, zeros when absent
//           In both halves the frame-dependent slots (centre, log size, yaw sin/cos,
//           velocity, speed, range) are rewritten for that side's box after time compensation
//           in the output frame; the other slots (class probabilities, score, point
//           statistics, age, hits, source one-hot, detected-now) are the side's own.
//  64      vehicle side present (0/1)   65  infrastructure side present (0/1)
//  66      BEV centre distance of the matched pair / 10 m (0 unless fused)
//  67      longest time compensation applied to the sides present, |fusion time - stamp| / 1 s
// Lanes keep the lane layout (perception::kLaneFeatureDim = 32), so the fused agents' and
// lanes' features differ in length: a fused PerceptionQueries message needs a feature length
// per kind (its single feature_dim fits only the per-side messages).
//
// Bad input never throws; each case skips what it spoils and is counted (FusionCounters):
//   - fusion time not finite: nothing is fused, the output is empty (kBadFusionTime);
//   - a side stamp not finite (kBad*Stamp) or more than max_compensation_s from the fusion
//     time (k*TooOld): that side's agents are skipped, its lanes kept (they do not move);
//   - transform not finite or not a rotation plus translation (kBadTransform), or its stamp
//     more than max_transform_age_s from the vehicle stamp (from the fusion time when the
//     vehicle stamp is not finite), a non-finite stamp included (kStaleTransform): the whole
//     infrastructure side (agents and lanes) is skipped, the vehicle side passes through;
//   - an agent with a non-finite centre, size, yaw, velocity or score, or a size not > 0:
//     that agent is skipped (kInvalid*Agent), and so is one whose box overflows when moved
//     to the fusion time;
//   - an agent feature not kAgentFeatureDim long: zeros stand in for it (kBadFeatureLength);
//   - an ego velocity not finite: zero stands in for it (kBadEgoVelocity);
//   - an empty side (no agents) is no error, only counted (kEmpty*).
#pragma once

#include "dh_vlm/perception/agent_query.h"
#include "dh_vlm/perception/detection.h"
#include "dh_vlm/perception/lane_query.h"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <array>
#include <vector>

namespace dh_vlm
{
namespace fusion
{
constexpr int kFusedFeatureDim = 2 * perception::kAgentFeatureDim + 4;

// Offsets into the fused feature (see the layout above).
namespace fused_feature
{
constexpr int kVehicle = 0;
constexpr int kInfrastructure = perception::kAgentFeatureDim;
constexpr int kHasVehicle = 2 * perception::kAgentFeatureDim;
constexpr int kHasInfrastructure = kHasVehicle + 1;
constexpr int kMatchDistance = kHasVehicle + 2;
constexpr int kCompensation = kHasVehicle + 3;
}  // namespace fused_feature

struct FusionConfig
{
  // Size-normalised gate per class group (unitless): a pair may match when the centre offset,
  // taken along the vehicle-side box's length, width and height axes, is within gate x the
  // mean of the two boxes' length, width and height respectively (DAIR-V2X late fusion uses
  // 1 on every class, with axis-aligned offsets).
  double vehicle_gate = 1.0;
  double large_vehicle_gate = 1.0;
  double pedestrian_gate = 1.5;
  double rider_gate = 1.0;
  double static_gate = 1.0;
  // Floor of each axis' gate (m): without it a 0.5 m pedestrian would need a time alignment
  // better than a pedestrian's stride.
  double min_gate = 0.5;
  // Pairs only within one class group (detection.h ClassGroup); false: any classes.
  bool require_same_group = true;
  // The transform is stale when its stamp is further than this from the vehicle stamp (s).
  double max_transform_age_s = 0.1;
  // A side whose stamp is further than this from the fusion time is not extrapolated (s).
  double max_compensation_s = 1.0;
  // Ego footprint (m): length along vehicle_lidar x, width along y, centre x in vehicle_lidar
  // (the LiDAR sits near the roof centre), and a margin around it for box noise. An
  // infrastructure agent whose BEV centre falls inside is the ego and is dropped.
  double ego_length = 4.084;
  double ego_width = 1.85;
  double ego_center_x = 0.0;
  double ego_margin = 0.5;
  // Added to infrastructure track ids of complemented agents so they never collide with the
  // vehicle's ids (fused agents keep the vehicle's id).
  int infrastructure_id_offset = 1000000;
};

// One side's perception output.
struct SideQueries
{
  // Sweep time of the side (s, the clock of both sides).
  double stamp = 0.0;
  // Boxes and velocities in the side's LiDAR frame at `stamp`; velocities as the tracker
  // gives them (relative to the side's sensor).
  std::vector<perception::AgentQuery> agents;
  // Lanes in the side's LiDAR frame.
  std::vector<perception::LaneQuery> lanes;
};

struct FusionInput
{
  SideQueries vehicle;         // vehicle_lidar
  SideQueries infrastructure;  // infrastructure_lidar
  // p_vehicle_lidar(vehicle stamp) = infrastructure_to_vehicle * p_infrastructure_lidar.
  Eigen::Isometry3d infrastructure_to_vehicle = Eigen::Isometry3d::Identity();
  // Time the transform holds for (s): the stamp of the vehicle pose it was built from.
  double transform_stamp = 0.0;
  // Time every output box is moved to (s).
  double fusion_time = 0.0;
  // Over-ground velocity of the ego vehicle at the vehicle stamp (m/s, vehicle_lidar axes);
  // added to the vehicle side's sensor-relative velocities and used to move the ego footprint.
  // The infrastructure LiDAR stands still, so its velocities are over ground already.
  Eigen::Vector3d ego_velocity = Eigen::Vector3d::Zero();
};

enum class FusionReason
{
  kBadFusionTime = 0,
  kBadVehicleStamp,
  kBadInfrastructureStamp,
  kVehicleTooOld,
  kInfrastructureTooOld,
  kBadTransform,
  kStaleTransform,
  kInvalidVehicleAgent,
  kInvalidInfrastructureAgent,
  kBadFeatureLength,
  kEmptyVehicle,
  kEmptyInfrastructure,
  kEgoDropped,
  kBadEgoVelocity,
  kCount
};
constexpr int kNumFusionReasons = static_cast<int>(FusionReason::kCount);
// snake_case name for logs and diagnostics ("stale_transform", ...).
const char* fusionReasonName(FusionReason reason);

struct FusionCounters
{
  // Occurrences per reason (indexed by FusionReason): a call for the whole-input reasons, an
  // agent for the per-agent ones.
  std::array<long, kNumFusionReasons> reasons{};
  long calls = 0;
  long fused = 0;         // output agents with source FUSED
  long vehicle_only = 0;  // with source VEHICLE
  long complemented = 0;  // with source INFRASTRUCTURE

  long& operator[](FusionReason r)
  {
    return reasons[static_cast<int>(r)];
  }
  long operator[](FusionReason r) const
  {
    return reasons[static_cast<int>(r)];
  }
  void add(const FusionCounters& other);
};

struct FusedQueries
{
  // Stamp of the output frame (vehicle_lidar at the vehicle stamp, s) and the time of the
  // boxes (s).
  double frame_stamp = 0.0;
  double time = 0.0;
  // Fused layout features (kFusedFeatureDim); source per agent.
  std::vector<perception::AgentQuery> agents;
  // Vehicle lanes first, then the infrastructure's whose id the vehicle has not (a lane with
  // an empty id is never taken for a duplicate).
  std::vector<perception::LaneQuery> lanes;
  // This call's counts.
  FusionCounters counters;
};

class QueryFusion
{
public:
  explicit QueryFusion(const FusionConfig& config = FusionConfig());

  FusedQueries fuse(const FusionInput& input);

  // Sum over every call since construction or resetCounters().
  const FusionCounters& counters() const
  {
    return counters_;
  }
  void resetCounters()
  {
    counters_ = FusionCounters();
  }
  const FusionConfig& config() const
  {
    return config_;
  }

  // The size-normalised gate (unitless) of a class.
  double gate(data::ObjectClass cls) const;
  // Whether two boxes in one frame may be paired: class groups (when required) and the
  // size-normalised gate along `a`'s axes.
  bool gateAllows(const perception::AgentQuery& a, const perception::AgentQuery& b) const;
  // The same with the classes already parsed (the per-pair hot path of fuse()).
  bool gateAllows(const perception::AgentQuery& a, data::ObjectClass ca, const perception::AgentQuery& b,
                  data::ObjectClass cb) const;

private:
  FusionConfig config_;
  FusionCounters counters_;
};

}  // namespace fusion
}  // namespace dh_vlm
