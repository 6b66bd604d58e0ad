// Plain gtest over the real DAIR-V2X-C development subset (../shared/data/dair-v2x-c-example
// beside the repository; skipped, naming the path, where it is absent, as on a user's clone):
// the record converted to a bag, frame counts of each side, the tf alignment of the paired
// roadside labels onto the vehicle's own boxes, and the ego future of the record's first frame
// against a computation by hand from its pose files. Numbers are printed, not only checked.
#include "bag_test_util.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/dair_v2x_c_to_spd.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/ros/conversions.h"
#include "dh_vlm/ros/dairv2x_bag.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/DrivingCommand.h>
#include <gtest/gtest.h>
#include <nav_msgs/Path.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <tf2/buffer_core.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace
{
namespace fs = std::filesystem;
using namespace dh_vlm;

// DH_VLM_TEST_DATA_DIR is <source>/test/data; the shared data lies beside the source root.
fs::path exampleRoot()
{
  return fs::weakly_canonical(fs::path(DH_VLM_TEST_DATA_DIR) / ".." / ".." / ".." / "shared" / "data" /
                              "dair-v2x-c-example");
}

#define SKIP_WITHOUT_DATA()                                                                                   \
  if (!fs::is_directory(exampleRoot()))                                                                       \
  {                                                                                                           \
    GTEST_SKIP() << "real DAIR-V2X-C subset not found at " << exampleRoot().string()                          \
                 << " (it lives beside the repository in the project's workspace, not in the clone)";         \
  }

double percentile(std::vector<double> v, double q)
{
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::floor(q * (v.size() - 1)))];
}

bool isVehicleClass(data::ObjectClass c)
{
  return c == data::ObjectClass::kCar || c == data::ObjectClass::kVan || c == data::ObjectClass::kBus ||
         c == data::ObjectClass::kTruck;
}

struct Converted
{
  dh_vlm_test::TempDir dir{"dairv2x_real_test"};
  std::unique_ptr<data::DairV2xCDataset> dataset;
  std::string bag_path;
  rosglue::BagSummary summary;

  static Converted& get()
  {
    static Converted c;
    return c;
  }

private:
  Converted()
  {
    dataset = std::make_unique<data::DairV2xCDataset>(exampleRoot().string());
    bag_path = (dir.path() / "record.bag").string();
    summary = rosglue::writeDairV2xCBag(*dataset, bag_path, rosglue::BagWriterOptions());
  }
};

TEST(DairV2xReal, EveryFrameOfTheRecordInTheBag)
{
  SKIP_WITHOUT_DATA();
  Converted& c = Converted::get();
  const data::DairV2xCDataset& ds = *c.dataset;
  ASSERT_EQ(ds.records().size(), 1u);
  const data::DairV2xCRecord& record = ds.records()[0];
  const std::size_t nv = ds.vehicleFrames().size();
  const std::size_t ni = ds.infrastructureFrames().size();
  const std::size_t np = ds.frames().size();
  std::printf("real DAIR-V2X-C: record %s at %s: %zu vehicle, %zu roadside frames, %zu pairs\n",
              record.batch_id.c_str(), record.intersection_loc.c_str(), nv, ni, np);
  EXPECT_EQ(record.vehicle_frames.size(), nv);
  EXPECT_EQ(record.infrastructure_frames.size(), ni);
  EXPECT_EQ(record.pairs.size(), np);
  EXPECT_EQ(c.summary.vehicle_frames, nv);
  EXPECT_EQ(c.summary.infrastructure_frames, ni);
  EXPECT_EQ(c.summary.cooperative_frames, np);
  EXPECT_EQ(c.summary.cooperative_label_frames, np);
  EXPECT_EQ(c.summary.vehicle_label_frames, nv - np);
  EXPECT_EQ(c.summary.infrastructure_label_frames, ni);
  EXPECT_EQ(c.summary.frames_without_pose, 0u);
  const auto counts = dh_vlm_test::countTopics(c.bag_path);
  EXPECT_EQ(counts.at(rosglue::kVehiclePointsTopic), nv);
  EXPECT_EQ(counts.at(rosglue::kInfrastructurePointsTopic), ni);
  EXPECT_EQ(counts.at(rosglue::kGroundTruthEgoFutureTopic), nv);
  EXPECT_EQ(counts.at(rosglue::kVehicleCommandTopic), nv);
  EXPECT_EQ(counts.at(rosglue::kGroundTruthObjectListTopic), nv);
  EXPECT_EQ(counts.at(rosglue::kInfrastructureGroundTruthObjectListTopic), ni);
  std::printf("  bag: %.1f s, %zu messages on %zu topics\n", c.summary.durationSeconds(),
              [&]()
              {
                std::size_t n = 0;
                for (const auto& [t, k] : counts)
                  n += k;
                return n;
              }(),
              counts.size());

  // Each side's clouds in time order at its own stamps.
  rosbag::Bag bag(c.bag_path, rosbag::bagmode::Read);
  std::vector<std::int64_t> stamps;
  for (const rosbag::MessageInstance& m :
       rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kInfrastructurePointsTopic))))
  {
    stamps.push_back(rosglue::microsecondsFromTime(m.getTime()));
  }
  ASSERT_EQ(stamps.size(), ni);
  for (std::size_t k = 0; k < ni; ++k)
  {
    EXPECT_EQ(stamps[k], ds.infrastructureFrames()[record.infrastructure_frames[k]].pointcloud_timestamp_us);
  }
}

TEST(DairV2xReal, PairedRoadsideLabelsLandOnTheVehiclesBoxesThroughTf)
{
  SKIP_WITHOUT_DATA();
  Converted& c = Converted::get();
  const data::DairV2xCDataset& ds = *c.dataset;
  tf2::BufferCore tf(ros::Duration(3600.0));
  dh_vlm_test::fillBuffer(c.bag_path, tf);
  std::vector<double> gaps;
  for (const data::DairV2xCFrame& pair : ds.frames())
  {
    const data::DairV2xCSideFrame* v = ds.vehicleFrame(pair.vehicle_frame);
    const data::DairV2xCSideFrame* i = ds.infrastructureFrame(pair.infrastructure_frame);
    ASSERT_TRUE(v && i);
    const Eigen::Isometry3d i2v = rosglue::fromTransformMsg(
        tf.lookupTransform(rosglue::kVehicleLidarFrame, rosglue::timeFromMicroseconds(v->pointcloud_timestamp_us),
                           rosglue::kInfrastructureLidarFrame,
                           rosglue::timeFromMicroseconds(i->pointcloud_timestamp_us), rosglue::kWorldFrame)
            .transform);
    // The bag's lookup is the devkit's corrected infrastructure -> vehicle transform, up to tf's
    // quaternion of the release's not quite orthonormal rotations (0.2 mm at 3 km world
    // coordinates).
    dh_vlm_test::expectSameTransform(ds.infraToVehicleLidar(pair), i2v, 1e-3, 1e-6, "pair " + pair.vehicle_frame);
    const std::vector<data::Label> own = ds.loadVehicleLabels(*v);
    for (const data::Label& r : ds.loadInfrastructureLabels(*i))
    {
      if (!isVehicleClass(r.type))
        continue;
      const Eigen::Vector3d p = i2v * r.box.center;
      double best = 1e9;
      for (const data::Label& o : own)
      {
        if (isVehicleClass(o.type))
          best = std::min(best, (o.box.center - p).head<2>().norm());
      }
      if (best < 4.0)  // the same object seen by both sides
        gaps.push_back(best);
    }
  }
  ASSERT_GE(gaps.size(), 20u);
  const double median = percentile(gaps, 0.5);
  std::printf("  roadside vehicle labels on the vehicle's own through tf: %zu matches, median %.2f m, p90 %.2f m\n",
              gaps.size(), median, percentile(gaps, 0.9));
  EXPECT_LE(median, 1.0);
}

TEST(DairV2xReal, EgoFutureOfTheFirstFrameMatchesTheHandComputation)
{
  SKIP_WITHOUT_DATA();
  Converted& c = Converted::get();
  const data::DairV2xCDataset& ds = *c.dataset;
  const data::DairV2xCRecord& record = ds.records()[0];
  // Poses straight from the pose files: lidar -> world = novatel_to_world * lidar_to_novatel.
  const fs::path calib = exampleRoot() / "vehicle-side" / "calib";
  std::vector<std::pair<std::int64_t, Eigen::Isometry3d>> poses;
  for (std::size_t k : record.vehicle_frames)
  {
    const data::DairV2xCSideFrame& f = ds.vehicleFrames()[k];
    const Eigen::Isometry3d n = data::readTransform((calib / "novatel_to_world" / (f.frame_id + ".json")).string());
    const Eigen::Isometry3d l = data::readLidarToNovatel((calib / "lidar_to_novatel" / (f.frame_id + ".json")).string());
    poses.emplace_back(f.pointcloud_timestamp_us, n * l);
  }
  const auto& [t0, p0] = poses.front();
  std::vector<Eigen::Vector2d> expected(10, Eigen::Vector2d::Zero());
  std::vector<int> valid(10, 0);
  for (int k = 1; k <= 10; ++k)
  {
    const std::int64_t target = t0 + k * 500000;
    std::int64_t best = 100001;  // within 0.1 s
    for (const auto& [t, p] : poses)
    {
      if (std::llabs(t - target) < best)
      {
        best = std::llabs(t - target);
        expected[k - 1] = (p0.inverse() * p).translation().head<2>();
        valid[k - 1] = 1;
      }
    }
  }
  rosbag::Bag bag(c.bag_path, rosbag::bagmode::Read);
  nav_msgs::Path::ConstPtr path;
  for (const rosbag::MessageInstance& m :
       rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kGroundTruthEgoFutureTopic))))
  {
    path = m.instantiate<nav_msgs::Path>();
    break;
  }
  ASSERT_TRUE(path);
  EXPECT_EQ(rosglue::microsecondsFromTime(path->header.stamp), t0);
  int n_valid = 0;
  for (std::size_t i = 1; i < path->poses.size(); ++i)
  {
    const auto& pose = path->poses[i];
    const int k = static_cast<int>(std::lround((pose.header.stamp - path->header.stamp).toSec() / 0.5));
    ASSERT_GE(k, 1);
    ASSERT_LE(k, 10);
    EXPECT_EQ(valid[k - 1], 1) << "step " << k;
    EXPECT_NEAR(pose.pose.position.x, expected[k - 1].x(), 1e-6) << "step " << k;
    EXPECT_NEAR(pose.pose.position.y, expected[k - 1].y(), 1e-6) << "step " << k;
    ++n_valid;
  }
  EXPECT_EQ(n_valid, std::count(valid.begin(), valid.end(), 1));
  // The command follows the last valid waypoint's lateral offset (2 m rule).
  double last_y = 0.0;
  int last_k = 0;
  for (int k = 10; k >= 1; --k)
  {
    if (valid[k - 1])
    {
      last_y = expected[k - 1].y();
      last_k = k;
      break;
    }
  }
  const std::uint8_t command = last_y >= 2.0 ? dh_vlm::DrivingCommand::LEFT
                                             : (last_y <= -2.0 ? dh_vlm::DrivingCommand::RIGHT
                                                               : dh_vlm::DrivingCommand::STRAIGHT);
  for (const rosbag::MessageInstance& m :
       rosbag::View(bag, rosbag::TopicQuery(std::string(rosglue::kVehicleCommandTopic))))
  {
    EXPECT_EQ(m.instantiate<dh_vlm::DrivingCommand>()->command, command);
    break;
  }
  std::printf("  ego future of frame at %lld us: %d of 10 steps valid, last at %.1f s (%.2f, %.2f) m, command %d\n",
              static_cast<long long>(t0), n_valid, 0.5 * last_k, last_k ? expected[last_k - 1].x() : 0.0, last_y,
              command);
}

TEST(DairV2xReal, RecordAsSpdSequenceReadsBack)
{
  SKIP_WITHOUT_DATA();
  Converted& c = Converted::get();
  const fs::path spd = c.dir.path() / "spd";
  const data::DairV2xCToSpdSummary s = data::writeDairV2xCAsSpd(*c.dataset, spd.string());
  ASSERT_EQ(s.sequences.size(), 1u);
  const data::SpdDataset back(spd.string());
  const data::SpdSequence& seq = back.sequence(s.sequences[0].second);
  EXPECT_EQ(seq.vehicle_frames.size(), c.dataset->vehicleFrames().size());
  EXPECT_EQ(seq.infrastructure_frames.size(), c.dataset->infrastructureFrames().size());
  EXPECT_EQ(seq.cooperative_pairs.size(), c.dataset->frames().size());
  // The SPD pair's corrected transform equals the DAIR-V2X-C one up to the dropped z of the offset.
  for (const data::DairV2xCFrame& pair : c.dataset->frames())
  {
    const data::SpdCooperativePair* p = back.pairOfVehicleFrame(pair.vehicle_frame);
    ASSERT_NE(p, nullptr);
    const Eigen::Isometry3d a = c.dataset->infraToVehicleLidar(pair);
    const Eigen::Isometry3d b = back.infraToVehicleLidar(*p);
    EXPECT_LT((a.translation() - b.translation()).norm(), 0.05) << pair.vehicle_frame;
  }
}

}  // namespace
