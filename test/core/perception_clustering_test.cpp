// The grid-based Euclidean clustering against its O(n^2) reference on random clouds of clumps
// and scattered points, with non-finite points and size limits, and a hand-made case.
#include "dh_vlm/perception/clustering.h"

#include <gtest/gtest.h>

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
    EXPECT_EQ(euclideanClusters(pts, c), euclideanClustersReference(pts, c)) << "trial " << trial;
  }
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
