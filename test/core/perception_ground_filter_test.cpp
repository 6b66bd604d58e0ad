// Ground filter on a tilted road and on a kerb step, seen from the vehicle roof LiDAR height
// (1.95 m) and from the roadside virtual-LiDAR frame (1.7 m), with no height configured.
#include "dh_vlm/perception/ground_filter.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>

namespace dh_vlm
{
namespace perception
{
namespace
{
using Surface = std::function<double(double, double)>;

struct Scene
{
  std::vector<Eigen::Vector3f> points;
  std::vector<char> truth_ground;
  std::vector<char> truth_object;  // object points more than 0.25 m above the ground
};

// Ground samples at random positions in a ring around the sensor, denser near it as a LiDAR's.
void addGround(Scene& s, const Surface& z, int n, std::mt19937& rng)
{
  std::uniform_real_distribution<double> az(-M_PI, M_PI);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.02);
  for (int i = 0; i < n; ++i)
  {
    const double r = 3.0 * std::pow(60.0 / 3.0, u(rng));
    const double a = az(rng);
    const double x = r * std::cos(a), y = r * std::sin(a);
    s.points.emplace_back(x, y, z(x, y) + noise(rng));
    s.truth_ground.push_back(1);
    s.truth_object.push_back(0);
  }
}

// The faces of an axis-aligned box standing on the surface.
void addBox(Scene& s, const Surface& z, double cx, double cy, double l, double w, double h, std::mt19937& rng)
{
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  const double base = z(cx, cy);
  for (int i = 0; i < 1500; ++i)
  {
    double x = cx + u(rng) * l, y = cy + u(rng) * w;
    const int face = i % 3;
    if (face == 0)
    {
      x = cx - l / 2;  // face towards a sensor at the origin
    }
    else if (face == 1)
    {
      y = cy - std::copysign(w / 2, cy);
    }
    const double zz = face == 2 ? base + h : base + (u(rng) + 0.5) * h;
    s.points.emplace_back(x, y, zz);
    s.truth_ground.push_back(0);
    s.truth_object.push_back(zz - base > 0.25);
  }
}

void expectSegmentation(const Scene& s, double min_ground_recall, double min_object_recall)
{
  GroundFilter filter;
  GroundModel model;
  const std::vector<std::uint8_t> g = filter.segment(s.points, &model);
  ASSERT_EQ(g.size(), s.points.size());
  int ground = 0, ground_hit = 0, object = 0, object_kept = 0;
  for (std::size_t i = 0; i < g.size(); ++i)
  {
    if (s.truth_ground[i])
    {
      ++ground;
      ground_hit += g[i];
    }
    if (s.truth_object[i])
    {
      ++object;
      object_kept += !g[i];
    }
  }
  EXPECT_GE(static_cast<double>(ground_hit) / ground, min_ground_recall);
  EXPECT_GE(static_cast<double>(object_kept) / object, min_object_recall);
}

TEST(GroundFilter, TiltedPlaneFromBothSensorHeights)
{
  for (const double sensor_height : {1.95, 1.7})
  {
    for (const double slope_deg : {0.0, 4.0, 7.0})
    {
      SCOPED_TRACE("height " + std::to_string(sensor_height) + " slope " + std::to_string(slope_deg));
      const double g = std::tan(slope_deg * M_PI / 180.0);
      const Surface road = [=](double x, double y) { return -sensor_height + g * (0.8 * x + 0.6 * y); };
      std::mt19937 rng(7);
      Scene s;
      addGround(s, road, 30000, rng);
      addBox(s, road, 15.0, 4.0, 4.5, 1.8, 1.5, rng);     // car
      addBox(s, road, -20.0, -8.0, 10.0, 2.5, 3.5, rng);  // truck
      addBox(s, road, 8.0, -3.0, 0.6, 0.6, 1.7, rng);     // pedestrian
      expectSegmentation(s, 0.99, 0.97);
      GroundModel model;
      GroundFilter().segment(s.points, &model);
      EXPECT_NEAR(model.planeHeightAt(0.0, 0.0), -sensor_height, 0.05);
      EXPECT_NEAR(model.heightAt(30.0, 10.0), road(30.0, 10.0), 0.2);
    }
  }
}

TEST(GroundFilter, KerbStepStaysGroundAndObjectsOnItDoNot)
{
  // Road at -1.7 m, a 0.15 m kerb at y = 6 m, sidewalk behind it with a person and a cone.
  const Surface street = [](double, double y) { return y < 6.0 ? -1.7 : -1.55; };
  std::mt19937 rng(3);
  Scene s;
  addGround(s, street, 30000, rng);
  for (int i = 0; i < 400; ++i)  // the kerb face
  {
    s.points.emplace_back(-40.0 + 0.2 * i, 6.0, -1.7 + 0.15 * (i % 4) / 3.0);
    s.truth_ground.push_back(0);
    s.truth_object.push_back(0);
  }
  addBox(s, street, 10.0, 9.0, 0.6, 0.6, 1.7, rng);
  addBox(s, street, -6.0, 7.5, 0.4, 0.4, 0.7, rng);
  addBox(s, street, 20.0, 2.0, 4.5, 1.8, 1.5, rng);
  expectSegmentation(s, 0.99, 0.97);
  // The sidewalk's own points: ground.
  GroundFilter filter;
  const std::vector<std::uint8_t> g = filter.segment(s.points);
  int walk = 0, walk_ground = 0;
  for (std::size_t i = 0; i < s.points.size(); ++i)
  {
    if (s.truth_ground[i] && s.points[i].y() > 6.5)
    {
      ++walk;
      walk_ground += g[i];
    }
  }
  EXPECT_GE(static_cast<double>(walk_ground) / walk, 0.99);
}

TEST(GroundFilter, MatchesReferenceOnSweeps)
{
  // segment() (dense fit grid, counting sort of the scan cells) against segmentReference()
  // (hash map, comparison sort): identical labels, plane and ground heights, on sloped and kerbed
  // streets out to 140 m with objects, and with a ray width and cell size that take the
  // comparison-sort fallback and the hash-map fallback inside segment().
  const Surface road = [](double x, double y) { return -1.9 + 0.05 * (0.8 * x + 0.6 * y) + (y > 7 ? 0.15 : 0.0); };
  std::mt19937 rng(17);
  Scene s;
  addGround(s, road, 25000, rng);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int k = 0; k < 3000; ++k)
  {
    const double r = 60.0 + 80.0 * u(rng), a = 2 * M_PI * u(rng);
    s.points.emplace_back(r * std::cos(a), r * std::sin(a), road(r * std::cos(a), r * std::sin(a)) + 0.3 * u(rng));
  }
  addBox(s, road, 15.0, 4.0, 4.5, 1.8, 1.5, rng);
  addBox(s, road, -20.0, -8.0, 10.0, 2.5, 3.5, rng);
  addBox(s, road, 8.0, 9.0, 0.6, 0.6, 1.7, rng);
  s.points.emplace_back(std::numeric_limits<float>::quiet_NaN(), 1.0f, 0.0f);
  GroundFilterConfig fallback;
  fallback.ray_angle_deg = 0.1;
  fallback.cell_size = 0.01;
  fallback.fit_cell_size = 0.01;
  for (const GroundFilterConfig& config : {GroundFilterConfig(), fallback})
  {
    const GroundFilter filter(config);
    GroundModel fast, plain;
    const std::vector<std::uint8_t> g = filter.segment(s.points, &fast);
    const std::vector<std::uint8_t> r = filter.segmentReference(s.points, &plain);
    ASSERT_EQ(g, r);
    EXPECT_EQ(fast.plane, plain.plane);
    int ground = 0;
    for (const std::uint8_t v : g)
    {
      ground += v;
    }
    EXPECT_GT(ground, 20000);
    for (int k = 0; k < 2000; ++k)
    {
      const double x = -140.0 + 280.0 * u(rng), y = -140.0 + 280.0 * u(rng);
      ASSERT_EQ(fast.heightAt(x, y), plain.heightAt(x, y)) << x << " " << y;
    }
  }
}

TEST(GroundFilter, EmptyAndNonFiniteInput)
{
  GroundFilter filter;
  GroundModel model;
  EXPECT_TRUE(filter.segment({}, &model).empty());
  EXPECT_FALSE(model.valid);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<Eigen::Vector3f> pts = {{nan, 0, 0}, {5, 0, -1.7f}, {6, 0, -1.7f}, {5, 1, nan}};
  const std::vector<std::uint8_t> g = filter.segment(pts, &model);
  ASSERT_EQ(g.size(), 4u);
  EXPECT_EQ(g[0], 0);
  EXPECT_EQ(g[3], 0);
  EXPECT_EQ(g[1], 1);
  EXPECT_TRUE(model.valid);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
