// Helpers shared by the bag-conversion tests (the plain gtest dairv2x_bag_test and the rostest
// node dairv2x_bag_node): a synthetic SPD data set made by sim::synthesizeSpd, per-topic
// message counts of a bag, a tf2 buffer filled from a bag, and a transform comparison.
#pragma once

#include "dh_vlm/ros/dairv2x_bag.h"
#include "dh_vlm/ros/names.h"
#include "dh_vlm/sim/synthesize.h"

#include <gtest/gtest.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <tf2/buffer_core.h>
#include <tf2_msgs/TFMessage.h>

#include <Eigen/Geometry>

#include <unistd.h>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace dh_vlm_test
{
// A scratch folder under the temp directory, removed with the object.
class TempDir
{
public:
  explicit TempDir(const std::string& name)
      : path_(std::filesystem::temp_directory_path() / ("dh_vlm_" + name + "_" + std::to_string(::getpid())))
  {
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir()
  {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const
  {
    return path_;
  }

private:
  std::filesystem::path path_;
};

// One synthetic sequence ("0000") of `frames` frames in dir. The unprotected-left family makes
// the ego turn, which the tf tests need (a static world-frame SPD correction would be wrong
// only then); small images keep the optional camera data cheap.
inline void synthesizeSequence(const std::string& dir, int frames, bool images)
{
  dh_vlm::sim::SynthesisOptions options;
  options.out_dir = dir;
  options.sequences = 1;
  options.frames = frames;
  options.seed = 7;
  options.scenario = "unprotected_left";
  options.images = images;
  options.image_width = 64;
  options.image_height = 36;
  dh_vlm::sim::synthesizeSpd(options);
}

inline std::map<std::string, std::size_t> countTopics(const std::string& bag_path)
{
  rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
  rosbag::View view(bag);
  std::map<std::string, std::size_t> counts;
  for (const rosbag::MessageInstance& m : view)
  {
    ++counts[m.getTopic()];
  }
  return counts;
}

// Fills a tf2 buffer from the bag's /tf and /tf_static, as a tf2_ros listener would.
inline void fillBuffer(const std::string& bag_path, tf2::BufferCore& buffer)
{
  namespace names = dh_vlm::rosglue;
  rosbag::Bag bag(bag_path, rosbag::bagmode::Read);
  rosbag::View view(bag, rosbag::TopicQuery(std::vector<std::string>{names::kTfTopic, names::kTfStaticTopic}));
  for (const rosbag::MessageInstance& m : view)
  {
    const auto msg = m.instantiate<tf2_msgs::TFMessage>();
    ASSERT_TRUE(msg != nullptr);
    const bool is_static = m.getTopic() == names::kTfStaticTopic;
    for (const auto& t : msg->transforms)
    {
      buffer.setTransform(t, "bag", is_static);
    }
  }
}

// Translation distance (m) and rotation angle (rad) between two transforms within tolerance.
inline void expectSameTransform(const Eigen::Isometry3d& expected, const Eigen::Isometry3d& actual, double tol_m,
                                double tol_rad, const std::string& what)
{
  const Eigen::Isometry3d d = expected.inverse() * actual;
  EXPECT_LT(d.translation().norm(), tol_m) << what << "\nexpected\n"
                                           << expected.matrix() << "\nactual\n"
                                           << actual.matrix();
  EXPECT_LT(Eigen::AngleAxisd(d.rotation()).angle(), tol_rad) << what;
}

// A synthetic SPD sequence of `frames` frames (camera images with `images`) in a temporary
// folder, and its bag written without images: the data both bag tests start from.
struct SequenceBag
{
  TempDir dir;
  std::string sequence_id = "0000";
  std::unique_ptr<dh_vlm::data::SpdDataset> dataset;
  std::string bag_path;
  dh_vlm::rosglue::BagSummary summary;

  SequenceBag(const std::string& name, int frames, bool images) : dir(name)
  {
    synthesizeSequence((dir.path() / "spd").string(), frames, images);
    dataset = std::make_unique<dh_vlm::data::SpdDataset>((dir.path() / "spd").string());
    bag_path = (dir.path() / "example.bag").string();
    summary =
        dh_vlm::rosglue::writeSpdSequenceBag(*dataset, sequence_id, bag_path, dh_vlm::rosglue::BagWriterOptions());
  }
};

}  // namespace dh_vlm_test
