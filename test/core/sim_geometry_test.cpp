// Tests of the simulation's random numbers and geometry against independent references:
// the standard's mt19937_64 check value, sample statistics, brute-force sampling for the
// rectangle tests and ray marching for the analytic ray/box intersection.
#include "dh_vlm/sim/geometry.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/rng.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

using dh_vlm::sim::Path2;
using dh_vlm::sim::Rect2;
using dh_vlm::sim::Rng;

TEST(SimRng, EngineMatchesTheStandardCheckValue)
{
  // [rand.predef]: the 10000th output of a default-constructed mt19937_64 (seed 5489).
  Rng rng(5489u);
  std::uint64_t v = 0;
  for (int i = 0; i < 10000; ++i)
  {
    v = rng.bits();
  }
  EXPECT_EQ(v, 9981545732273789042ULL);
}

TEST(SimRng, DistributionsHaveTheirMoments)
{
  Rng rng(42);
  const int n = 200000;
  double sum = 0.0;
  double sum2 = 0.0;
  double usum = 0.0;
  std::vector<int> counts(6, 0);
  for (int i = 0; i < n; ++i)
  {
    const double x = rng.normal();
    sum += x;
    sum2 += x * x;
    const double u = rng.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    usum += u;
    const int k = rng.integer(-2, 3);
    ASSERT_GE(k, -2);
    ASSERT_LE(k, 3);
    ++counts[k + 2];
  }
  EXPECT_NEAR(sum / n, 0.0, 0.01);
  EXPECT_NEAR(sum2 / n, 1.0, 0.015);
  EXPECT_NEAR(usum / n, 0.5, 0.005);
  for (int c : counts)
  {
    EXPECT_NEAR(static_cast<double>(c) / n, 1.0 / 6.0, 0.006);
  }
}

TEST(SimRng, SameSeedSameStream)
{
  Rng a(7);
  Rng b(7);
  Rng c(8);
  bool differs = false;
  for (int i = 0; i < 100; ++i)
  {
    const double x = a.normal(1.0, 2.0);
    EXPECT_EQ(x, b.normal(1.0, 2.0));
    differs = differs || x != c.normal(1.0, 2.0);
  }
  EXPECT_TRUE(differs);
}

TEST(SimGeometry, PathArcLengthAndProjection)
{
  const Path2 p({{0.0, 0.0}, {10.0, 0.0}, {10.0, 5.0}});
  EXPECT_DOUBLE_EQ(p.length(), 15.0);
  EXPECT_NEAR(p.pointAt(12.0).x(), 10.0, 1e-12);
  EXPECT_NEAR(p.pointAt(12.0).y(), 2.0, 1e-12);
  EXPECT_NEAR(p.headingAt(3.0), 0.0, 1e-12);
  EXPECT_NEAR(p.headingAt(11.0), M_PI / 2.0, 1e-12);
  // Beyond the end the last segment continues.
  EXPECT_NEAR(p.pointAt(17.0).y(), 7.0, 1e-12);
  EXPECT_NEAR(p.project(Eigen::Vector2d(4.0, -3.0)), 4.0, 1e-12);
  EXPECT_NEAR(p.project(Eigen::Vector2d(12.0, 4.0)), 14.0, 1e-12);
  // A quarter circle of radius 10 has curvature 0.1.
  std::vector<Eigen::Vector2d> arc;
  for (int i = 0; i <= 90; ++i)
  {
    const double a = i * M_PI / 180.0;
    arc.emplace_back(10.0 * std::cos(a), 10.0 * std::sin(a));
  }
  EXPECT_NEAR(Path2(arc).curvatureAt(7.0), 0.1, 0.002);
}

namespace
{
bool insideRect(const Eigen::Vector2d& p, const Rect2& r)
{
  const Eigen::Vector2d d = p - r.center;
  const double x = std::cos(r.yaw) * d.x() + std::sin(r.yaw) * d.y();
  const double y = -std::sin(r.yaw) * d.x() + std::cos(r.yaw) * d.y();
  return std::fabs(x) <= r.l / 2.0 && std::fabs(y) <= r.w / 2.0;
}

// Reference overlap test: dense point sampling of a over the inside of b.
bool sampledOverlap(const Rect2& a, const Rect2& b)
{
  const int n = 60;
  for (int i = 0; i <= n; ++i)
  {
    for (int j = 0; j <= n; ++j)
    {
      const double x = (static_cast<double>(i) / n - 0.5) * a.l;
      const double y = (static_cast<double>(j) / n - 0.5) * a.w;
      const Eigen::Vector2d p = a.center + Eigen::Vector2d(std::cos(a.yaw) * x - std::sin(a.yaw) * y,
                                                           std::sin(a.yaw) * x + std::cos(a.yaw) * y);
      if (insideRect(p, b))
      {
        return true;
      }
    }
  }
  return false;
}
}  // namespace

TEST(SimGeometry, RectangleOverlapAgreesWithSampling)
{
  Rng rng(3);
  int overlaps = 0;
  int checked = 0;
  for (int k = 0; k < 400; ++k)
  {
    const Rect2 a{
        {rng.uniform(-3, 3), rng.uniform(-3, 3)}, rng.uniform(-M_PI, M_PI), rng.uniform(0.5, 5), rng.uniform(0.5, 2.5)};
    const Rect2 b{
        {rng.uniform(-3, 3), rng.uniform(-3, 3)}, rng.uniform(-M_PI, M_PI), rng.uniform(0.5, 5), rng.uniform(0.5, 2.5)};
    const bool sat = dh_vlm::sim::rectsOverlap(a, b);
    const bool ref = sampledOverlap(a, b) || sampledOverlap(b, a);
    // Sampling misses only slivers thinner than its grid; skip the near-touching cases.
    const bool margin_in = dh_vlm::sim::rectsOverlap(a, b, -0.06);
    const bool margin_out = dh_vlm::sim::rectsOverlap(a, b, 0.06);
    if (margin_in != margin_out)
    {
      continue;
    }
    ++checked;
    overlaps += sat ? 1 : 0;
    EXPECT_EQ(sat, ref) << k;
  }
  EXPECT_GT(checked, 300);
  EXPECT_GT(overlaps, 50);
  EXPECT_LT(overlaps, checked - 50);
}

TEST(SimGeometry, PointRectDistanceByHand)
{
  const Rect2 r{{1.0, 2.0}, M_PI / 2.0, 4.0, 2.0};  // spans x in [0, 2], y in [0, 4]
  EXPECT_NEAR(dh_vlm::sim::pointRectDistance({1.0, 2.0}, r), 0.0, 1e-12);
  EXPECT_NEAR(dh_vlm::sim::pointRectDistance({5.0, 2.0}, r), 3.0, 1e-12);
  EXPECT_NEAR(dh_vlm::sim::pointRectDistance({5.0, 8.0}, r), 5.0, 1e-12);
  EXPECT_NEAR(dh_vlm::sim::segmentDistance({0, 0}, {2, 2}, {0, 2}, {2, 0}), 0.0, 1e-12);
  EXPECT_NEAR(dh_vlm::sim::segmentDistance({0, 0}, {2, 0}, {0, 1}, {2, 1}), 1.0, 1e-12);
}

TEST(SimLidar, SlabIntersectionMatchesRayMarching)
{
  Rng rng(11);
  int hits = 0;
  for (int k = 0; k < 300; ++k)
  {
    dh_vlm::data::Box3d box;
    box.center = Eigen::Vector3d(rng.uniform(5, 15), rng.uniform(-4, 4), rng.uniform(0.5, 2.0));
    box.l = rng.uniform(0.5, 8);
    box.w = rng.uniform(0.5, 3);
    box.h = rng.uniform(0.5, 3);
    box.yaw = rng.uniform(-M_PI, M_PI);
    const Eigen::Vector3d origin(0.0, 0.0, rng.uniform(0.5, 2.5));
    const Eigen::Vector3d dir = (Eigen::Vector3d(box.center.x(), box.center.y(), box.center.z()) - origin +
                                 Eigen::Vector3d(rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)))
                                    .normalized();
    double t = 0.0;
    const bool hit = dh_vlm::sim::LidarSimulator::intersectBox(origin, dir, box, t);
    // Reference: march along the ray in 1 mm steps.
    double t_ref = -1.0;
    for (double s = 0.0; s < 40.0; s += 0.001)
    {
      const Eigen::Vector3d p = origin + dir * s - box.center;
      const double x = std::cos(box.yaw) * p.x() + std::sin(box.yaw) * p.y();
      const double y = -std::sin(box.yaw) * p.x() + std::cos(box.yaw) * p.y();
      if (std::fabs(x) <= box.l / 2 && std::fabs(y) <= box.w / 2 && std::fabs(p.z()) <= box.h / 2)
      {
        t_ref = s;
        break;
      }
    }
    if (t_ref >= 0.0)
    {
      ++hits;
      ASSERT_TRUE(hit) << k;
      EXPECT_NEAR(t, t_ref, 0.0015) << k;
    }
    else if (hit)
    {
      // A miss by marching can only be a graze thinner than the step.
      double t_exit = t;
      while (t_exit < 40.0)
      {
        const Eigen::Vector3d p = origin + dir * t_exit - box.center;
        const double x = std::cos(box.yaw) * p.x() + std::sin(box.yaw) * p.y();
        const double y = -std::sin(box.yaw) * p.x() + std::cos(box.yaw) * p.y();
        if (!(std::fabs(x) <= box.l / 2 + 1e-9 && std::fabs(y) <= box.w / 2 + 1e-9 &&
              std::fabs(p.z()) <= box.h / 2 + 1e-9))
        {
          break;
        }
        t_exit += 0.0001;
      }
      EXPECT_LT(t_exit - t, 0.002) << k;
    }
  }
  EXPECT_GT(hits, 100);
}
