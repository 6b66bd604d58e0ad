// Cluster features computed by hand on small point sets: extents, height bands, edge fill,
// linearity and density; the box's heading does not change them; non-finite points are
// skipped and no point gives zeros.
#include "dh_vlm/perception/cluster_features.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
// Four corners of a 2 x 1 m rectangle at x 10..12, y 0..1, and one point at its centre.
std::vector<Eigen::Vector3f> handCluster()
{
  return {{10.0f, 0.0f, 0.0f}, {10.0f, 1.0f, 0.5f}, {12.0f, 0.0f, 1.0f}, {12.0f, 1.0f, 2.0f}, {11.0f, 0.5f, 0.4f}};
}

data::Box3d handBox()
{
  data::Box3d b;
  b.center = Eigen::Vector3d(11.0, 0.5, 1.0);
  b.l = 2.0;
  b.w = 1.0;
  b.h = 2.0;
  b.yaw = 0.0;
  return b;
}

void expectHandFeatures(const ClusterFeatureVector& f)
{
  EXPECT_FLOAT_EQ(f[kFeatLength], 2.0f);
  EXPECT_FLOAT_EQ(f[kFeatWidth], 1.0f);
  EXPECT_FLOAT_EQ(f[kFeatHeight], 2.0f);
  EXPECT_FLOAT_EQ(f[kFeatLogPoints], static_cast<float>(std::log(5.0)));
  EXPECT_FLOAT_EQ(f[kFeatRange], static_cast<float>(std::sqrt(121.25)));
  EXPECT_NEAR(f[kFeatBottomGap], 0.0, 1e-6);
  EXPECT_NEAR(f[kFeatTopHeight], 2.0, 1e-6);
  // Heights 0, 0.5, 1, 2, 0.4 above the ground.
  EXPECT_FLOAT_EQ(f[kFeatBand0], 0.2f);
  EXPECT_FLOAT_EQ(f[kFeatBand1], 0.4f);
  EXPECT_FLOAT_EQ(f[kFeatBand2], 0.2f);
  EXPECT_FLOAT_EQ(f[kFeatBand3], 0.0f);
  EXPECT_FLOAT_EQ(f[kFeatBand4], 0.2f);
  EXPECT_FLOAT_EQ(f[kFeatBand5], 0.0f);
  EXPECT_NEAR(f[kFeatHeightMean], 0.78, 1e-6);
  EXPECT_NEAR(f[kFeatHeightStd], std::sqrt(5.41 / 5 - 0.78 * 0.78), 1e-6);
  // The corners lie on the edges, the centre point 0.5 m inside (half the width).
  EXPECT_NEAR(f[kFeatEdgeFill], 0.8, 1e-6);
  EXPECT_NEAR(f[kFeatEdgeDistance], (0.5 / 5) / 0.5, 1e-5);
  // BEV covariance diag(0.8, 0.2).
  EXPECT_NEAR(f[kFeatLinearity], 0.75, 1e-6);
  EXPECT_NEAR(f[kFeatDensity], 5.0 / (2.0 * 2.0) * 1.2125, 1e-5);
  EXPECT_FLOAT_EQ(f[kFeatSensorHeight], 1.9f);
}

TEST(ClusterFeatures, HandComputed)
{
  expectHandFeatures(clusterFeatures(handCluster(), handBox(), 0.0, 1.9));
}

TEST(ClusterFeatures, NonFinitePointsAreSkipped)
{
  std::vector<Eigen::Vector3f> pts = handCluster();
  pts.emplace_back(std::numeric_limits<float>::quiet_NaN(), 1.0f, 1.0f);
  pts.emplace_back(1.0f, std::numeric_limits<float>::infinity(), 1.0f);
  expectHandFeatures(clusterFeatures(pts, handBox(), 0.0, 1.9));
}

TEST(ClusterFeatures, TurnedBoxAndPointsGiveTheSameShapeFeatures)
{
  // Rotate points and box by 90 deg about the sensor: only the frame changes.
  std::vector<Eigen::Vector3f> pts;
  for (const Eigen::Vector3f& p : handCluster())
  {
    pts.emplace_back(-p.y(), p.x(), p.z());
  }
  data::Box3d b = handBox();
  b.center = Eigen::Vector3d(-0.5, 11.0, 1.0);
  b.yaw = M_PI / 2;
  expectHandFeatures(clusterFeatures(pts, b, 0.0, 1.9));
}

TEST(ClusterFeatures, GroundAndHeightsAreRelative)
{
  // The same cluster 3 m higher over a ground 3 m higher: nothing changes.
  std::vector<Eigen::Vector3f> pts = handCluster();
  for (Eigen::Vector3f& p : pts)
  {
    p.z() += 3.0f;
  }
  data::Box3d b = handBox();
  b.center.z() += 3.0;
  expectHandFeatures(clusterFeatures(pts, b, 3.0, 1.9));
  // A cluster floating 1 m above the ground: its lowest point's gap.
  const ClusterFeatureVector f = clusterFeatures(handCluster(), handBox(), -1.0, 1.9);
  EXPECT_NEAR(f[kFeatBottomGap], 1.0, 1e-6);
  EXPECT_NEAR(f[kFeatTopHeight], 3.0, 1e-6);
  EXPECT_FLOAT_EQ(f[kFeatBand0], 0.0f);
}

TEST(ClusterFeatures, NoPointGivesZerosAndNamesMatch)
{
  const ClusterFeatureVector f = clusterFeatures({}, handBox(), 0.0, 1.9);
  for (float v : f)
  {
    EXPECT_EQ(v, 0.0f);
  }
  EXPECT_EQ(clusterFeatureNames().size(), static_cast<std::size_t>(kNumClusterFeatures));
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
