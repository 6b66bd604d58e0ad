// DAIR-V2X-C per-side frame lists and the camera view: the view's projection by hand, the
// reader's errors on a missing or malformed data_info.json, and, on the real development subset
// when present (../shared/data/dair-v2x-c-example from the project root), every sweep of each
// side in time order with its labels' centres mostly inside the camera view.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/dair_v2x_c_sides.h"
#include "dh_vlm/data/labels.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <unistd.h>

namespace dh_vlm
{
namespace data
{
namespace
{
TEST(CameraView, ProjectsByHand)
{
  CameraView v;
  // LiDAR x forward -> camera z, LiDAR y left -> camera -x, LiDAR z up -> camera -y.
  Eigen::Matrix3d r;
  r << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  v.lidar_to_camera.linear() = r;
  v.K << 1000, 0, 960, 0, 1000, 540, 0, 0, 1;
  EXPECT_TRUE(v.sees(Eigen::Vector3d(10, 0, 0)));
  EXPECT_FALSE(v.sees(Eigen::Vector3d(-10, 0, 0)));
  // u = 960 - 1000 * 10 / 10 = -40: outside, inside with a 50 px margin.
  EXPECT_FALSE(v.sees(Eigen::Vector3d(10, 10, 0)));
  EXPECT_TRUE(v.sees(Eigen::Vector3d(10, 10, 0), 50.0));
  // v = 540 + 1000 * 6 / 10 = 1140 > 1080.
  EXPECT_FALSE(v.sees(Eigen::Vector3d(10, 0, -6)));
}

TEST(DairV2xCSideFrames, MissingAndMalformedInfo)
{
  const std::filesystem::path root =
      std::filesystem::temp_directory_path() / ("dh_vlm_sides_" + std::to_string(::getpid()));
  std::filesystem::create_directories(root / "vehicle-side");
  EXPECT_THROW(readDairV2xCSideFrames(root.string(), DairSide::kVehicle), Error);
  std::ofstream(root / "vehicle-side" / "data_info.json") << "[{\"pointcloud_path\": \"velodyne/1.pcd\"}]";
  try
  {
    readDairV2xCSideFrames(root.string(), DairSide::kVehicle);
    ADD_FAILURE() << "no error";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("pointcloud_timestamp"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(root);
}

TEST(DairV2xCSideFrames, RealDevelopmentSubset)
{
  const std::string root = std::string(DH_VLM_TEST_DATA_DIR) + "/../../../shared/data/dair-v2x-c-example";
  if (!std::filesystem::is_directory(root))
  {
    GTEST_SKIP() << "real DAIR-V2X-C development subset not found at " << root;
  }
  for (const DairSide side : {DairSide::kVehicle, DairSide::kInfrastructure})
  {
    int skipped = -1;
    const std::vector<DairSideSweep> frames = readDairV2xCSideFrames(root, side, false, &skipped);
    ASSERT_FALSE(frames.empty());
    EXPECT_EQ(skipped, 0);
    int in_view = 0, labels = 0;
    for (std::size_t k = 0; k < frames.size(); ++k)
    {
      if (k > 0)
      {
        EXPECT_GT(frames[k].pointcloud_timestamp_us, frames[k - 1].pointcloud_timestamp_us);
      }
      EXPECT_TRUE(dairSideLidarToWorld(frames[k]).matrix().allFinite());
      const std::optional<CameraView> view = dairSideCameraView(frames[k]);
      ASSERT_TRUE(view.has_value());
      for (const Label& l : readLabels(frames[k].label_path))
      {
        if (l.box.l > 0.0)
        {
          ++labels;
          in_view += view->sees(l.box.center, 400.0);
        }
      }
    }
    std::printf("%s: %zu frames, %d labels with a 3-D box, %d centres in the camera view (+400 px)\n",
                side == DairSide::kVehicle ? "vehicle" : "infrastructure", frames.size(), labels, in_view);
    // The release labels what its camera sees.
    EXPECT_GE(in_view, 0.95 * labels);
  }
}

}  // namespace
}  // namespace data
}  // namespace dh_vlm
