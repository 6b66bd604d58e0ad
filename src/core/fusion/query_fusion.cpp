// V2X query fusion: time compensation, infrastructure_lidar -> vehicle_lidar, gated optimal
// assignment, score-weighted merge, complement, ego removal and lane union (query_fusion.h).
#include "dh_vlm/fusion/query_fusion.h"

#include "dh_vlm/perception/assignment.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <string>

namespace dh_vlm
{
namespace fusion
{
namespace
{
using perception::AgentQuery;
using perception::QuerySource;

float finiteOr0(double x)
{
  return std::isfinite(x) ? static_cast<float>(x) : 0.0f;
}

double wrapAngle(double a)
{
  return std::atan2(std::sin(a), std::cos(a));
}

bool validAgent(const AgentQuery& q)
{
  return q.center.allFinite() && q.velocity.allFinite() && std::isfinite(q.yaw) && std::isfinite(q.score) &&
         q.length > 0.0f && q.width > 0.0f && q.height > 0.0f && std::isfinite(q.length) && std::isfinite(q.width) &&
         std::isfinite(q.height);
}

// One side's agent after compensation and transform, with what the fused feature needs.
struct Prepared
{
  AgentQuery query;  // output frame, fusion time, over-ground velocity
  std::array<float, perception::kAgentFeatureDim> feature{};
  double compensation_s = 0.0;
  // Parsed once: the gate runs for every pair.
  data::ObjectClass cls = data::ObjectClass::kUnknown;
};

// The side feature with its frame-dependent slots rewritten for `q` (output frame).
std::array<float, perception::kAgentFeatureDim> sideFeature(const AgentQuery& original, const AgentQuery& q,
                                                            FusionCounters& counters)
{
  namespace f = perception::agent_feature;
  std::array<float, perception::kAgentFeatureDim> v{};
  if (static_cast<int>(original.feature.size()) == perception::kAgentFeatureDim)
  {
    std::copy(original.feature.begin(), original.feature.end(), v.begin());
  }
  else
  {
    ++counters[FusionReason::kBadFeatureLength];
  }
  v[f::kCenter + 0] = finiteOr0(q.center.x() / 100.0);
  v[f::kCenter + 1] = finiteOr0(q.center.y() / 100.0);
  v[f::kCenter + 2] = finiteOr0(q.center.z() / 10.0);
  v[f::kLogSize + 0] = finiteOr0(std::log(std::max<double>(q.length, 0.01)));
  v[f::kLogSize + 1] = finiteOr0(std::log(std::max<double>(q.width, 0.01)));
  v[f::kLogSize + 2] = finiteOr0(std::log(std::max<double>(q.height, 0.01)));
  v[f::kYawSinCos + 0] = finiteOr0(std::sin(q.yaw));
  v[f::kYawSinCos + 1] = finiteOr0(std::cos(q.yaw));
  v[f::kVelocity + 0] = finiteOr0(q.velocity.x() / 10.0);
  v[f::kVelocity + 1] = finiteOr0(q.velocity.y() / 10.0);
  v[f::kSpeed] = finiteOr0(q.velocity.head<2>().norm() / 10.0);
  v[f::kRange] = finiteOr0(q.center.head<2>().norm() / 100.0);
  return v;
}

std::vector<float> fusedFeature(const Prepared* vehicle, const Prepared* infrastructure, double match_distance)
{
  namespace f = fused_feature;
  std::vector<float> v(kFusedFeatureDim, 0.0f);
  double compensation = 0.0;
  if (vehicle != nullptr)
  {
    std::copy(vehicle->feature.begin(), vehicle->feature.end(), v.begin() + f::kVehicle);
    v[f::kHasVehicle] = 1.0f;
    compensation = std::max(compensation, std::abs(vehicle->compensation_s));
  }
  if (infrastructure != nullptr)
  {
    std::copy(infrastructure->feature.begin(), infrastructure->feature.end(), v.begin() + f::kInfrastructure);
    v[f::kHasInfrastructure] = 1.0f;
    compensation = std::max(compensation, std::abs(infrastructure->compensation_s));
  }
  v[f::kMatchDistance] = finiteOr0(match_distance / 10.0);
  v[f::kCompensation] = finiteOr0(compensation);
  return v;
}

// Score-weighted merge of a matched pair (both in the output frame).
AgentQuery mergePair(const AgentQuery& v, const AgentQuery& i)
{
  const double sv = std::clamp<double>(v.score, 0.0, 1.0);
  const double si = std::clamp<double>(i.score, 0.0, 1.0);
  const double wv = sv + si > 0.0 ? sv / (sv + si) : 0.5;
  const double wi = 1.0 - wv;
  AgentQuery out = v;
  out.source = QuerySource::kFused;
  out.center = wv * v.center + wi * i.center;
  out.length = static_cast<float>(wv * v.length + wi * i.length);
  out.width = static_cast<float>(wv * v.width + wi * i.width);
  out.height = static_cast<float>(wv * v.height + wi * i.height);
  out.velocity = wv * v.velocity + wi * i.velocity;
  // A fitted rectangle's yaw is ambiguous by pi: the weaker side's yaw is first turned to
  // within pi/2 of the stronger side's, whose heading direction the fused box keeps.
  const bool vehicle_leads = wv >= wi;
  const double ref = vehicle_leads ? v.yaw : i.yaw;
  double diff = wrapAngle((vehicle_leads ? i.yaw : v.yaw) - ref);
  if (diff > M_PI / 2)
  {
    diff -= M_PI;
  }
  else if (diff < -M_PI / 2)
  {
    diff += M_PI;
  }
  out.yaw = static_cast<float>(wrapAngle(ref + (vehicle_leads ? wi : wv) * diff));
  // Two independent detections of one object: the chance that both are false.
  out.score = static_cast<float>(1.0 - (1.0 - sv) * (1.0 - si));
  out.category = vehicle_leads ? v.category : i.category;
  out.track_id = v.track_id;
  return out;
}

// ---------------------------------------------------------------- the steps of fuse()

// Which parts of each side can be used, and how far each side's boxes move to the fusion time.
struct SideUse
{
  bool vehicle_agents = true;
  bool infrastructure = true;  // transform usable: agents and lanes
  bool infrastructure_agents = true;
  double dt_vehicle = 0.0;
  double dt_infrastructure = 0.0;
};

SideUse checkSides(const FusionInput& in, const FusionConfig& config, FusionCounters& n)
{
  SideUse use;
  const bool vehicle_stamp_ok = std::isfinite(in.vehicle.stamp);
  use.dt_vehicle = vehicle_stamp_ok ? in.fusion_time - in.vehicle.stamp : 0.0;
  if (!vehicle_stamp_ok)
  {
    ++n[FusionReason::kBadVehicleStamp];
    use.vehicle_agents = false;
  }
  else if (std::abs(use.dt_vehicle) > config.max_compensation_s)
  {
    ++n[FusionReason::kVehicleTooOld];
    use.vehicle_agents = false;
  }

  const Eigen::Matrix3d rotation = in.infrastructure_to_vehicle.linear();
  // A scaled or sheared matrix would scale boxes and velocities without any other symptom.
  if (!in.infrastructure_to_vehicle.matrix().allFinite() ||
      !((rotation.transpose() * rotation - Eigen::Matrix3d::Identity()).norm() <= 1e-6) ||
      !(rotation.determinant() > 0.0))
  {
    ++n[FusionReason::kBadTransform];
    use.infrastructure = false;
  }
  else
  {
    const double reference = vehicle_stamp_ok ? in.vehicle.stamp : in.fusion_time;
    const double age = std::abs(reference - in.transform_stamp);
    if (!(age <= config.max_transform_age_s))
    {
      ++n[FusionReason::kStaleTransform];
      use.infrastructure = false;
    }
  }
  use.infrastructure_agents = use.infrastructure;
  use.dt_infrastructure = in.fusion_time - in.infrastructure.stamp;
  if (use.infrastructure && !std::isfinite(in.infrastructure.stamp))
  {
    ++n[FusionReason::kBadInfrastructureStamp];
    use.infrastructure_agents = false;
  }
  else if (use.infrastructure && std::abs(use.dt_infrastructure) > config.max_compensation_s)
  {
    ++n[FusionReason::kInfrastructureTooOld];
    use.infrastructure_agents = false;
  }
  return use;
}

// Vehicle agents: over-ground velocity, moved to the fusion time (the output frame is fixed
// at the vehicle stamp, so the ego's own motion is part of every box's displacement).
std::vector<Prepared> prepareVehicle(const FusionInput& in, const Eigen::Vector3d& ego_velocity, double dt_vehicle,
                                     FusionCounters& n)
{
  std::vector<Prepared> vehicle;
  for (const AgentQuery& q : in.vehicle.agents)
  {
    if (!validAgent(q))
    {
      ++n[FusionReason::kInvalidVehicleAgent];
      continue;
    }
    Prepared p;
    p.query = q;
    p.cls = data::parseObjectClass(q.category);
    p.query.velocity = q.velocity + ego_velocity;
    p.query.center = q.center + p.query.velocity * dt_vehicle;
    p.compensation_s = dt_vehicle;
    if (!p.query.center.allFinite() || !p.query.velocity.allFinite())
    {
      // Finite but absurd velocities can overflow in the extrapolation.
      ++n[FusionReason::kInvalidVehicleAgent];
      continue;
    }
    p.feature = sideFeature(q, p.query, n);
    vehicle.push_back(std::move(p));
  }
  return vehicle;
}

// Infrastructure agents: moved in their own (static) frame, then into vehicle_lidar; the
// ego's own box (inside its footprint at the fusion time) dropped.
std::vector<Prepared> prepareInfrastructure(const FusionInput& in, const FusionConfig& config,
                                            const Eigen::Vector3d& ego_velocity, const SideUse& use, FusionCounters& n)
{
  std::vector<Prepared> infrastructure;
  const Eigen::Isometry3d& T = in.infrastructure_to_vehicle;
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Vector3d ego_center = Eigen::Vector3d(config.ego_center_x, 0.0, 0.0) + ego_velocity * use.dt_vehicle;
  for (const AgentQuery& q : in.infrastructure.agents)
  {
    if (!validAgent(q))
    {
      ++n[FusionReason::kInvalidInfrastructureAgent];
      continue;
    }
    Prepared p;
    p.query = q;
    p.cls = data::parseObjectClass(q.category);
    p.query.center = T * (q.center + q.velocity * use.dt_infrastructure);
    p.query.velocity = R * q.velocity;
    const Eigen::Vector3d heading = R * Eigen::Vector3d(std::cos(q.yaw), std::sin(q.yaw), 0.0);
    p.query.yaw = static_cast<float>(std::atan2(heading.y(), heading.x()));
    p.compensation_s = use.dt_infrastructure;
    if (!p.query.center.allFinite() || !p.query.velocity.allFinite())
    {
      ++n[FusionReason::kInvalidInfrastructureAgent];
      continue;
    }
    const Eigen::Vector3d e = p.query.center - ego_center;
    if (std::abs(e.x()) <= 0.5 * config.ego_length + config.ego_margin &&
        std::abs(e.y()) <= 0.5 * config.ego_width + config.ego_margin)
    {
      ++n[FusionReason::kEgoDropped];
      continue;
    }
    p.feature = sideFeature(q, p.query, n);
    infrastructure.push_back(std::move(p));
  }
  return infrastructure;
}

// Optimal assignment on BEV centre distance (pairs outside the gate are forbidden), then the
// output agents: matched pairs fused, the vehicle's unmatched, the infrastructure's unmatched.
void matchAndMerge(const QueryFusion& fusion, const std::vector<Prepared>& vehicle,
                   const std::vector<Prepared>& infrastructure, FusedQueries& out)
{
  FusionCounters& n = out.counters;
  Eigen::MatrixXd cost(vehicle.size(), infrastructure.size());
  for (size_t r = 0; r < vehicle.size(); ++r)
  {
    for (size_t c = 0; c < infrastructure.size(); ++c)
    {
      const AgentQuery& a = vehicle[r].query;
      const AgentQuery& b = infrastructure[c].query;
      cost(r, c) = fusion.gateAllows(a, vehicle[r].cls, b, infrastructure[c].cls)
                       ? (a.center - b.center).head<2>().norm()
                       : std::numeric_limits<double>::infinity();
    }
  }
  const perception::Assignment assignment = perception::solveAssignment(cost);

  for (size_t r = 0; r < vehicle.size(); ++r)
  {
    const int c = assignment.row_to_col.empty() ? -1 : assignment.row_to_col[r];
    if (c >= 0)
    {
      AgentQuery q = mergePair(vehicle[r].query, infrastructure[c].query);
      q.feature = fusedFeature(&vehicle[r], &infrastructure[c], cost(r, c));
      out.agents.push_back(std::move(q));
      ++n.fused;
    }
    else
    {
      AgentQuery q = vehicle[r].query;
      q.source = QuerySource::kVehicle;
      q.feature = fusedFeature(&vehicle[r], nullptr, 0.0);
      out.agents.push_back(std::move(q));
      ++n.vehicle_only;
    }
  }
  for (size_t c = 0; c < infrastructure.size(); ++c)
  {
    if (!assignment.col_to_row.empty() && assignment.col_to_row[c] >= 0)
    {
      continue;
    }
    AgentQuery q = infrastructure[c].query;
    q.source = QuerySource::kInfrastructure;
    if (q.track_id >= 0)
    {
      q.track_id += fusion.config().infrastructure_id_offset;
    }
    q.feature = fusedFeature(nullptr, &infrastructure[c], 0.0);
    out.agents.push_back(std::move(q));
    ++n.complemented;
  }
}

// Lanes: static, so no time compensation; the vehicle's copy of a shared lane wins.
void mergeLanes(const FusionInput& in, bool infrastructure_ok, FusedQueries& out)
{
  std::set<std::string> seen;
  auto addLane = [&](perception::LaneQuery lane)
  {
    if (!lane.lane_id.empty() && !seen.insert(lane.lane_id).second)
    {
      return;
    }
    out.lanes.push_back(std::move(lane));
  };
  for (const perception::LaneQuery& lane : in.vehicle.lanes)
  {
    addLane(lane);
  }
  if (infrastructure_ok)
  {
    for (const perception::LaneQuery& lane : in.infrastructure.lanes)
    {
      if (lane.lane_id.empty() || seen.count(lane.lane_id) == 0)
      {
        addLane(perception::transformLaneQuery(lane, in.infrastructure_to_vehicle));
      }
    }
  }
}

}  // namespace

const char* fusionReasonName(FusionReason reason)
{
  switch (reason)
  {
    case FusionReason::kBadFusionTime:
      return "bad_fusion_time";
    case FusionReason::kBadVehicleStamp:
      return "bad_vehicle_stamp";
    case FusionReason::kBadInfrastructureStamp:
      return "bad_infrastructure_stamp";
    case FusionReason::kVehicleTooOld:
      return "vehicle_too_old";
    case FusionReason::kInfrastructureTooOld:
      return "infrastructure_too_old";
    case FusionReason::kBadTransform:
      return "bad_transform";
    case FusionReason::kStaleTransform:
      return "stale_transform";
    case FusionReason::kInvalidVehicleAgent:
      return "invalid_vehicle_agent";
    case FusionReason::kInvalidInfrastructureAgent:
      return "invalid_infrastructure_agent";
    case FusionReason::kBadFeatureLength:
      return "bad_feature_length";
    case FusionReason::kEmptyVehicle:
      return "empty_vehicle";
    case FusionReason::kEmptyInfrastructure:
      return "empty_infrastructure";
    case FusionReason::kEgoDropped:
      return "ego_dropped";
    case FusionReason::kBadEgoVelocity:
      return "bad_ego_velocity";
    case FusionReason::kCount:
      break;
  }
  return "unknown";
}

void FusionCounters::add(const FusionCounters& other)
{
  for (int r = 0; r < kNumFusionReasons; ++r)
  {
    reasons[r] += other.reasons[r];
  }
  calls += other.calls;
  fused += other.fused;
  vehicle_only += other.vehicle_only;
  complemented += other.complemented;
}

QueryFusion::QueryFusion(const FusionConfig& config) : config_(config) {}

double QueryFusion::gate(data::ObjectClass cls) const
{
  switch (perception::classGroup(cls))
  {
    case perception::ClassGroup::kVehicle:
      return config_.vehicle_gate;
    case perception::ClassGroup::kLargeVehicle:
      return config_.large_vehicle_gate;
    case perception::ClassGroup::kPedestrian:
      return config_.pedestrian_gate;
    case perception::ClassGroup::kRider:
      return config_.rider_gate;
    case perception::ClassGroup::kStatic:
      return config_.static_gate;
    case perception::ClassGroup::kUnknown:
      break;
  }
  // Unknown objects: the tightest of the configured gates, so they do not absorb neighbours.
  return std::min({config_.vehicle_gate, config_.large_vehicle_gate, config_.pedestrian_gate, config_.rider_gate,
                   config_.static_gate});
}

bool QueryFusion::gateAllows(const AgentQuery& a, const AgentQuery& b) const
{
  return gateAllows(a, data::parseObjectClass(a.category), b, data::parseObjectClass(b.category));
}

bool QueryFusion::gateAllows(const AgentQuery& a, data::ObjectClass ca, const AgentQuery& b, data::ObjectClass cb) const
{
  if (config_.require_same_group && perception::classGroup(ca) != perception::classGroup(cb))
  {
    return false;
  }
  const double g = gate(ca);
  const Eigen::Vector3d d = b.center - a.center;
  // No axis gate reaches beyond the larger of these: most pairs end here, before any sin/cos.
  const double reach = std::max({g * 0.5 * (a.length + b.length), g * 0.5 * (a.width + b.width), config_.min_gate});
  if (std::abs(d.x()) > reach * 1.5 || std::abs(d.y()) > reach * 1.5)
  {
    // |along|, |across| <= reach each put the offset within reach * sqrt(2) in x and in y.
    return false;
  }
  const double c = std::cos(a.yaw);
  const double s = std::sin(a.yaw);
  const double along = std::abs(c * d.x() + s * d.y());
  const double across = std::abs(-s * d.x() + c * d.y());
  const double up = std::abs(d.z());
  return along <= std::max(g * 0.5 * (a.length + b.length), config_.min_gate) &&
         across <= std::max(g * 0.5 * (a.width + b.width), config_.min_gate) &&
         up <= std::max(g * 0.5 * (a.height + b.height), config_.min_gate);
}

FusedQueries QueryFusion::fuse(const FusionInput& in)
{
  FusedQueries out;
  FusionCounters& n = out.counters;
  n.calls = 1;
  out.frame_stamp = in.vehicle.stamp;
  out.time = in.fusion_time;
  if (!std::isfinite(in.fusion_time))
  {
    ++n[FusionReason::kBadFusionTime];
    counters_.add(n);
    return out;
  }
  if (in.vehicle.agents.empty())
  {
    ++n[FusionReason::kEmptyVehicle];
  }
  if (in.infrastructure.agents.empty())
  {
    ++n[FusionReason::kEmptyInfrastructure];
  }
  Eigen::Vector3d ego_velocity = in.ego_velocity;
  if (!ego_velocity.allFinite())
  {
    ++n[FusionReason::kBadEgoVelocity];
    ego_velocity.setZero();
  }
  const SideUse use = checkSides(in, config_, n);
  const std::vector<Prepared> vehicle =
      use.vehicle_agents ? prepareVehicle(in, ego_velocity, use.dt_vehicle, n) : std::vector<Prepared>();
  const std::vector<Prepared> infrastructure =
      use.infrastructure_agents ? prepareInfrastructure(in, config_, ego_velocity, use, n) : std::vector<Prepared>();
  matchAndMerge(*this, vehicle, infrastructure, out);
  mergeLanes(in, use.infrastructure, out);
  counters_.add(n);
  return out;
}

}  // namespace fusion
}  // namespace dh_vlm
