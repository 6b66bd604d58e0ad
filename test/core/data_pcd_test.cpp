// PCD reading and writing: layouts of the vehicle and infrastructure files, every encoding,
// files written by PCL itself (binary_compressed, NaN points), and truncated or missing files.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/pcd_io.h"

#include <pcl/io/pcd_io.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <cmath>
#include <filesystem>
#include <limits>

using namespace dh_vlm::data;
using dh_vlm_test::expectError;
using dh_vlm_test::ScratchDir;

namespace
{
PointCloud vehicleCloud()
{
  PointCloud c;
  c.points = {{1.5f, -2.25f, 0.125f}, {-30.0f, 40.5f, -1.75f}, {0.0f, 0.0f, 3.0f}};
  c.intensity = {0.0f, 17.0f, 255.0f};
  c.timestamp = {1626155123.8000001, 1626155123.85, 1626155123.8999999};
  return c;
}

std::string headerOf(const std::string& path)
{
  const std::string text = dh_vlm_test::readText(path);
  return text.substr(0, text.find("DATA"));
}
}  // namespace

TEST(DataPcd, VehicleLayoutRoundTripAllEncodings)
{
  ScratchDir dir;
  const PointCloud in = vehicleCloud();
  for (PcdEncoding enc : {PcdEncoding::kBinaryCompressed, PcdEncoding::kBinary, PcdEncoding::kAscii})
  {
    const std::string path = dir.file("v" + std::to_string(static_cast<int>(enc)) + ".pcd");
    writePcd(path, in, PcdLayout::kVehicle, enc);
    const std::string header = headerOf(path);
    EXPECT_NE(header.find("FIELDS x y z intensity timestamp"), std::string::npos) << header;
    EXPECT_NE(header.find("SIZE 4 4 4 1 8"), std::string::npos) << header;
    EXPECT_NE(header.find("TYPE F F F U F"), std::string::npos) << header;
    const PointCloud out = readPcd(path);
    ASSERT_EQ(out.size(), in.size());
    ASSERT_TRUE(out.hasTimestamp());
    for (std::size_t i = 0; i < in.size(); ++i)
    {
      EXPECT_EQ(out.points[i], in.points[i]);
      EXPECT_EQ(out.intensity[i], in.intensity[i]);
      EXPECT_DOUBLE_EQ(out.timestamp[i], in.timestamp[i]);
    }
  }
  const std::string text =
      dh_vlm_test::readText(dir.file("v" + std::to_string(static_cast<int>(PcdEncoding::kBinaryCompressed)) + ".pcd"));
  EXPECT_NE(text.find("DATA binary_compressed"), std::string::npos);
}

TEST(DataPcd, VehicleIntensityIsRoundedAndClampedToUint8)
{
  ScratchDir dir;
  PointCloud in = vehicleCloud();
  in.intensity = {-4.0f, 17.6f, 300.0f};
  writePcd(dir.file("a.pcd"), in, PcdLayout::kVehicle);
  const PointCloud out = readPcd(dir.file("a.pcd"));
  EXPECT_EQ(out.intensity, (std::vector<float>{0.0f, 18.0f, 255.0f}));
}

TEST(DataPcd, InfrastructureLayoutKeepsFloatIntensityAndHasNoTimestamp)
{
  ScratchDir dir;
  PointCloud in = vehicleCloud();
  in.intensity = {0.125f, 0.5f, 0.9921875f};
  in.timestamp.clear();
  writePcd(dir.file("i.pcd"), in, PcdLayout::kInfrastructure);
  EXPECT_NE(headerOf(dir.file("i.pcd")).find("FIELDS x y z intensity\n"), std::string::npos);
  EXPECT_NE(headerOf(dir.file("i.pcd")).find("TYPE F F F F\n"), std::string::npos);
  const PointCloud out = readPcd(dir.file("i.pcd"));
  EXPECT_FALSE(out.hasTimestamp());
  EXPECT_EQ(out.intensity, in.intensity);
  EXPECT_EQ(out.points, in.points);
}

TEST(DataPcd, VehicleLayoutWithoutTimestampIsRejected)
{
  ScratchDir dir;
  PointCloud in = vehicleCloud();
  in.timestamp.clear();
  expectError([&] { writePcd(dir.file("x.pcd"), in, PcdLayout::kVehicle); }, {dir.file("x.pcd"), "timestamp"});
  in = vehicleCloud();
  in.intensity.pop_back();
  expectError([&] { writePcd(dir.file("x.pcd"), in, PcdLayout::kVehicle); }, {dir.file("x.pcd"), "intensity"});
}

TEST(DataPcd, ReadsPclBinaryCompressedAndDropsNan)
{
  ScratchDir dir;
  pcl::PointCloud<pcl::PointXYZI> cloud;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float xs[] = {1.0f, nan, 3.0f, 4.0f, 5.0f};
  for (int i = 0; i < 5; ++i)
  {
    pcl::PointXYZI p;
    p.x = xs[i];
    p.y = i == 3 ? nan : 2.0f * i;
    p.z = -0.5f * i;
    p.intensity = 0.25f * i;
    cloud.push_back(p);
  }
  cloud.is_dense = false;
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed(dir.file("pcl.pcd"), cloud), 0);
  const PointCloud out = readPcd(dir.file("pcl.pcd"));
  // Points 1 (x NaN) and 3 (y NaN) are dropped.
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out.points[0], Eigen::Vector3f(1.0f, 0.0f, 0.0f));
  EXPECT_EQ(out.points[1], Eigen::Vector3f(3.0f, 4.0f, -1.0f));
  EXPECT_EQ(out.points[2], Eigen::Vector3f(5.0f, 8.0f, -2.0f));
  EXPECT_EQ(out.intensity, (std::vector<float>{0.0f, 0.5f, 1.0f}));
  EXPECT_FALSE(out.hasTimestamp());
}

TEST(DataPcd, ReadsHandWrittenAsciiWithOtherTypesAndNoIntensity)
{
  ScratchDir dir;
  dh_vlm_test::writeText(dir.file("a.pcd"),
                         "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z ring\nSIZE 8 8 8 2\n"
                         "TYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
                         "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n"
                         "1.5 2.5 3.5 7\nnan 1 1 3\n");
  const PointCloud out = readPcd(dir.file("a.pcd"));
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out.points[0], Eigen::Vector3f(1.5f, 2.5f, 3.5f));
  EXPECT_EQ(out.intensity, std::vector<float>{0.0f});
}

TEST(DataPcd, EmptyCloudRoundTrips)
{
  ScratchDir dir;
  PointCloud empty;
  writePcd(dir.file("e.pcd"), empty, PcdLayout::kInfrastructure);
  EXPECT_EQ(readPcd(dir.file("e.pcd")).size(), 0u);
}

TEST(DataPcd, TruncatedFilesNameFileAndField)
{
  ScratchDir dir;
  PointCloud big;
  for (int i = 0; i < 500; ++i)
  {
    big.points.emplace_back(0.1f * i, std::sin(0.1f * i), 0.01f * i);
    big.intensity.push_back(static_cast<float>(i % 256));
    big.timestamp.push_back(100.0 + 1e-4 * i);
  }
  for (PcdEncoding enc : {PcdEncoding::kBinaryCompressed, PcdEncoding::kBinary})
  {
    const std::string path = dir.file("t" + std::to_string(static_cast<int>(enc)) + ".pcd");
    writePcd(path, big, PcdLayout::kVehicle, enc);
    // PCL pads its files to whole pages, so cut well inside the body: 100 bytes after the header.
    const std::string text = dh_vlm_test::readText(path);
    const std::size_t body = text.find('\n', text.find("\nDATA ") + 1) + 1;
    std::filesystem::resize_file(path, body + 100);
    expectError([&] { readPcd(path); }, {path, "DATA", "truncated"});
  }
  // ASCII body with fewer lines than POINTS.
  dh_vlm_test::writeText(dir.file("a.pcd"),
                         "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                         "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n"
                         "1 2 3\n4 5 6\n");
  expectError([&] { readPcd(dir.file("a.pcd")); }, {dir.file("a.pcd"), "DATA"});
  // Cut inside the header: no DATA line left.
  const std::string path = dir.file("h.pcd");
  writePcd(path, big, PcdLayout::kVehicle);
  std::filesystem::resize_file(path, 60);
  expectError([&] { readPcd(path); }, {path, "DATA", "header truncated"});
}

TEST(DataPcd, MissingFileAndMissingCoordinate)
{
  ScratchDir dir;
  expectError([&] { readPcd(dir.file("none.pcd")); }, {dir.file("none.pcd"), "file not found"});
  dh_vlm_test::writeText(dir.file("noz.pcd"),
                         "VERSION 0.7\nFIELDS x y intensity\nSIZE 4 4 4\nTYPE F F F\n"
                         "COUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
                         "POINTS 1\nDATA ascii\n1 2 3\n");
  expectError([&] { readPcd(dir.file("noz.pcd")); }, {dir.file("noz.pcd"), "FIELDS", "\"z\""});
}
