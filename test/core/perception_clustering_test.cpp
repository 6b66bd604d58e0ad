// The grid-based Euclidean clustering against its O(n^2) reference on random clouds of clumps
// and scattered points, with non-finite points and size limits, and a hand-made case.
#include "dh_vlm/perception/clustering.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

namespace dh_vlm
{
namespace perception
{
namespace
{
TEST(EuclideanClusters, HandMadeChainAndGap)
{
  // A chain with 0.6 m steps is one cluster at 0.7 m; a point 0.8 m beyond its end is not.
  std::vector<Eigen::Vector3f> pts;
  for (int k = 0; k < 5; ++k)
  {
    pts.emplace_back(0.6f * k, 0.0f, 0.0f);
  }
  pts.emplace_back(2.4f + 0.8f, 0.0f, 0.0f);
  pts.emplace_back(std::numeric_limits<float>::quiet_NaN(), 0.0f, 0.0f);
  ClusteringConfig c;
  c.min_points = 1;
  const auto clusters = euclideanClusters(pts, c);
  ASSERT_EQ(clusters.size(), 2u);
  EXPECT_EQ(clusters[0], (std::vector<int>{0, 1, 2, 3, 4}));
  EXPECT_EQ(clusters[1], (std::vector<int>{5}));
  // Size limits drop whole clusters.
  c.min_points = 2;
  EXPECT_EQ(euclideanClusters(pts, c).size(), 1u);
  c.max_points = 4;
  EXPECT_TRUE(euclideanClusters(pts, c).empty());
  EXPECT_TRUE(euclideanClusters({}, c).empty());
}

TEST(EuclideanClusters, ToleranceGrowsWithRange)
{
  // Two points 1.0 m apart at 60 m range: apart at 0.7 m, linked with 0.02 m per metre (1.2 m).
  const std::vector<Eigen::Vector3f> pts = {
      {60.0f, 0.0f, 0.0f}, {61.0f, 0.0f, 0.0f}, {5.0f, 0.0f, 0.0f}, {5.9f, 0.0f, 0.0f}};
  ClusteringConfig c;
  c.min_points = 1;
  EXPECT_EQ(euclideanClusters(pts, c).size(), 4u);
  c.tolerance_per_metre = 0.02;
  const auto clusters = euclideanClusters(pts, c);
  // Near the sensor the 0.7 m floor still holds: 0.9 m apart stays apart.
  ASSERT_EQ(clusters.size(), 3u);
  EXPECT_EQ(clusters[0], (std::vector<int>{0, 1}));
}

TEST(EuclideanClusters, MatchesReferenceOnRandomClouds)
{
  std::mt19937 rng(12);
  std::uniform_real_distribution<float> u(-30.0f, 30.0f), z(-2.0f, 2.0f);
  std::normal_distribution<float> clump(0.0f, 0.5f);
  for (int trial = 0; trial < 20; ++trial)
  {
    std::vector<Eigen::Vector3f> pts;
    const int clumps = 5 + trial;
    for (int c = 0; c < clumps; ++c)
    {
      const Eigen::Vector3f centre(u(rng), u(rng), z(rng));
      const int n = 3 + static_cast<int>(rng() % 40);
      for (int k = 0; k < n; ++k)
      {
        pts.push_back(centre + Eigen::Vector3f(clump(rng), clump(rng), clump(rng)));
      }
    }
    for (int k = 0; k < 200; ++k)
    {
      pts.emplace_back(u(rng), u(rng), z(rng));
    }
    if (trial % 3 == 0)
    {
      pts.emplace_back(std::numeric_limits<float>::infinity(), 0.0f, 0.0f);
    }
    ClusteringConfig c;
    c.tolerance = trial % 2 ? 0.7 : 1.3;
    c.min_points = 1 + trial % 4;
    c.max_points = 20 + 5 * trial;
    c.tolerance_per_metre = trial % 3 == 1 ? 0.03 : 0.0;
    EXPECT_EQ(euclideanClusters(pts, c), euclideanClustersReference(pts, c)) << "trial " << trial;
  }
}

TEST(EuclideanClusters, MatchesReferenceOnSweepWithRangeGrowth)
{
  // A sweep-like cloud out to 140 m with the detector's settings (0.7 m + 0.015 m per metre):
  // near points search their 3 x 3 columns of base-tolerance width, far ones as many columns as
  // their reach spans. Clumps (road users), walls along both sides, sparse far points, and
  // pairs placed just inside and just outside a far point's tolerance.
  std::mt19937 rng(31);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::normal_distribution<float> clump(0.0f, 0.4f);
  std::vector<Eigen::Vector3f> pts;
  for (int c = 0; c < 40; ++c)
  {
    const float r = 3.0f + 137.0f * u(rng), a = 6.2832f * u(rng);
    const Eigen::Vector3f centre(r * std::cos(a), r * std::sin(a), -1.0f + u(rng));
    const int n = 2 + static_cast<int>(rng() % 30);
    for (int k = 0; k < n; ++k)
    {
      pts.push_back(centre + Eigen::Vector3f(clump(rng), clump(rng), 0.5f * clump(rng)));
    }
  }
  for (int k = 0; k < 600; ++k)
  {
    pts.emplace_back(-60.0f + 120.0f * u(rng), k % 2 ? 8.0f : -9.5f, -1.5f + 3.0f * u(rng));
  }
  for (int k = 0; k < 400; ++k)
  {
    const float r = 40.0f + 100.0f * u(rng), a = 6.2832f * u(rng);
    pts.emplace_back(r * std::cos(a), r * std::sin(a), -1.0f + 2.0f * u(rng));
  }
  for (const float r : {60.0f, 90.0f, 120.0f, 139.0f})
  {
    const float t = 0.015f * r;
    pts.emplace_back(r, 1.0f, 0.0f);
    pts.emplace_back(r + 0.98f * t, 1.0f, 0.0f);
    pts.emplace_back(-r, 1.0f, 0.0f);
    pts.emplace_back(-r - 1.05f * t, 1.0f, 0.0f);
  }
  ClusteringConfig c;
  c.tolerance = 0.7;
  c.tolerance_per_metre = 0.015;
  c.min_points = 1;
  c.max_points = 3000;
  const auto clusters = euclideanClusters(pts, c);
  EXPECT_EQ(clusters, euclideanClustersReference(pts, c));
  // The hand-placed far pairs: linked inside the tolerance, apart outside it.
  auto cluster_of = [&](int index)
  {
    for (std::size_t k = 0; k < clusters.size(); ++k)
    {
      if (std::find(clusters[k].begin(), clusters[k].end(), index) != clusters[k].end())
      {
        return static_cast<int>(k);
      }
    }
    return -1;
  };
  const int first_pair = static_cast<int>(pts.size()) - 16;
  for (int k = 0; k < 4; ++k)
  {
    const int i = first_pair + 4 * k;
    EXPECT_EQ(cluster_of(i), cluster_of(i + 1)) << "pair at +x, " << k;
    EXPECT_NE(cluster_of(i + 2), cluster_of(i + 3)) << "pair at -x, " << k;
  }
  // A growth of a metre per metre or more has an unbounded reach: every column is searched.
  c.tolerance_per_metre = 1.2;
  EXPECT_EQ(euclideanClusters(pts, c), euclideanClustersReference(pts, c));
}

TEST(VoxelDownsample, MatchesReferenceAndHandCase)
{
  // Two points in voxel (0,0,0) of a 0.5 m grid, one in (-1,0,0), one in (0,0,1): centroids in
  // voxel order (x index, y, z).
  const std::vector<Eigen::Vector3f> pts = {{0.1f, 0.1f, 0.1f},
                                            {0.3f, 0.2f, 0.4f},
                                            {-0.2f, 0.1f, 0.0f},
                                            {0.2f, 0.2f, 0.7f},
                                            {std::numeric_limits<float>::quiet_NaN(), 0.0f, 0.0f}};
  const auto v = voxelDownsample(pts, 0.5);
  ASSERT_EQ(v.size(), 3u);
  EXPECT_TRUE(v[0].isApprox(Eigen::Vector3f(-0.2f, 0.1f, 0.0f)));
  EXPECT_TRUE(v[1].isApprox(Eigen::Vector3f(0.2f, 0.15f, 0.25f)));
  EXPECT_TRUE(v[2].isApprox(Eigen::Vector3f(0.2f, 0.2f, 0.7f)));
  EXPECT_EQ(voxelDownsample(pts, 0.0).size(), 4u);  // no grid: the finite points

  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-60.0f, 60.0f), z(-3.0f, 3.0f);
  for (const double leaf : {0.3, 0.7})
  {
    std::vector<Eigen::Vector3f> cloud;
    for (int k = 0; k < 20000; ++k)
    {
      // Clumps make voxels with several points; the rest are mostly alone in theirs.
      const Eigen::Vector3f p(u(rng), u(rng), z(rng));
      cloud.push_back(p);
      if (k % 4 == 0)
      {
        cloud.push_back(p + Eigen::Vector3f(0.05f, -0.03f, 0.02f));
      }
    }
    EXPECT_EQ(voxelDownsample(cloud, leaf), voxelDownsampleReference(cloud, leaf)) << leaf;
  }
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
