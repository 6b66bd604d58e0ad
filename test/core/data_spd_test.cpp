// V2X-Seq-SPD writer -> reader round trips, tolerant data_info parsing, error paths,
// skip_missing accounting, roots without image files, and the SPD offset convention and ego
// futures on a hand-built sequence (spd_hand_fixture.h) with hand-computed expectations.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/data/spd_writer.h"
#include "spd_hand_fixture.h"

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <cmath>
#include <filesystem>

using namespace dh_vlm::data;
using dh_vlm_test::expectError;
using dh_vlm_test::ScratchDir;
namespace hand_spd = dh_vlm_test::hand_spd;
namespace fs = std::filesystem;

namespace
{
Eigen::Isometry3d pose(double x, double y, double z, double yaw)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, z);
  return t;
}

Label box(const std::string& track, ObjectClass cls, double x, double y)
{
  Label l;
  l.token = "tok-" + track;
  l.type = cls;
  l.track_id = track;
  l.box.center = Eigen::Vector3d(x, y, -1.0);
  l.box.l = 4.0;
  l.box.w = 2.0;
  l.box.h = 1.5;
  l.box.yaw = 0.3;
  return l;
}

PointCloud cloud(int n, double t0, bool with_time)
{
  PointCloud c;
  for (int i = 0; i < n; ++i)
  {
    c.points.emplace_back(0.5f * i, -0.25f * i, 0.1f);
    c.intensity.push_back(static_cast<float>(with_time ? (i * 7) % 256 : 0.01 * i));
    if (with_time)
      c.timestamp.push_back(t0 + 1e-3 * i);
  }
  return c;
}

SpdCameraData camera(std::int64_t stamp)
{
  SpdCameraData cam;
  cam.image = cv::Mat(36, 64, CV_8UC3, cv::Scalar(10, 120, 230));
  cam.image_timestamp_us = stamp;
  cam.intrinsic.K << 50, 0, 32, 0, 51, 18, 0, 0, 1;
  cam.intrinsic.D = {0.1, 0, 0, 0, 0};
  cam.intrinsic.width = 64;
  cam.intrinsic.height = 36;
  cam.lidar_to_camera = pose(0.1, 0.2, 0.3, 0.4);
  Label l = box("7", ObjectClass::kPedestrian, 3, 4);
  l.box_2d = {1, 2, 30, 20};
  cam.labels = {l};
  return cam;
}

// Two sequences; in the first the vehicle frames are added out of time order.
struct Written
{
  std::vector<SpdVehicleFrameData> veh;
  std::vector<SpdInfraFrameData> inf;
  std::vector<SpdCooperativePairData> pairs;
  HdMap map;
  SpdSplit split;
};

Written writeSmall(const std::string& root)
{
  Written w;
  SpdWriter writer(root);
  for (int seq = 0; seq < 2; ++seq)
  {
    writer.beginSequence(formatSequenceId(seq + 3), seq == 0 ? "locA" : "locB");
    const std::int64_t base = 1626155123000000LL + 10000000LL * seq;
    const std::int64_t order[2] = {100000, 0};
    for (int k = 0; k < 2; ++k)
    {
      SpdVehicleFrameData v;
      v.pointcloud_timestamp_us = base + order[k];
      v.cloud = cloud(5 + k, (base + order[k]) * 1e-6, true);
      v.lidar_labels = {box("1", ObjectClass::kCar, 10 + k, 2), box("2", ObjectClass::kTruck, -5, 1)};
      v.lidar_to_novatel = pose(1.2, 0, 1.5, 0.01);
      v.novatel_to_world = pose(100 + k, 50, 0.4, 0.2 * k);
      if (k == 0)
        v.camera = camera(base + order[k] - 4000);
      v.frame_id = writer.addVehicleFrame(v);
      w.veh.push_back(v);

      SpdInfraFrameData i;
      i.pointcloud_timestamp_us = base + order[k] + 30000;
      i.cloud = cloud(4, 0, false);
      i.lidar_labels = {box("1", ObjectClass::kCar, 20, -3)};
      i.virtuallidar_to_world = pose(110, 40, 6, 2.3);
      i.camera_ip = "10.0.0." + std::to_string(k);
      i.camera_id = "cam" + std::to_string(k);
      i.lidar_id = "lidar" + std::to_string(k);
      if (k == 1)
        i.camera = camera(base + order[k] + 25000);
      i.frame_id = writer.addInfrastructureFrame(i);
      w.inf.push_back(i);

      SpdCooperativePairData p;
      p.vehicle_frame = v.frame_id;
      p.infrastructure_frame = i.frame_id;
      p.system_error_offset = {-0.7 + k, -0.14};
      Label c = box("1", ObjectClass::kCar, 10, 2);
      c.has_cooperative = true;
      c.cooperative = {
          "coop", v.pointcloud_timestamp_us, i.pointcloud_timestamp_us, v.frame_id, i.frame_id, "1", "1", "vt", "it"};
      p.labels = {c};
      writer.addCooperativePair(p);
      w.pairs.push_back(p);
    }
    writer.endSequence();
  }
  MapLane lane;
  lane.id = "L";
  lane.lane_type = "CITY_DRIVING";
  lane.centerline = {{0, 0}, {10, 0}};
  w.map.location = "locA";
  w.map.lanes = {lane};
  writer.writeMap(w.map);
  w.split.cooperative_split.train = {"0003"};
  w.split.cooperative_split.val = {"0004"};
  w.split.vehicle_split.test = {"0004"};
  writer.setSplit(w.split);
  writer.finish();
  return w;
}

void expectLabelsEqual(const std::vector<Label>& a, const std::vector<Label>& b)
{
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i)
  {
    EXPECT_EQ(a[i].token, b[i].token);
    EXPECT_EQ(a[i].type, b[i].type);
    EXPECT_EQ(a[i].track_id, b[i].track_id);
    EXPECT_EQ(a[i].box.center, b[i].box.center);
    EXPECT_EQ(a[i].box.yaw, b[i].box.yaw);
    EXPECT_EQ(a[i].box.l, b[i].box.l);
    EXPECT_EQ(a[i].box_2d.xmax, b[i].box_2d.xmax);
    EXPECT_EQ(a[i].has_cooperative, b[i].has_cooperative);
    EXPECT_EQ(a[i].cooperative.inf_pointcloud_timestamp_us, b[i].cooperative.inf_pointcloud_timestamp_us);
    EXPECT_EQ(a[i].cooperative.veh_frame_id, b[i].cooperative.veh_frame_id);
  }
}

void expectCloudsEqual(const PointCloud& a, const PointCloud& b)
{
  EXPECT_EQ(a.points, b.points);
  EXPECT_EQ(a.intensity, b.intensity);
  EXPECT_EQ(a.timestamp, b.timestamp);
}
}  // namespace

TEST(DataSpd, WriterReaderRoundTrip)
{
  ScratchDir dir;
  const Written w = writeSmall(dir.str());
  const SpdDataset ds(dir.str());
  EXPECT_EQ(ds.skipped().count(), 0u);
  ASSERT_EQ(ds.vehicleFrames().size(), 4u);
  ASSERT_EQ(ds.infrastructureFrames().size(), 4u);
  ASSERT_EQ(ds.cooperativePairs().size(), 4u);
  EXPECT_EQ(ds.sequenceIds(), (std::vector<std::string>{"0003", "0004"}));

  for (std::size_t n = 0; n < w.veh.size(); ++n)
  {
    const SpdVehicleFrameData& in = w.veh[n];
    const SpdVehicleFrame& f = ds.vehicleFrame(in.frame_id);
    EXPECT_EQ(f.frame_id, formatFrameId(static_cast<int>(n)));
    EXPECT_EQ(f.sequence_id, n < 2 ? "0003" : "0004");
    EXPECT_EQ(f.intersection_loc, n < 2 ? "locA" : "locB");
    EXPECT_EQ(f.pointcloud_timestamp_us, in.pointcloud_timestamp_us);
    EXPECT_EQ(f.num_frames, 2);
    // Frames were added later-first, so the sequence starts at the second one written.
    EXPECT_EQ(f.start_frame_id, formatFrameId(static_cast<int>(n / 2 * 2 + 1)));
    EXPECT_EQ(f.end_frame_id, formatFrameId(static_cast<int>(n / 2 * 2)));
    EXPECT_EQ(f.pointcloud_path, "velodyne/" + f.frame_id + ".pcd");
    expectCloudsEqual(ds.loadVehicleCloud(f), in.cloud);
    expectLabelsEqual(ds.loadVehicleLidarLabels(f), in.lidar_labels);
    const VehicleCalib c = ds.loadVehicleCalib(f);
    EXPECT_TRUE(c.lidar_to_novatel.isApprox(in.lidar_to_novatel, 1e-15));
    EXPECT_TRUE(c.novatel_to_world.isApprox(in.novatel_to_world, 1e-15));
    EXPECT_TRUE(c.lidarToWorld().isApprox(in.novatel_to_world * in.lidar_to_novatel, 1e-15));
    EXPECT_EQ(c.camera_intrinsic.has_value(), in.camera.has_value());
    if (in.camera)
    {
      EXPECT_EQ(f.image_timestamp_us, in.camera->image_timestamp_us);
      EXPECT_TRUE(c.lidar_to_camera->isApprox(in.camera->lidar_to_camera, 1e-15));
      EXPECT_TRUE(c.camera_intrinsic->K.isApprox(in.camera->intrinsic.K));
      EXPECT_EQ(c.camera_intrinsic->D, in.camera->intrinsic.D);
      const cv::Mat img = ds.loadVehicleImage(f);
      ASSERT_EQ(img.rows, 36);
      ASSERT_EQ(img.cols, 64);
      // JPEG is lossy: the uniform colour comes back within a few levels.
      const cv::Scalar mean = cv::mean(img);
      EXPECT_NEAR(mean[0], 10, 4);
      EXPECT_NEAR(mean[1], 120, 4);
      EXPECT_NEAR(mean[2], 230, 4);
      expectLabelsEqual(ds.loadVehicleCameraLabels(f), in.camera->labels);
    }
    else
    {
      EXPECT_TRUE(f.image_path.empty());
      EXPECT_TRUE(ds.loadVehicleImage(f).empty());
      EXPECT_TRUE(ds.loadVehicleCameraLabels(f).empty());
    }
  }
  for (std::size_t n = 0; n < w.inf.size(); ++n)
  {
    const SpdInfraFrameData& in = w.inf[n];
    const SpdInfraFrame& f = ds.infrastructureFrame(in.frame_id);
    EXPECT_EQ(f.pointcloud_timestamp_us, in.pointcloud_timestamp_us);
    EXPECT_EQ(f.camera_ip, in.camera_ip);
    EXPECT_EQ(f.camera_id, in.camera_id);
    EXPECT_EQ(f.lidar_id, in.lidar_id);
    EXPECT_EQ(f.num_frames, 2);
    ASSERT_EQ(f.valid_frames_splits.size(), 1u);
    EXPECT_EQ(f.valid_frames_splits[0].start_frame_id, formatFrameId(static_cast<int>(n / 2 * 2 + 1)));
    expectCloudsEqual(ds.loadInfrastructureCloud(f), in.cloud);
    expectLabelsEqual(ds.loadInfrastructureLidarLabels(f), in.lidar_labels);
    const InfraCalib c = ds.loadInfrastructureCalib(f);
    EXPECT_TRUE(c.virtuallidar_to_world.isApprox(in.virtuallidar_to_world, 1e-15));
    EXPECT_EQ(c.virtuallidar_to_camera.has_value(), in.camera.has_value());
    EXPECT_EQ(ds.loadInfrastructureImage(f).empty(), !in.camera.has_value());
    if (in.camera)
      expectLabelsEqual(ds.loadInfrastructureCameraLabels(f), in.camera->labels);
  }
  for (std::size_t n = 0; n < w.pairs.size(); ++n)
  {
    const SpdCooperativePair* p = ds.pairOfVehicleFrame(w.pairs[n].vehicle_frame);
    ASSERT_NE(p, nullptr);
    EXPECT_EQ(p->infrastructure_frame, w.pairs[n].infrastructure_frame);
    EXPECT_EQ(p->vehicle_sequence, n < 2 ? "0003" : "0004");
    EXPECT_EQ(p->infrastructure_sequence, p->vehicle_sequence);
    EXPECT_DOUBLE_EQ(p->system_error_offset.delta_x, w.pairs[n].system_error_offset.delta_x);
    EXPECT_DOUBLE_EQ(p->system_error_offset.delta_y, -0.14);
    expectLabelsEqual(ds.loadCooperativeLabels(*p), w.pairs[n].labels);
    // The i2v transform follows the SPD convention on the written calibration.
    const auto& v = w.veh[n];
    const Eigen::Isometry3d expected =
        infraLidarToVehicleLidar(w.inf[n].virtuallidar_to_world, v.lidar_to_novatel, v.novatel_to_world,
                                 w.pairs[n].system_error_offset, OffsetConvention::kSpd);
    EXPECT_TRUE(ds.infraToVehicleLidar(*p).isApprox(expected, 1e-12));
  }
  const SpdSequence& s = ds.sequence("0003");
  EXPECT_EQ(s.intersection_loc, "locA");
  ASSERT_EQ(s.vehicle_frames.size(), 2u);
  // Sorted by time: frame 000001 (t = base) before 000000 (t = base + 0.1 s).
  EXPECT_EQ(ds.vehicleFrames()[s.vehicle_frames[0]].frame_id, "000001");
  EXPECT_EQ(ds.cooperativePairs()[s.cooperative_pairs[0]].vehicle_frame, "000001");
  ASSERT_EQ(s.infrastructure_frames.size(), 2u);
  EXPECT_EQ(ds.infrastructureFrames()[s.infrastructure_frames[0]].frame_id, "000001");
  const auto poses = ds.vehiclePoses("0003");
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[0].timestamp_us, w.veh[1].pointcloud_timestamp_us);
  EXPECT_TRUE(poses[0].lidar_to_world.isApprox(w.veh[1].novatel_to_world * w.veh[1].lidar_to_novatel));

  ASSERT_TRUE(ds.hasMap("locA"));
  EXPECT_FALSE(ds.hasMap("locB"));
  EXPECT_EQ(ds.loadMap("locA").lanes[0].centerline, w.map.lanes[0].centerline);
  const auto split = ds.loadSplit();
  ASSERT_TRUE(split.has_value());
  EXPECT_EQ(split->cooperative_split.train, w.split.cooperative_split.train);
  EXPECT_EQ(split->cooperative_split.val, w.split.cooperative_split.val);
  EXPECT_EQ(split->vehicle_split.test, w.split.vehicle_split.test);
  EXPECT_TRUE(split->batch_split.train.empty());
}

TEST(DataSpd, ToleratesStringNumbersNumericTimestampsAndSidePrefixedPaths)
{
  ScratchDir dir;
  const Written w = writeSmall(dir.str());
  const std::string info = dir.file("vehicle-side/data_info.json");
  nlohmann::json j = nlohmann::json::parse(dh_vlm_test::readText(info));
  for (auto& r : j)
  {
    r["pointcloud_path"] = "vehicle-side/" + r["pointcloud_path"].get<std::string>();
    r["pointcloud_timestamp"] = std::stoll(r["pointcloud_timestamp"].get<std::string>());
    r["num_frames"] = std::to_string(r["num_frames"].get<int>());
    r["frame_id"] = r["frame_id"];
  }
  dh_vlm_test::writeText(info, j.dump());
  const std::string coop = dir.file("cooperative/data_info.json");
  nlohmann::json c = nlohmann::json::parse(dh_vlm_test::readText(coop));
  c[0]["system_error_offset"]["delta_x"] = "-0.7";
  dh_vlm_test::writeText(coop, c.dump());
  const SpdDataset ds(dir.str());
  const SpdVehicleFrame& f = ds.vehicleFrame(w.veh[0].frame_id);
  EXPECT_EQ(f.num_frames, 2);
  EXPECT_EQ(f.pointcloud_timestamp_us, w.veh[0].pointcloud_timestamp_us);
  expectCloudsEqual(ds.loadVehicleCloud(f), w.veh[0].cloud);
  EXPECT_DOUBLE_EQ(ds.cooperativePairs()[0].system_error_offset.delta_x, -0.7);
}

TEST(DataSpd, MissingOrMalformedDataInfoNamesTheFile)
{
  ScratchDir dir;
  writeSmall(dir.str());
  expectError([&] { SpdDataset(dir.file("nowhere")); }, {dir.file("nowhere"), "not found"});
  const std::string info = dir.file("infrastructure-side/data_info.json");
  fs::remove(info);
  expectError([&] { SpdDataset ds(dir.str()); }, {info, "file not found"});
  dh_vlm_test::writeText(info, "[{\"frame_id\": \"000000\",");
  expectError([&] { SpdDataset ds(dir.str()); }, {info, "malformed JSON"});
  dh_vlm_test::writeText(info, R"([{"frame_id": "000000", "sequence_id": "0003"}])");
  expectError([&] { SpdDataset ds(dir.str()); }, {info, "[0].pointcloud_timestamp", "missing"});
  // skip_missing does not hide a broken data_info.json: that is not a missing frame.
  DatasetOptions skip;
  skip.skip_missing = true;
  expectError([&] { SpdDataset ds(dir.str(), skip); }, {info, "[0].pointcloud_timestamp"});
}

TEST(DataSpd, MissingFrameFileThrowsOrIsSkippedAndCounted)
{
  ScratchDir dir;
  writeSmall(dir.str());
  const std::string pcd = dir.file("vehicle-side/velodyne/000002.pcd");
  fs::remove(pcd);
  expectError([&] { SpdDataset ds(dir.str()); },
              {pcd, "vehicle-side/data_info.json", "[2].pointcloud_path", "not found"});
  DatasetOptions skip;
  skip.skip_missing = true;
  const SpdDataset ds(dir.str(), skip);
  EXPECT_EQ(ds.vehicleFrames().size(), 3u);
  EXPECT_EQ(ds.cooperativePairs().size(), 3u);
  // The frame and the pair that referred to it.
  ASSERT_EQ(ds.skipped().count(), 2u);
  EXPECT_NE(ds.skipped().reasons[0].find("vehicle-side frame 000002"), std::string::npos);
  EXPECT_NE(ds.skipped().reasons[0].find("pointcloud_path"), std::string::npos);
  EXPECT_NE(ds.skipped().reasons[1].find("cooperative pair 000002/000002"), std::string::npos);
  EXPECT_EQ(ds.pairOfVehicleFrame("000002"), nullptr);
  EXPECT_EQ(ds.sequence("0004").vehicle_frames.size(), 1u);

  // A missing cooperative label drops only the pair.
  fs::remove(dir.file("cooperative/label/000003.json"));
  const SpdDataset ds2(dir.str(), skip);
  EXPECT_EQ(ds2.skipped().count(), 3u);
  EXPECT_EQ(ds2.cooperativePairs().size(), 2u);
  EXPECT_EQ(ds2.vehicleFrames().size(), 3u);
  EXPECT_NE(ds2.skipped().reasons[2].find("cooperative/label/000003.json"), std::string::npos);
}

TEST(DataSpd, BadCalibrationAtLoadTimeNamesFileAndField)
{
  ScratchDir dir;
  writeSmall(dir.str());
  const std::string calib = dir.file("vehicle-side/calib/lidar_to_novatel/000001.json");
  dh_vlm_test::writeText(calib, R"({"transform": {"rotation": [[1, 0], [0, 1]], "translation": [[0], [0], [0]]}})");
  const SpdDataset ds(dir.str());
  expectError([&] { ds.loadVehicleCalib(ds.vehicleFrame("000001")); }, {calib, "transform.rotation", "3x3"});
  expectError([&] { ds.vehiclePoses("0003"); }, {calib, "transform.rotation"});
  const std::string pcd = dir.file("infrastructure-side/velodyne/000000.pcd");
  fs::resize_file(pcd, 200);
  expectError([&] { ds.loadInfrastructureCloud(ds.infrastructureFrame("000000")); }, {pcd, "DATA"});
  expectError([&] { ds.sequence("0099"); }, {"sequence_id", "0099"});
  expectError([&] { ds.vehicleFrame("123456"); }, {"frame_id", "123456"});
}

TEST(DataSpd, WriterRejectsMisuse)
{
  ScratchDir dir;
  SpdWriter writer(dir.str());
  SpdVehicleFrameData v;
  expectError([&] { writer.addVehicleFrame(v); }, {"sequence_id"});
  writer.beginSequence("0000", "x");
  v.frame_id = "000001";
  writer.addVehicleFrame(v);
  expectError([&] { writer.addVehicleFrame(v); }, {"frame_id", "duplicate"});
  // Automatic ids skip the one taken explicitly.
  v.frame_id.clear();
  EXPECT_EQ(writer.addVehicleFrame(v), "000000");
  EXPECT_EQ(writer.addVehicleFrame(v), "000002");
  SpdCooperativePairData p;
  p.vehicle_frame = "000001";
  p.infrastructure_frame = "000009";
  expectError([&] { writer.addCooperativePair(p); }, {"infrastructure_frame", "000009"});
  writer.finish();
  // Frames without cameras read back with empty image paths.
  const SpdDataset ds(dir.str());
  EXPECT_EQ(ds.vehicleFrames().size(), 3u);
  EXPECT_TRUE(ds.vehicleFrames()[0].image_path.empty());
  EXPECT_FALSE(ds.loadSplit().has_value());
}

TEST(DataSpd, RootWithoutImageFilesReadsAndLoadingAnImageNamesTheFile)
{
  // The release ships images as a separate download: data_info names them, the files are not
  // there. The data set must still read every frame; only loading an image fails.
  ScratchDir dir;
  writeSmall(dir.str());
  fs::remove_all(dir.file("vehicle-side/image"));
  fs::remove_all(dir.file("infrastructure-side/image"));
  for (const bool skip_missing : {false, true})
  {
    DatasetOptions options;
    options.skip_missing = skip_missing;
    const SpdDataset ds(dir.str(), options);
    EXPECT_EQ(ds.skipped().count(), 0u);
    EXPECT_EQ(ds.vehicleFrames().size(), 4u);
    EXPECT_EQ(ds.infrastructureFrames().size(), 4u);
    EXPECT_EQ(ds.cooperativePairs().size(), 4u);
    const SpdVehicleFrame& f = ds.vehicleFrame("000000");
    ASSERT_FALSE(f.image_path.empty());
    EXPECT_EQ(ds.loadVehicleCloud(f).size(), 5u);
    expectError([&] { ds.loadVehicleImage(f); }, {ds.resolve("vehicle-side", f.image_path), "image_path", "not found"});
  }
}

TEST(DataSpdHandBuilt, OffsetConventionRecoversTheTruePolePoseAtEveryPair)
{
  ScratchDir dir;
  hand_spd::write(dir.str(), 20);
  const SpdDataset ds(dir.str());
  ASSERT_EQ(ds.vehicleFrames().size(), 20u);
  ASSERT_EQ(ds.cooperativePairs().size(), 20u);
  const SpdSequence& s = ds.sequence(hand_spd::kSequenceId);
  ASSERT_EQ(s.cooperative_pairs.size(), 20u);
  for (std::size_t k = 0; k < s.vehicle_frames.size(); ++k)
  {
    const SpdVehicleFrame& v = ds.vehicleFrames()[s.vehicle_frames[k]];
    const SpdCooperativePair& p = ds.cooperativePairs()[s.cooperative_pairs[k]];
    ASSERT_EQ(p.vehicle_frame, v.frame_id);
    const SpdInfraFrame& i = ds.infrastructureFrame(p.infrastructure_frame);
    // 10 Hz vehicle, infrastructure 30-32 ms later.
    EXPECT_EQ(v.pointcloud_timestamp_us - hand_spd::kStartUs, 100000LL * static_cast<long long>(k));
    const std::int64_t lag = i.pointcloud_timestamp_us - v.pointcloud_timestamp_us;
    EXPECT_GE(lag, 30000);
    EXPECT_LE(lag, 32000);
    EXPECT_DOUBLE_EQ(p.system_error_offset.delta_x, 0.3);
    EXPECT_DOUBLE_EQ(p.system_error_offset.delta_y, -0.2);

    // The parked car seen by both sides: its infrastructure box mapped through the SPD i2v
    // transform lands on its vehicle box; without the offset it misses by |offset|.
    const Label lv = ds.loadVehicleLidarLabels(v).at(0);
    const Label li = ds.loadInfrastructureLidarLabels(i).at(0);
    const Eigen::Isometry3d i2v = ds.infraToVehicleLidar(p);
    EXPECT_LT((i2v * li.box.center - lv.box.center).norm(), 1e-6) << "frame " << k;
    const VehicleCalib vc = ds.loadVehicleCalib(v);
    const Eigen::Isometry3d written = ds.loadInfrastructureCalib(i).virtuallidar_to_world;
    const Eigen::Isometry3d raw = infraLidarToVehicleLidar(written, vc.lidar_to_novatel, vc.novatel_to_world,
                                                           SystemErrorOffset{}, OffsetConvention::kSpd);
    EXPECT_NEAR((raw * li.box.center - lv.box.center).norm(), std::hypot(0.3, 0.2), 1e-6);
    // Through the world frame (as tf2 does): the corrected infrastructure pose is the same
    // static pole pose in every frame: 6 m high at (110, 40), looking north-west (135 deg).
    const Eigen::Isometry3d corrected =
        correctedInfraLidarToWorld(written, vc.lidarToWorld(), p.system_error_offset, OffsetConvention::kSpd);
    EXPECT_LT((corrected.translation() - Eigen::Vector3d(110, 40, 6)).norm(), 1e-9) << "frame " << k;
    EXPECT_TRUE(
        corrected.linear().isApprox(Eigen::AngleAxisd(0.75 * M_PI, Eigen::Vector3d::UnitZ()).toRotationMatrix(), 1e-9))
        << "frame " << k;
    EXPECT_TRUE((vc.lidarToWorld().inverse() * corrected).isApprox(i2v, 1e-9));
  }
}

TEST(DataSpdHandBuilt, EgoFutureFromTheCalibrationChain)
{
  ScratchDir dir;
  hand_spd::write(dir.str(), 20);
  const SpdDataset ds(dir.str());
  const auto poses = ds.vehiclePoses(hand_spd::kSequenceId);
  const EgoFuture first = computeEgoFuture(poses, 0);
  EXPECT_EQ(first.numValid(), 3);  // 20 frames = 1.9 s of future
  // 6 m/s straight for the first 0.5 s: 3 m along the novatel heading, seen from a LiDAR mounted
  // with a 0.5 deg yaw: (3 cos 0.5 deg, -3 sin 0.5 deg).
  EXPECT_NEAR(first.xy[0].x(), 3.0 * std::cos(0.5 * M_PI / 180.0), 1e-9);
  EXPECT_NEAR(first.xy[0].y(), -3.0 * std::sin(0.5 * M_PI / 180.0), 1e-9);
  EXPECT_NEAR(egoSpeed(poses, 5), 6.0, 1e-6);

  // Over 6 s the ego turns left within the first frame's 5 s future.
  ScratchDir longer;
  hand_spd::write(longer.str(), 60);
  const SpdDataset ds60(longer.str());
  const auto futures = ds60.egoFutures(hand_spd::kSequenceId);
  ASSERT_EQ(futures.size(), 60u);
  EXPECT_EQ(futures[0].command, DrivingCommand::kLeft);
  EXPECT_EQ(futures[0].numValid(), 10);
  // 0.5 s before the end only one step remains.
  EXPECT_EQ(futures[54].numValid(), 1);
  EXPECT_EQ(futures[0].xy, computeEgoFuture(ds60.vehiclePoses(hand_spd::kSequenceId), 0).xy);
}
