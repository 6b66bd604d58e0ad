// DAIR-V2X-C reader on a handcrafted data set: cooperative records with both path styles,
// world-frame labels with world_8_points, the lidar_i2v file against the calibration chain
// with the DAIR-V2X-C offset convention (hand-computed), and missing files.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/pcd_io.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>

using namespace dh_vlm::data;
using dh_vlm_test::expectError;
using dh_vlm_test::ScratchDir;
using dh_vlm_test::writeText;
namespace fs = std::filesystem;

namespace
{
Eigen::Isometry3d pose(double x, double y, double z, double yaw_deg)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, z);
  return t;
}

// Two cooperative frames: 015344 <- 000009 (root-relative paths, numeric offset) and
// 015345 <- 000010 (side-relative paths, string offset, no image).
void writeDataset(const ScratchDir& dir)
{
  writeText(dir.file("cooperative/data_info.json"), R"([
    {"infrastructure_image_path": "infrastructure-side/image/000009.jpg",
     "infrastructure_pointcloud_path": "infrastructure-side/velodyne/000009.pcd",
     "vehicle_image_path": "vehicle-side/image/015344.jpg",
     "vehicle_pointcloud_path": "vehicle-side/velodyne/015344.pcd",
     "cooperative_label_path": "cooperative/label_world/015344.json",
     "system_error_offset": {"delta_x": 0.5, "delta_y": -0.25}},
    {"infrastructure_pointcloud_path": "velodyne/000010.pcd",
     "vehicle_pointcloud_path": "velodyne/015345.pcd",
     "cooperative_label_path": "label_world/015345.json",
     "system_error_offset": {"delta_x": "0", "delta_y": "0"}}
  ])");
  PointCloud v;
  v.points = {{1, 2, 3}, {4, 5, 6}};
  v.intensity = {10, 20};
  v.timestamp = {1.5, 1.6};
  PointCloud i = v;
  i.timestamp.clear();
  i.intensity = {0.5f, 0.25f};
  for (const char* f : {"015344", "015345"})
    writePcd(dir.file(std::string("vehicle-side/velodyne/") + f + ".pcd"), v, PcdLayout::kVehicle);
  for (const char* f : {"000009", "000010"})
    writePcd(dir.file(std::string("infrastructure-side/velodyne/") + f + ".pcd"), i, PcdLayout::kInfrastructure);
  const cv::Mat img(8, 16, CV_8UC3, cv::Scalar(0, 0, 0));
  fs::create_directories(dir.file("vehicle-side/image"));
  fs::create_directories(dir.file("infrastructure-side/image"));
  cv::imwrite(dir.file("vehicle-side/image/015344.jpg"), img);
  cv::imwrite(dir.file("infrastructure-side/image/000009.jpg"), img);
  for (const char* f : {"015344", "015345"})
  {
    writeTransform(dir.file(std::string("vehicle-side/calib/lidar_to_novatel/") + f + ".json"), pose(1, 0, 0, 0), true);
    writeTransform(dir.file(std::string("vehicle-side/calib/novatel_to_world/") + f + ".json"), pose(0, 5, 0, 90));
  }
  writeText(dir.file("infrastructure-side/calib/virtuallidar_to_world/000009.json"),
            R"({"rotation": [[0, -1, 0], [1, 0, 0], [0, 0, 1]], "translation": [[10], [0], [3]],
                "relative_error": {"delta_x": "0.5", "delta_y": "-0.25"}})");
  writeTransform(dir.file("infrastructure-side/calib/virtuallidar_to_world/000010.json"), pose(10, 0, 3, 90));
  // Hand-computed i2v for the first frame (see data_alignment_test): R = I, t = (-6.25, -10.5, 3).
  writeText(dir.file("cooperative/calib/lidar_i2v/015344.json"),
            R"({"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": [[-6.25], [-10.5], [3]]})");
  writeText(dir.file("cooperative/label_world/015344.json"), R"([
    {"type": "Van", "3d_dimensions": {"h": "2", "w": "2", "l": "4"}, "3d_location": {"x": "10", "y": "20", "z": "1"},
     "rotation": "0", "world_8_points": [[12, 21, 0], [8, 21, 0], [8, 19, 0], [12, 19, 0],
                                         [12, 21, 2], [8, 21, 2], [8, 19, 2], [12, 19, 2]]}])");
  writeText(dir.file("cooperative/label_world/015345.json"), "[]");
}
}  // namespace

TEST(DataDairV2xC, ReadsRecordsCloudsLabelsAndImages)
{
  ScratchDir dir;
  writeDataset(dir);
  const DairV2xCDataset ds(dir.str());
  ASSERT_EQ(ds.frames().size(), 2u);
  const DairV2xCFrame& a = ds.frames()[0];
  EXPECT_EQ(a.vehicle_frame, "015344");
  EXPECT_EQ(a.infrastructure_frame, "000009");
  EXPECT_DOUBLE_EQ(a.system_error_offset.delta_x, 0.5);
  EXPECT_DOUBLE_EQ(a.system_error_offset.delta_y, -0.25);
  const DairV2xCFrame& b = ds.frames()[1];
  EXPECT_EQ(b.vehicle_frame, "015345");
  EXPECT_DOUBLE_EQ(b.system_error_offset.delta_x, 0.0);
  for (const auto& f : ds.frames())
  {
    const PointCloud v = ds.loadVehicleCloud(f);
    EXPECT_EQ(v.size(), 2u);
    EXPECT_EQ(v.timestamp, (std::vector<double>{1.5, 1.6}));
    EXPECT_EQ(ds.loadInfrastructureCloud(f).intensity, (std::vector<float>{0.5f, 0.25f}));
  }
  EXPECT_EQ(ds.loadVehicleImage(a).cols, 16);
  EXPECT_EQ(ds.loadInfrastructureImage(a).rows, 8);
  EXPECT_TRUE(ds.loadVehicleImage(b).empty());
  const auto labels = ds.loadCooperativeLabels(a);
  ASSERT_EQ(labels.size(), 1u);
  EXPECT_EQ(labels[0].type, ObjectClass::kVan);
  ASSERT_EQ(labels[0].world_8_points.size(), 8u);
  // The corners agree with the box they describe.
  const auto corners = boxCorners(labels[0].box);
  for (int k = 0; k < 8; ++k)
    EXPECT_TRUE(corners[k].isApprox(labels[0].world_8_points[k])) << k;
  EXPECT_TRUE(ds.loadCooperativeLabels(b).empty());
  EXPECT_EQ(ds.skipped().count(), 0u);
}

TEST(DataDairV2xC, OffsetGoesIntoTheWorldTranslationAndMatchesLidarI2v)
{
  ScratchDir dir;
  writeDataset(dir);
  const DairV2xCDataset ds(dir.str());
  const DairV2xCFrame& a = ds.frames()[0];
  const TransformCalib inf = ds.loadInfrastructureToWorld(a);
  ASSERT_TRUE(inf.relative_error.has_value());
  EXPECT_DOUBLE_EQ(inf.relative_error->delta_x, 0.5);
  // Infra lidar -> world with the offset: (1,0,0) -> (10,1,3) + (0.5,-0.25,0).
  EXPECT_TRUE((ds.infraLidarToWorld(a) * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(10.5, 0.75, 3)));
  const Eigen::Isometry3d i2v = ds.infraToVehicleLidar(a);
  EXPECT_TRUE((i2v * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(-5.25, -10.5, 3)));
  const auto file = ds.loadLidarI2v(a);
  ASSERT_TRUE(file.has_value());
  EXPECT_TRUE(file->isApprox(i2v, 1e-12));
  EXPECT_FALSE(ds.loadLidarI2v(ds.frames()[1]).has_value());
  // Zero offset: plain chain, (1,0,0) -> (-5,-10,3).
  EXPECT_TRUE(
      (ds.infraToVehicleLidar(ds.frames()[1]) * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(-5, -10, 3)));
}

TEST(DataDairV2xC, MissingFilesThrowOrAreSkippedAndCounted)
{
  ScratchDir dir;
  writeDataset(dir);
  const std::string calib = dir.file("vehicle-side/calib/novatel_to_world/015345.json");
  fs::remove(calib);
  expectError([&] { DairV2xCDataset ds(dir.str()); }, {calib, "cooperative/data_info.json", "[1]", "not found"});
  DatasetOptions skip;
  skip.skip_missing = true;
  const DairV2xCDataset ds(dir.str(), skip);
  ASSERT_EQ(ds.frames().size(), 1u);
  ASSERT_EQ(ds.skipped().count(), 1u);
  EXPECT_NE(ds.skipped().reasons[0].find("015345"), std::string::npos);
  EXPECT_NE(ds.skipped().reasons[0].find("novatel_to_world"), std::string::npos);

  writeText(dir.file("cooperative/data_info.json"), R"([{"vehicle_pointcloud_path": "a.pcd"}])");
  expectError([&] { DairV2xCDataset d(dir.str(), skip); },
              {dir.file("cooperative/data_info.json"), "[0].infrastructure_pointcloud_path", "missing"});
  writeText(dir.file("cooperative/data_info.json"), "[{");
  expectError([&] { DairV2xCDataset d(dir.str()); }, {dir.file("cooperative/data_info.json"), "malformed JSON"});
}

TEST(DataDairV2xC, RootWithoutImageFilesReadsAndLoadingAnImageNamesTheFile)
{
  // As the release lays it out when only the clouds are downloaded: data_info names the
  // images, the files are not there. Every frame is read; only loading an image fails.
  ScratchDir dir;
  writeDataset(dir);
  fs::remove_all(dir.file("vehicle-side/image"));
  fs::remove_all(dir.file("infrastructure-side/image"));
  for (const bool skip_missing : {false, true})
  {
    DatasetOptions options;
    options.skip_missing = skip_missing;
    const DairV2xCDataset ds(dir.str(), options);
    ASSERT_EQ(ds.frames().size(), 2u);
    EXPECT_EQ(ds.skipped().count(), 0u);
    const DairV2xCFrame& a = ds.frames()[0];
    EXPECT_EQ(ds.loadVehicleCloud(a).size(), 2u);
    expectError([&] { ds.loadVehicleImage(a); },
                {dir.file("vehicle-side/image/015344.jpg"), "vehicle_image_path", "not found"});
    expectError([&] { ds.loadInfrastructureImage(a); },
                {dir.file("infrastructure-side/image/000009.jpg"), "infrastructure_image_path", "not found"});
  }
}
