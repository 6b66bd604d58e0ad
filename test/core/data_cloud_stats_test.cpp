// cloud_stats core: statistics of hand-built clouds whose percentiles are known in closed form,
// the PCD intensity storage type read from real headers, and the class counts of labels.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/cloud_stats.h"
#include "dh_vlm/data/pcd_io.h"

#include <cmath>
#include <fstream>

using namespace dh_vlm::data;
using dh_vlm_test::ScratchDir;

namespace
{
// 100 points on a level road 1.7 m below the sensor, at horizontal ranges 1..100 m and
// azimuths spread evenly over -45..+45 deg, with intensities 0..99 (point i has all three).
PointCloud roadCloud()
{
  PointCloud c;
  for (int i = 0; i < 100; ++i)
  {
    const double r = 1.0 + i;
    const double az = (-45.0 + 90.0 * i / 99.0) * M_PI / 180.0;
    c.points.emplace_back(static_cast<float>(r * std::cos(az)), static_cast<float>(r * std::sin(az)), -1.7f);
    c.intensity.push_back(static_cast<float>(i));
  }
  return c;
}

Label label(ObjectClass cls, double z, double h)
{
  Label l;
  l.type = cls;
  l.box.center = Eigen::Vector3d(10.0, 0.0, z);
  l.box.h = h;
  return l;
}
}  // namespace

TEST(DataCloudStats, PercentilesOfAHandBuiltCloud)
{
  CloudStatsAccumulator acc("infrastructure");
  acc.addCloud(roadCloud(), "float32");
  PointCloud half = roadCloud();
  half.points.resize(50);
  half.intensity.resize(50);
  acc.addCloud(half, "float32");
  // The second sweep repeats points 0..49: percentiles over the 150 points.
  const SideCloudStats s = acc.finish();
  EXPECT_EQ(s.side, "infrastructure");
  EXPECT_EQ(s.sweeps, 2);
  EXPECT_DOUBLE_EQ(s.points_per_sweep, 75.0);
  EXPECT_EQ(s.intensity_type, "float32");
  ASSERT_EQ(s.z_percentiles.size(), 3u);
  for (double z : s.z_percentiles)
  {
    EXPECT_NEAR(z, -1.7, 1e-6);
  }
  EXPECT_NEAR(s.ground_z, -1.7, 0.03);
  ASSERT_EQ(s.range_percentiles.size(), 5u);
  // Sorted ranges: 1,1,2,2,...,50,50,51,...,100. Median of 150 values: mean of the 75th and
  // 76th, i.e. 38 and 38.
  EXPECT_NEAR(s.range_percentiles[2], 38.0, 1e-4);
  EXPECT_NEAR(s.range_max, 100.0, 1e-4);
  EXPECT_NEAR(s.intensity_percentiles[1], 37.0, 1e-4);
  EXPECT_NEAR(s.intensity_max, 99.0, 1e-6);
  EXPECT_NEAR(s.ahead_fraction, 1.0, 1e-12);
  // Nearest point: 1 m away, 1.7 m down.
  EXPECT_NEAR(s.elevation_min, -std::atan2(1.7, 1.0) * 180.0 / M_PI, 1e-3);
  EXPECT_NEAR(s.elevation_max, -std::atan2(1.7, 100.0) * 180.0 / M_PI, 1e-3);
  EXPECT_GE(s.azimuth_percentiles[0], -45.0 - 1e-3);
  EXPECT_LE(s.azimuth_percentiles[1], 45.0 + 1e-3);
}

TEST(DataCloudStats, SingleSweepPercentilesInClosedForm)
{
  CloudStatsAccumulator acc("vehicle");
  acc.addCloud(roadCloud(), "uint8");
  const SideCloudStats s = acc.finish();
  // Linear interpolation over ranges 1..100: p = 1 + 99 * q.
  const double expected[5] = {5.95, 25.75, 50.5, 75.25, 95.05};
  for (int k = 0; k < 5; ++k)
  {
    EXPECT_NEAR(s.range_percentiles[k], expected[k], 1e-4) << k;
  }
  EXPECT_NEAR(s.intensity_percentiles[0], 4.95, 1e-4);
  EXPECT_NEAR(s.intensity_percentiles[1], 49.5, 1e-4);
  EXPECT_NEAR(s.intensity_percentiles[2], 94.05, 1e-4);
  EXPECT_NEAR(s.azimuth_percentiles[0], -45.0 + 90.0 * 0.005, 1e-3);
  EXPECT_NEAR(s.azimuth_percentiles[1], 45.0 - 90.0 * 0.005, 1e-3);
}

TEST(DataCloudStats, ClassCountsAndCarBottoms)
{
  CloudStatsAccumulator acc("infrastructure");
  acc.addLabels({label(ObjectClass::kCar, -0.95, 1.5), label(ObjectClass::kCar, -0.85, 1.7),
                 label(ObjectClass::kTrafficCone, -1.5, 0.4), label(ObjectClass::kMotorcyclist, -0.9, 1.6)});
  Label odd;
  odd.type_name = "Scooter";
  acc.addLabels({odd}, false);
  const SideCloudStats s = acc.finish();
  EXPECT_EQ(s.labels, 5);
  EXPECT_EQ(s.class_counts.at("Car"), 2);
  EXPECT_EQ(s.class_counts.at("TrafficCone"), 1);
  EXPECT_EQ(s.class_counts.at("Motorcyclist"), 1);
  EXPECT_EQ(s.class_counts.at("Scooter"), 1);
  EXPECT_NEAR(s.car_bottom_z, -1.7, 1e-6);  // percentiles are kept in float
  EXPECT_EQ(s.sweeps, 0);
  EXPECT_TRUE(std::isnan(s.range_max));
}

TEST(DataCloudStats, IntensityTypeFromThePcdHeader)
{
  ScratchDir dir;
  PointCloud v = roadCloud();
  v.timestamp.assign(v.size(), 1626155123.5);
  writePcd(dir.str() + "/v.pcd", v, PcdLayout::kVehicle, PcdEncoding::kBinaryCompressed);
  writePcd(dir.str() + "/i.pcd", roadCloud(), PcdLayout::kInfrastructure, PcdEncoding::kAscii);
  EXPECT_EQ(pcdFieldType(dir.str() + "/v.pcd", "intensity"), "uint8");
  EXPECT_EQ(pcdFieldType(dir.str() + "/v.pcd", "timestamp"), "float64");
  EXPECT_EQ(pcdFieldType(dir.str() + "/i.pcd", "intensity"), "float32");
  EXPECT_EQ(pcdFieldType(dir.str() + "/i.pcd", "timestamp"), "");
  std::ofstream(dir.str() + "/bad.pcd") << "VERSION 0.7\nDATA ascii\n";
  EXPECT_THROW(pcdFieldType(dir.str() + "/bad.pcd", "intensity"), dh_vlm::Error);
  EXPECT_THROW(pcdFieldType(dir.str() + "/none.pcd", "intensity"), dh_vlm::Error);
  EXPECT_THROW(cloudStatsOfDataset(dir.str(), "kitti", 1), dh_vlm::Error);
}
