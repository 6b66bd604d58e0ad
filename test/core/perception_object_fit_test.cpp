// Rectangle fit on synthetic boxes seen from one corner (heading within 5 deg), the size rule
// on the mean class sizes, and the detector end to end on a hand-built sweep.
#include "dh_vlm/perception/lidar_detector.h"
#include "dh_vlm/perception/object_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace dh_vlm
{
namespace perception
{
namespace
{
// Points on the two faces of a box that a sensor at the origin sees (an L in BEV), 10 cm apart
// along each face, from the bottom (z0) to the top.
std::vector<Eigen::Vector3f> visibleFaces(const Eigen::Vector2d& c, double l, double w, double h, double yaw, double z0,
                                          std::mt19937& rng, int* faces_seen = nullptr)
{
  std::normal_distribution<double> noise(0.0, 0.02);
  const Eigen::Vector2d e1(std::cos(yaw), std::sin(yaw)), e2(-std::sin(yaw), std::cos(yaw));
  std::vector<Eigen::Vector3f> out;
  // Of the four faces, the two whose outward normal points at the sensor are visible.
  const struct
  {
    Eigen::Vector2d normal, along;
    double offset, length;
  } faces[4] = {{e1, e2, l / 2, w}, {-e1, e2, l / 2, w}, {e2, e1, w / 2, l}, {-e2, e1, w / 2, l}};
  for (const auto& f : faces)
  {
    const Eigen::Vector2d mid = c + f.normal * f.offset;
    // A face seen at a grazing angle (< 10 deg) shows too few points to count as seen.
    if (f.normal.dot(-mid) <= 0.17 * mid.norm())
    {
      continue;
    }
    if (faces_seen)
    {
      ++*faces_seen;
    }
    for (double s = -f.length / 2; s <= f.length / 2; s += 0.1)
    {
      const int layers = static_cast<int>(std::ceil(h / 0.2));
      for (int k = 0; k <= layers; ++k)
      {
        const double z = h * k / layers;
        const Eigen::Vector2d p = mid + f.along * s;
        out.emplace_back(p.x() + noise(rng), p.y() + noise(rng), z0 + z);
      }
    }
  }
  return out;
}

double headingError(double a, double b)
{
  // Rectangles have no front: compare modulo 180 deg.
  double d = std::fmod(std::abs(a - b), M_PI);
  return std::min(d, M_PI - d);
}

TEST(RectangleFit, CornerViewsRecoverHeading)
{
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> yaw(-M_PI, M_PI);
  std::uniform_real_distribution<double> range(8.0, 40.0);
  std::uniform_real_distribution<double> bearing(-M_PI, M_PI);
  int corner_views = 0;
  for (int trial = 0; trial < 300; ++trial)
  {
    const bool truck = trial % 4 == 0;
    const double l = truck ? 9.0 : 4.5, w = truck ? 2.5 : 1.8, h = truck ? 3.5 : 1.5;
    const double r = range(rng), b = bearing(rng), y = yaw(rng);
    const Eigen::Vector2d c(r * std::cos(b), r * std::sin(b));
    int faces_seen = 0;
    const std::vector<Eigen::Vector3f> pts = visibleFaces(c, l, w, h, y, -1.7, rng, &faces_seen);
    if (faces_seen < 2)
    {
      continue;  // one face only (seen head-on): not a corner view, l and w are not observable
    }
    ++corner_views;
    const data::Box3d box = fitRectangle(pts, -1.7);
    SCOPED_TRACE("trial " + std::to_string(trial));
    EXPECT_LT(headingError(box.yaw, y), 5.0 * M_PI / 180.0);
    EXPECT_GE(box.l, box.w);
    EXPECT_GT(box.yaw, -M_PI / 2 - 1e-9);
    EXPECT_LE(box.yaw, M_PI / 2 + 1e-9);
    EXPECT_NEAR(box.h, h, 0.05);
    EXPECT_NEAR(box.center.z(), -1.7 + h / 2, 0.05);
  }
  EXPECT_GT(corner_views, 150);
}

TEST(RectangleFit, FullBoxCentreAndSize)
{
  std::mt19937 rng(2);
  std::vector<Eigen::Vector3f> pts;
  // The roof of a car, as the roadside LiDAR sees it from above.
  const Eigen::Vector2d c(12.0, -5.0);
  const double yaw = 0.4;
  const Eigen::Vector2d e1(std::cos(yaw), std::sin(yaw)), e2(-std::sin(yaw), std::cos(yaw));
  for (int i = 0; i <= 45; ++i)
  {
    for (int j = 0; j <= 18; ++j)
    {
      const Eigen::Vector2d p = c + e1 * (-2.25 + 0.1 * i) + e2 * (-0.9 + 0.1 * j);
      pts.emplace_back(p.x(), p.y(), -0.2f);  // roof
    }
  }
  const data::Box3d box = fitRectangle(pts, -1.7);
  EXPECT_NEAR(box.center.x(), 12.0, 0.05);
  EXPECT_NEAR(box.center.y(), -5.0, 0.05);
  EXPECT_NEAR(box.l, 4.5, 0.05);
  EXPECT_NEAR(box.w, 1.8, 0.05);
  EXPECT_LT(headingError(box.yaw, yaw), 1.0 * M_PI / 180.0);
  // Roof only: the ground is 1.5 m below, further than the allowed gap, so the bottom stays.
  EXPECT_NEAR(box.h, 0.0, 1e-6);
  EXPECT_EQ(fitRectangle({}, 0.0).l, 0.0);
}

TEST(SizeRule, MeanSizesGiveTheirClassWithScoresInRange)
{
  for (int i = 0; i < kNumClasses; ++i)
  {
    const data::ObjectClass cls = classAt(i);
    Detection d;
    const Eigen::Vector3d s = classMeanSize(cls);
    d.box.l = s.x();
    d.box.w = s.y();
    d.box.h = s.z();
    d.num_points = 100;
    ASSERT_TRUE(classifyBySize(d));
    EXPECT_EQ(d.cls, cls) << data::objectClassName(cls);
    EXPECT_GT(d.score, 0.0);
    EXPECT_LE(d.score, 1.0);
    float total = 0.0f;
    for (float p : d.class_probs)
    {
      total += p;
    }
    EXPECT_NEAR(total, 1.0f, 1e-5);
  }
  Detection wall;
  wall.box.l = 30.0;
  wall.box.w = 0.3;
  wall.box.h = 6.0;
  EXPECT_FALSE(classifyBySize(wall));
  EXPECT_EQ(wall.cls, data::ObjectClass::kUnknown);
  Detection nan_box;
  nan_box.box.l = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(classifyBySize(nan_box));
  // A car seen from its side only (narrow box) is still a car.
  Detection side;
  side.box.l = 4.4;
  side.box.w = 0.4;
  side.box.h = 1.5;
  side.num_points = 80;
  ASSERT_TRUE(classifyBySize(side));
  EXPECT_EQ(side.cls, data::ObjectClass::kCar);
}

TEST(CompleteVehicleBox, EndFaceGrowsAwayFromTheSensor)
{
  // A car heading along +x, centre (22.275, 0), seen from the origin: only its rear face at
  // x = 20 shows, a 1.85 m line across x. Completion turns the box and grows it by
  // 4.55 - 0.05 m away from the sensor: centre (20 + 2.25, 0), 4.55 x 1.85, yaw 0.
  Detection d;
  d.cls = data::ObjectClass::kCar;
  d.box.center = Eigen::Vector3d(20.0, 0.0, -1.0);
  d.box.l = 1.85;
  d.box.w = 0.05;
  d.box.h = 1.5;
  d.box.yaw = M_PI / 2;
  ASSERT_TRUE(completeVehicleBox(d));
  EXPECT_NEAR(d.box.center.x(), 22.25, 1e-9);
  EXPECT_NEAR(d.box.center.y(), 0.0, 1e-9);
  EXPECT_NEAR(d.box.l, 4.55, 1e-9);
  EXPECT_NEAR(d.box.w, 1.85, 1e-9);
  EXPECT_NEAR(d.box.yaw, 0.0, 1e-9);
  EXPECT_NEAR(d.box.h, 1.5, 1e-12);
  // An L view from the front-left (sensor at the origin, car at (10, 10) yaw 0) that saw 3 x
  // 1.85: the length grows away from the sensor (+x), the width is complete.
  Detection l;
  l.cls = data::ObjectClass::kCar;
  l.box.center = Eigen::Vector3d(10.0, 10.0, -1.0);
  l.box.l = 3.0;
  l.box.w = 1.85;
  ASSERT_TRUE(completeVehicleBox(l));
  EXPECT_NEAR(l.box.center.x(), 10.0 + (4.55 - 3.0) / 2, 1e-9);
  EXPECT_NEAR(l.box.center.y(), 10.0, 1e-9);
  EXPECT_NEAR(l.box.l, 4.55, 1e-9);
  // Larger boxes and non-vehicles stay as they are.
  Detection bus = l;
  bus.cls = data::ObjectClass::kBus;
  bus.box.l = 12.0;
  bus.box.w = 2.6;
  const Eigen::Vector3d bus_centre = bus.box.center;
  ASSERT_TRUE(completeVehicleBox(bus));
  EXPECT_NEAR(bus.box.l, 12.0, 1e-12);
  EXPECT_NEAR((bus.box.center - bus_centre).norm(), 0.0, 1e-12);
  Detection ped = d;
  ped.cls = data::ObjectClass::kPedestrian;
  ped.box.l = 0.3;
  EXPECT_FALSE(completeVehicleBox(ped));
  EXPECT_NEAR(ped.box.l, 0.3, 1e-12);
}

TEST(LidarDetector, HandBuiltSweep)
{
  std::mt19937 rng(4);
  data::PointCloud cloud;
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double road = -1.95;
  for (int i = 0; i < 40000; ++i)
  {
    const double r = 3.0 * std::pow(20.0, u(rng)), a = 2 * M_PI * u(rng);
    cloud.points.emplace_back(r * std::cos(a), r * std::sin(a), road + 0.02 * (u(rng) - 0.5));
  }
  const double car_yaw = 1.3;  // seen from its rear-left corner
  for (const Eigen::Vector3f& p : visibleFaces({15.0, 6.0}, 4.5, 1.8, 1.5, car_yaw, road, rng))
  {
    cloud.points.push_back(p);
  }
  for (const Eigen::Vector3f& p : visibleFaces({7.0, -4.0}, 0.55, 0.55, 1.7, 0.0, road, rng))
  {
    cloud.points.push_back(p);
  }
  cloud.points.emplace_back(std::numeric_limits<float>::quiet_NaN(), 0.0f, 0.0f);
  cloud.intensity.assign(cloud.points.size(), 0.0f);
  // The size rule names both (the learned model, below, is trained on cast and real sweeps,
  // not on uniformly sampled box faces).
  DetectorConfig config;
  config.classifier = ClusterClassifierKind::kSizeRules;
  LidarDetector detector(config);
  DetectorStats stats;
  const std::vector<Detection> dets = detector.detect(cloud, &stats);
  EXPECT_EQ(stats.non_finite_points, 1);
  ASSERT_EQ(dets.size(), 2u);
  const Detection& car = dets[0].cls == data::ObjectClass::kCar ? dets[0] : dets[1];
  const Detection& ped = &car == &dets[0] ? dets[1] : dets[0];
  EXPECT_EQ(car.cls, data::ObjectClass::kCar);
  EXPECT_EQ(ped.cls, data::ObjectClass::kPedestrian);
  EXPECT_LT(headingError(car.box.yaw, car_yaw), 5.0 * M_PI / 180.0);
  EXPECT_NEAR(car.box.center.x(), 15.0, 0.3);
  EXPECT_NEAR(car.box.center.y(), 6.0, 0.3);
  EXPECT_NEAR(car.box.center.z() - car.box.h / 2, road, 0.15);
  EXPECT_NEAR(ped.box.center.x(), 7.0, 0.3);
  EXPECT_TRUE(detector.detect(data::PointCloud()).empty());
  // The shipped model finds both objects and names the car.
  const std::vector<Detection> model_dets = LidarDetector().detect(cloud);
  ASSERT_EQ(model_dets.size(), 2u);
  const bool car_first = (model_dets[0].box.center.head<2>() - Eigen::Vector2d(15.0, 6.0)).norm() < 1.0;
  EXPECT_EQ(model_dets[car_first ? 0 : 1].cls, data::ObjectClass::kCar);
  EXPECT_LT((model_dets[car_first ? 1 : 0].box.center.head<2>() - Eigen::Vector2d(7.0, -4.0)).norm(), 0.3);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
