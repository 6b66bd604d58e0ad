// Agent queries: message fields from a confirmed track and the documented feature layout.
#include "dh_vlm/perception/agent_query.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
Detection car(double x, double y)
{
  Detection d;
  d.box.center = Eigen::Vector3d(x, y, -1.0);
  d.box.l = 4.5;
  d.box.w = 1.8;
  d.box.h = 1.5;
  d.box.yaw = 0.0;
  d.cls = data::ObjectClass::kCar;
  d.class_probs[classIndex(data::ObjectClass::kCar)] = 0.9f;
  d.class_probs[classIndex(data::ObjectClass::kVan)] = 0.1f;
  d.score = 0.8;
  d.num_points = 200;
  d.height_mean = 0.9;
  d.height_std = 0.4;
  return d;
}

TEST(AgentQuery, FieldsAndLayoutFromATrack)
{
  Tracker tracker;
  for (int k = 0; k < 20; ++k)
  {
    tracker.update(0.1 * k, {car(10.0 + 0.5 * k, 20.0)});  // 5 m/s along +x
  }
  const std::vector<AgentQuery> qs = makeAgentQueries(tracker, QuerySource::kInfrastructure);
  ASSERT_EQ(qs.size(), 1u);
  const AgentQuery& q = qs[0];
  EXPECT_EQ(q.track_id, 0);
  EXPECT_EQ(q.source, QuerySource::kInfrastructure);
  EXPECT_EQ(q.category, "Car");
  EXPECT_NEAR(q.center.x(), 19.5, 0.05);
  EXPECT_NEAR(q.velocity.x(), 5.0, 0.05);
  EXPECT_NEAR(q.length, 4.5, 1e-5);
  ASSERT_EQ(q.feature.size(), static_cast<std::size_t>(kAgentFeatureDim));
  namespace f = agent_feature;
  EXPECT_NEAR(q.feature[f::kCenter + 0], 0.195, 1e-3);
  EXPECT_NEAR(q.feature[f::kCenter + 1], 0.2, 1e-3);
  EXPECT_NEAR(q.feature[f::kLogSize + 0], std::log(4.5), 1e-5);
  EXPECT_NEAR(q.feature[f::kYawSinCos + 1], 1.0, 1e-5);
  EXPECT_NEAR(q.feature[f::kVelocity + 0], 0.5, 1e-2);
  EXPECT_NEAR(q.feature[f::kSpeed], 0.5, 1e-2);
  EXPECT_NEAR(q.feature[f::kClassProbs + 0], 0.9, 1e-5);
  EXPECT_NEAR(q.feature[f::kClassProbs + 2], 0.1, 1e-5);
  EXPECT_NEAR(q.feature[f::kScore], 0.8, 1e-5);
  EXPECT_NEAR(q.feature[f::kLogPoints], std::log1p(200.0) / std::log1p(3000.0), 1e-5);
  EXPECT_NEAR(q.feature[f::kHeightMean], 0.18, 1e-5);
  EXPECT_NEAR(q.feature[f::kAge], 0.19, 1e-5);
  EXPECT_NEAR(q.feature[f::kHits], 1.0, 1e-5);
  EXPECT_EQ(q.feature[f::kSource + 0], 0.0f);
  EXPECT_EQ(q.feature[f::kSource + 1], 1.0f);
  EXPECT_EQ(q.feature[f::kSource + 2], 0.0f);
  EXPECT_NEAR(q.feature[f::kRange], std::hypot(19.5, 20.0) / 100.0, 1e-3);
  EXPECT_EQ(q.feature[f::kDetectedNow], 1.0f);

  tracker.update(2.1, {});  // a sweep without it: coasting
  EXPECT_TRUE(makeAgentQueries(tracker, QuerySource::kVehicle).empty());
  const std::vector<AgentQuery> coasting = makeAgentQueries(tracker, QuerySource::kVehicle, true);
  ASSERT_EQ(coasting.size(), 1u);
  EXPECT_EQ(coasting[0].feature[f::kDetectedNow], 0.0f);
  EXPECT_EQ(coasting[0].feature[f::kSource + 0], 1.0f);
}

TEST(AgentQuery, NonFiniteInputGivesFiniteFeature)
{
  Track t;
  t.box.center = Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 1.0, 0.0);
  t.box.l = std::numeric_limits<double>::infinity();
  t.box.w = 0.0;
  t.score = std::numeric_limits<double>::quiet_NaN();
  const std::array<float, kAgentFeatureDim> v = agentFeature(t, QuerySource::kFused, true);
  for (float x : v)
  {
    EXPECT_TRUE(std::isfinite(x));
  }
  EXPECT_EQ(makeAgentQuery(t, QuerySource::kFused).track_id, -1);  // not confirmed
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
