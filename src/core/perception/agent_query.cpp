// Agent queries from tracks with the fixed feature layout of agent_query.h.
#include "dh_vlm/perception/agent_query.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace perception
{
namespace
{
float finiteOr0(double x)
{
  return std::isfinite(x) ? static_cast<float>(x) : 0.0f;
}

float logSize(double x)
{
  // Sizes below 1 cm (degenerate boxes) are floored so the log stays bounded.
  return finiteOr0(std::log(std::max(x, 0.01)));
}

}  // namespace

std::array<float, kAgentFeatureDim> agentFeature(const Track& t, QuerySource source, bool detected_now)
{
  namespace f = agent_feature;
  std::array<float, kAgentFeatureDim> v{};
  const data::Box3d& b = t.box;
  v[f::kCenter + 0] = finiteOr0(b.center.x() / 100.0);
  v[f::kCenter + 1] = finiteOr0(b.center.y() / 100.0);
  v[f::kCenter + 2] = finiteOr0(b.center.z() / 10.0);
  v[f::kLogSize + 0] = logSize(b.l);
  v[f::kLogSize + 1] = logSize(b.w);
  v[f::kLogSize + 2] = logSize(b.h);
  v[f::kYawSinCos + 0] = finiteOr0(std::sin(b.yaw));
  v[f::kYawSinCos + 1] = finiteOr0(std::cos(b.yaw));
  v[f::kVelocity + 0] = finiteOr0(t.velocity.x() / 10.0);
  v[f::kVelocity + 1] = finiteOr0(t.velocity.y() / 10.0);
  v[f::kSpeed] = finiteOr0(t.velocity.norm() / 10.0);
  for (int i = 0; i < kNumClasses; ++i)
  {
    v[f::kClassProbs + i] = finiteOr0(t.class_probs[i]);
  }
  v[f::kScore] = finiteOr0(std::clamp(t.score, 0.0, 1.0));
  v[f::kLogPoints] = finiteOr0(std::log1p(std::max(t.num_points, 0)) / std::log1p(3000.0));
  v[f::kHeightMean] = finiteOr0(t.height_mean / 5.0);
  v[f::kHeightStd] = finiteOr0(t.height_std / 5.0);
  v[f::kAge] = finiteOr0(std::clamp(t.age() / 10.0, 0.0, 1.0));
  v[f::kHits] = std::min(t.hits, 20) / 20.0f;
  v[f::kSource + static_cast<int>(source)] = 1.0f;
  v[f::kRange] = finiteOr0(std::hypot(b.center.x(), b.center.y()) / 100.0);
  v[f::kDetectedNow] = detected_now ? 1.0f : 0.0f;
  return v;
}

AgentQuery makeAgentQuery(const Track& t, QuerySource source, bool detected_now)
{
  AgentQuery q;
  q.track_id = t.confirmed ? t.id : -1;
  q.source = source;
  q.category = data::objectClassName(t.cls);
  q.score = finiteOr0(std::clamp(t.score, 0.0, 1.0));
  q.center = t.box.center;
  q.length = finiteOr0(t.box.l);
  q.width = finiteOr0(t.box.w);
  q.height = finiteOr0(t.box.h);
  q.yaw = finiteOr0(t.box.yaw);
  q.velocity = Eigen::Vector3d(t.velocity.x(), t.velocity.y(), 0.0);
  const std::array<float, kAgentFeatureDim> feature = agentFeature(t, source, detected_now);
  q.feature.assign(feature.begin(), feature.end());
  return q;
}

std::vector<AgentQuery> makeAgentQueries(const Tracker& tracker, QuerySource source, bool include_coasting)
{
  std::vector<AgentQuery> out;
  const std::vector<Track> tracks = tracker.confirmedTracks(include_coasting);
  for (const Track& t : tracks)
  {
    out.push_back(makeAgentQuery(t, source, t.last_seen == tracker.lastStamp()));
  }
  return out;
}

}  // namespace perception
}  // namespace dh_vlm
