// Agent query: the fields of dh_vlm/AgentQuery (msg/AgentQuery.msg) plus a feature vector of
// fixed, documented layout built from a track, the input of the models' agent tokens.
//
// Feature layout (kAgentFeatureDim = 32 floats, index: content, unit / normalisation):
//   0  centre x / 100 m          1  centre y / 100 m        2  centre z / 10 m
//   3  log(l / 1 m)              4  log(w / 1 m)            5  log(h / 1 m)
//   6  sin(yaw)                  7  cos(yaw)
//   8  vx / 10 m/s               9  vy / 10 m/s            10  speed / 10 m/s
//  11..20  class probabilities in data::ObjectClass order (Car .. Trafficcone)
//  21  score (0..1)
//  22  log(1 + points) / log(1 + 3000)   (points of the cluster after the voxel grid)
//  23  point height mean above the box bottom / 5 m
//  24  point height standard deviation / 5 m
//  25  track age / 10 s, clipped to 1
//  26  min(hits, 20) / 20
//  27  source is vehicle (0/1)   28  source is infrastructure (0/1)   29  source is fused (0/1)
//  30  range from the sensor (BEV) / 100 m
//  31  1 when the track was detected in the latest sweep, 0 while coasting
// Non-finite inputs are written as 0 so that a feature is always finite.
#pragma once

#include "dh_vlm/perception/tracker.h"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
constexpr int kAgentFeatureDim = 32;

// Offsets into the agent feature (see the layout above).
namespace agent_feature
{
constexpr int kCenter = 0;
constexpr int kLogSize = 3;
constexpr int kYawSinCos = 6;
constexpr int kVelocity = 8;
constexpr int kSpeed = 10;
constexpr int kClassProbs = 11;
constexpr int kScore = 21;
constexpr int kLogPoints = 22;
constexpr int kHeightMean = 23;
constexpr int kHeightStd = 24;
constexpr int kAge = 25;
constexpr int kHits = 26;
constexpr int kSource = 27;
constexpr int kRange = 30;
constexpr int kDetectedNow = 31;
}  // namespace agent_feature

// Source values, as in AgentQuery.msg.
enum class QuerySource : std::uint8_t
{
  kVehicle = 0,
  kInfrastructure = 1,
  kFused = 2
};

// Mirrors msg/AgentQuery.msg (the ROS glue copies field by field).
struct AgentQuery
{
  int track_id = -1;
  QuerySource source = QuerySource::kVehicle;
  // DAIR-V2X spelling (data::objectClassName).
  std::string category;
  float score = 0.0f;
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  float length = 0.0f;
  float width = 0.0f;
  float height = 0.0f;
  float yaw = 0.0f;
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();
  std::vector<float> feature;  // kAgentFeatureDim floats
};

// The feature of a track (layout above). detected_now: the track had a detection in the
// latest sweep.
std::array<float, kAgentFeatureDim> agentFeature(const Track& track, QuerySource source, bool detected_now);

// The query of a confirmed track (a tentative one gives track_id -1).
AgentQuery makeAgentQuery(const Track& track, QuerySource source, bool detected_now = true);

// Queries of every confirmed track of a tracker: detected in its latest sweep, and coasting
// ones too when include_coasting.
std::vector<AgentQuery> makeAgentQueries(const Tracker& tracker, QuerySource source, bool include_coasting = false);

}  // namespace perception
}  // namespace dh_vlm
