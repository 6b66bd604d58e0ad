// Cluster statistics of cloud_stats: a hand-built sweep (level road plus five objects whose
// footprint classes, height bands and point counts are known by construction), the grid
// Euclidean clustering against the plain all-pairs reference, a sloped road staying ground.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include "dh_vlm/data/cloud_clusters.h"
#include "dh_vlm/data/cloud_stats.h"

using namespace dh_vlm::data;

namespace
{
constexpr float kRoad = -1.7f;

// Road points every 0.25 m over [-30, 30] x [-30, 30] at z = kRoad (+ slope * x).
void addRoad(PointCloud& c, double slope = 0.0)
{
  for (int i = -120; i <= 120; ++i)
  {
    for (int j = -120; j <= 120; ++j)
    {
      const double x = 0.25 * i;
      c.points.emplace_back(static_cast<float>(x), static_cast<float>(0.25 * j), static_cast<float>(kRoad + slope * x));
    }
  }
}

// Points on a grid filling an upright box from 0.3 m above `base` (above the clearance, so all
// of them count) to `top` above it, about 0.2 m apart: returns how many were added.
int addBlock(PointCloud& c, double cx, double cy, double l, double w, double top, double base = kRoad)
{
  int n = 0;
  const int nl = std::max(1, static_cast<int>(std::round(l / 0.2)));
  const int nw = std::max(1, static_cast<int>(std::round(w / 0.2)));
  const int nh = std::max(1, static_cast<int>(std::round((top - 0.3) / 0.2)));
  for (int a = 0; a <= nl; ++a)
  {
    for (int b = 0; b <= nw; ++b)
    {
      for (int h = 0; h <= nh; ++h)
      {
        c.points.emplace_back(static_cast<float>(cx - l / 2 + l * a / nl), static_cast<float>(cy - w / 2 + w * b / nw),
                              static_cast<float>(base + 0.3 + (top - 0.3) * h / nh));
        ++n;
      }
    }
  }
  return n;
}

struct Scene
{
  PointCloud cloud;
  std::vector<int> sizes;  // points per object, in the order built
};

// Five objects, each far (> 3 m) from the others:
//  pole   0.2 x 0.2, 3.0 m : footprint 0.28 (< 0.5),  height 3.0 (2.5-5)
//  bin    1.0 x 1.0, 0.8 m : footprint 1.41 (0.5-2),  height 0.8 (< 1)
//  car    4.0 x 1.8, 1.5 m : footprint 4.4  (2-6),    height 1.5 (1-2.5)
//  wall  10.0 x 0.2, 6.0 m : footprint 10.0 (>= 6),   height 6.0 (>= 5)
//  bush   1.2 x 1.2, 2.0 m : footprint 1.70 (0.5-2),  height 2.0 (1-2.5)
// (footprint: largest extent over 8 directions, the diagonal for squares, l for long boxes.)
Scene scene()
{
  Scene s;
  addRoad(s.cloud);
  s.sizes.push_back(addBlock(s.cloud, 5.0, 5.0, 0.2, 0.2, 3.0));
  s.sizes.push_back(addBlock(s.cloud, -6.0, 4.0, 1.0, 1.0, 0.8));
  s.sizes.push_back(addBlock(s.cloud, 10.0, -8.0, 4.0, 1.8, 1.5));
  s.sizes.push_back(addBlock(s.cloud, -12.0, -12.0, 10.0, 0.2, 6.0));
  s.sizes.push_back(addBlock(s.cloud, 15.0, 15.0, 1.2, 1.2, 2.0));
  // Two stray points in the air: fewer than min_points, no cluster.
  s.cloud.points.emplace_back(0.0f, 20.0f, 1.0f);
  s.cloud.points.emplace_back(0.1f, 20.0f, 1.0f);
  return s;
}
}  // namespace

TEST(DataCloudClusters, HandBuiltSweepByFootprintAndHeight)
{
  const Scene s = scene();
  const auto clusters = clusterCloud(s.cloud, ClusterParams());
  ASSERT_EQ(clusters.size(), 5u);
  // Clusters come in the order of their first point, i.e. the order the objects were built.
  const int want_class[5] = {0, 1, 2, 3, 1};
  const int want_band[5] = {2, 0, 1, 3, 1};
  const double want_footprint[5] = {std::hypot(0.2, 0.2), std::hypot(1.0, 1.0), 0.0, 10.0, std::hypot(1.2, 1.2)};
  for (int k = 0; k < 5; ++k)
  {
    EXPECT_EQ(static_cast<int>(clusters[k].indices.size()), s.sizes[k]) << k;
    EXPECT_EQ(footprintClass(clusters[k].footprint), want_class[k]) << k << " footprint " << clusters[k].footprint;
    EXPECT_EQ(heightBand(clusters[k].height), want_band[k]) << k << " height " << clusters[k].height;
    if (want_footprint[k] > 0.0)
    {
      EXPECT_NEAR(clusters[k].footprint, want_footprint[k], 1e-4) << k;
    }
  }
  // The car's footprint: its extent along 22.5 deg, the direction closest to its diagonal
  // (4.4 m at 24.2 deg): 4 cos 22.5 + 1.8 sin 22.5.
  EXPECT_NEAR(clusters[2].footprint, 4.0 * std::cos(M_PI / 8) + 1.8 * std::sin(M_PI / 8), 1e-4);
  EXPECT_NEAR(clusters[3].height, 6.0, 1e-4);
  EXPECT_NEAR(clusters[1].height, 0.8, 1e-4);

  CloudStatsAccumulator acc("vehicle");
  acc.addCloud(s.cloud, "uint8");
  acc.addCloud(s.cloud, "uint8");
  const SideCloudStats st = acc.finish();
  EXPECT_DOUBLE_EQ(st.clusters_per_sweep, 5.0);
  const double by_f[4] = {1, 2, 1, 1};
  const double by_h[4] = {1, 2, 1, 1};
  for (int k = 0; k < 4; ++k)
  {
    EXPECT_DOUBLE_EQ(st.clusters_by_footprint[k], by_f[k]) << k;
    EXPECT_DOUBLE_EQ(st.clusters_by_height[k], by_h[k]) << k;
  }
  EXPECT_DOUBLE_EQ(st.clusters_by_footprint_height[1][0], 1.0);  // the bin
  EXPECT_DOUBLE_EQ(st.clusters_by_footprint_height[1][1], 1.0);  // the bush
  EXPECT_DOUBLE_EQ(st.clusters_by_footprint_height[0][2], 1.0);  // the pole
  EXPECT_DOUBLE_EQ(st.clusters_by_footprint_height[1][2], 0.0);
  // Points per cluster over both sweeps: each size twice; percentiles by linear interpolation.
  std::vector<double> sizes;
  for (int v : s.sizes)
  {
    sizes.push_back(v);
    sizes.push_back(v);
  }
  std::sort(sizes.begin(), sizes.end());
  auto pct = [&](double p)
  {
    const double pos = p / 100.0 * (sizes.size() - 1);
    const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
    return sizes[lo] + (pos - lo) * (sizes[std::min(lo + 1, sizes.size() - 1)] - sizes[lo]);
  };
  ASSERT_EQ(st.cluster_points_percentiles.size(), 3u);
  EXPECT_NEAR(st.cluster_points_percentiles[0], pct(10), 1e-3);
  EXPECT_NEAR(st.cluster_points_percentiles[1], pct(50), 1e-3);
  EXPECT_NEAR(st.cluster_points_percentiles[2], pct(90), 1e-3);
  int in_objects = 0;
  for (int v : s.sizes)
  {
    in_objects += v;
  }
  EXPECT_NEAR(st.clustered_fraction, static_cast<double>(in_objects) / s.cloud.size(), 1e-12);
}

TEST(DataCloudClusters, RangeLimitAndToleranceSplit)
{
  const Scene s = scene();
  ClusterParams p;
  // The wall (centre 17 m away, nearest end ~10 m) and the bush (21 m) partly or wholly beyond
  // 16 m: the bush is gone, the wall is cut to its near part.
  p.max_range = 16.0;
  const auto near = clusterCloud(s.cloud, p);
  ASSERT_EQ(near.size(), 4u);
  EXPECT_LT(near[3].indices.size(), static_cast<std::size_t>(s.sizes[3]));
  // Grid points 0.17-0.2 m apart do not join at a tolerance of 0.15 m: every object falls apart
  // into single points, below min_points.
  ClusterParams tight;
  tight.tolerance = 0.15;
  EXPECT_TRUE(clusterCloud(s.cloud, tight).empty());
}

TEST(DataCloudClusters, SlopedRoadStaysGround)
{
  PointCloud c;
  addRoad(c, 0.01);  // 1 % grade: 0.6 m of height change over the 60 m square
  EXPECT_TRUE(clusterCloud(c, ClusterParams()).empty());
  // A block standing on the slope at x = 20 m (road there 0.2 m above kRoad) is all object,
  // 1.2 m above the lowest road of its +-2.5 m window (0.02 m lower) give or take a grid step.
  const int n = addBlock(c, 20.0, 0.0, 0.6, 0.6, 1.2, kRoad + 0.2);
  const auto clusters = clusterCloud(c, ClusterParams());
  ASSERT_EQ(clusters.size(), 1u);
  EXPECT_EQ(static_cast<int>(clusters[0].indices.size()), n);
  EXPECT_NEAR(clusters[0].height, 1.2 + 0.02, 0.011);
  EXPECT_EQ(heightBand(clusters[0].height), 1);
}

TEST(DataCloudClusters, GridClusteringEqualsThePlainReference)
{
  std::mt19937_64 gen(7);
  auto uniform = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(gen); };
  auto normal = [&](double sigma) { return std::normal_distribution<double>(0.0, sigma)(gen); };
  for (int trial = 0; trial < 4; ++trial)
  {
    std::vector<Eigen::Vector3f> pts;
    // Blobs of random points plus uniform noise: chains of all lengths.
    for (int b = 0; b < 12; ++b)
    {
      const Eigen::Vector3f c(static_cast<float>(uniform(-20, 20)), static_cast<float>(uniform(-20, 20)),
                              static_cast<float>(uniform(-2, 3)));
      const int n = 1 + static_cast<int>(uniform(0, 40));
      for (int k = 0; k < n; ++k)
      {
        pts.push_back(c + Eigen::Vector3f(static_cast<float>(normal(0.6)), static_cast<float>(normal(0.6)),
                                          static_cast<float>(normal(0.6))));
      }
    }
    for (int k = 0; k < 200; ++k)
    {
      pts.emplace_back(static_cast<float>(uniform(-25, 25)), static_cast<float>(uniform(-25, 25)),
                       static_cast<float>(uniform(-2, 4)));
    }
    const double tol = 0.3 + 0.2 * trial;
    const auto fast = euclideanClusters(pts, tol);
    const auto plain = euclideanClustersPlain(pts, tol);
    EXPECT_EQ(fast, plain) << "trial " << trial;
    EXPECT_LT(fast.size(), pts.size());  // some points joined
  }
}
