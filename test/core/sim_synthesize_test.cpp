// End-to-end tests of the synthetic SPD generator: everything it writes reads back through
// SpdDataset, it is byte-identical for equal arguments, nobody overlaps, labels follow what the
// LiDARs really returned (checked by counting points in the written clouds), the calibration
// error and its system_error_offset cancel, each scenario family yields its conflict, and the
// street clutter reaches both clouds without ever being labelled.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/cloud_stats.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/sim/synthesize.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace fs = std::filesystem;
using dh_vlm::data::Box3d;
using dh_vlm::data::SpdDataset;
using dh_vlm::sim::SynthesisOptions;
using dh_vlm::sim::SynthesisStats;

namespace
{
std::string tempDir(const std::string& name)
{
  const fs::path p = fs::temp_directory_path() / ("dh_vlm_sim_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p.string();
}

// FNV-1a over the sorted relative paths and contents of every file.
std::uint64_t hashTree(const std::string& root)
{
  std::vector<std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(root))
  {
    if (e.is_regular_file())
    {
      files.push_back(fs::relative(e.path(), root).string());
    }
  }
  std::sort(files.begin(), files.end());
  std::uint64_t h = 1469598103934665603ULL;
  auto feed = [&](const std::string& s)
  {
    for (unsigned char c : s)
    {
      h = (h ^ c) * 1099511628211ULL;
    }
  };
  for (const auto& f : files)
  {
    feed(f);
    std::ifstream in(fs::path(root) / f, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    feed(ss.str());
  }
  return h;
}

// Points of a cloud inside a box, with the box grown by `grow` and points closer than
// `skip_bottom` to its bottom face ignored (ground returns).
int pointsInBox(const dh_vlm::data::PointCloud& cloud, const Box3d& b, double grow, double skip_bottom)
{
  int n = 0;
  const double c = std::cos(b.yaw);
  const double s = std::sin(b.yaw);
  for (const auto& pf : cloud.points)
  {
    const Eigen::Vector3d d = pf.cast<double>() - b.center;
    const double x = c * d.x() + s * d.y();
    const double y = -s * d.x() + c * d.y();
    if (std::fabs(x) <= b.l / 2 + grow && std::fabs(y) <= b.w / 2 + grow && d.z() <= b.h / 2 + grow &&
        d.z() >= -b.h / 2 + skip_bottom)
    {
      ++n;
    }
  }
  return n;
}

// Area of the intersection of two footprints by convex polygon clipping (Sutherland-Hodgman),
// independent of the simulator's separating-axis test.
std::vector<Eigen::Vector2d> footprint(const Box3d& b)
{
  const Eigen::Vector2d f(std::cos(b.yaw), std::sin(b.yaw));
  const Eigen::Vector2d l(-f.y(), f.x());
  const Eigen::Vector2d c = b.center.head<2>();
  return {c + f * b.l / 2 + l * b.w / 2, c - f * b.l / 2 + l * b.w / 2, c - f * b.l / 2 - l * b.w / 2,
          c + f * b.l / 2 - l * b.w / 2};
}

double overlapArea(const Box3d& a, const Box3d& b)
{
  std::vector<Eigen::Vector2d> poly = footprint(a);
  const auto clip = footprint(b);
  for (std::size_t i = 0; i < clip.size() && !poly.empty(); ++i)
  {
    const Eigen::Vector2d p = clip[i];
    const Eigen::Vector2d q = clip[(i + 1) % clip.size()];
    auto side = [&](const Eigen::Vector2d& x) { return (q - p).x() * (x - p).y() - (q - p).y() * (x - p).x(); };
    std::vector<Eigen::Vector2d> out;
    for (std::size_t k = 0; k < poly.size(); ++k)
    {
      const Eigen::Vector2d u = poly[k];
      const Eigen::Vector2d v = poly[(k + 1) % poly.size()];
      const double su = side(u);
      const double sv = side(v);
      if (su >= 0)
      {
        out.push_back(u);
      }
      if ((su >= 0) != (sv >= 0))
      {
        out.push_back(u + (v - u) * (su / (su - sv)));
      }
    }
    poly = out;
  }
  double area = 0.0;
  for (std::size_t k = 0; k < poly.size(); ++k)
  {
    const auto& u = poly[k];
    const auto& v = poly[(k + 1) % poly.size()];
    area += u.x() * v.y() - u.y() * v.x();
  }
  return std::fabs(area) / 2.0;
}

class SimSynthesize : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    dir_ = new std::string(tempDir("mix"));
    SynthesisOptions o;
    o.out_dir = *dir_;
    o.sequences = 4;
    o.frames = 50;
    o.seed = 2024;
    o.scenario = "mix";
    o.keep_truth = true;
    stats_ = new SynthesisStats(dh_vlm::sim::synthesizeSpd(o));
  }
  static void TearDownTestSuite()
  {
    fs::remove_all(*dir_);
    delete dir_;
    delete stats_;
  }
  static std::string* dir_;
  static SynthesisStats* stats_;
};
std::string* SimSynthesize::dir_ = nullptr;
SynthesisStats* SimSynthesize::stats_ = nullptr;
}  // namespace

TEST_F(SimSynthesize, ReaderReadsEverythingBack)
{
  SpdDataset ds(*dir_);
  EXPECT_EQ(ds.vehicleFrames().size(), 200u);
  EXPECT_EQ(ds.infrastructureFrames().size(), 200u);
  EXPECT_EQ(ds.cooperativePairs().size(), 200u);
  ASSERT_EQ(ds.sequenceIds().size(), 4u);
  for (const auto& f : ds.vehicleFrames())
  {
    const auto cloud = ds.loadVehicleCloud(f);
    EXPECT_GT(cloud.size(), 10000u);
    ASSERT_TRUE(cloud.hasTimestamp());
    EXPECT_NEAR(cloud.timestamp.front(), f.pointcloud_timestamp_us * 1e-6, 0.051);
    ds.loadVehicleLidarLabels(f);
    const auto calib = ds.loadVehicleCalib(f);
    EXPECT_NEAR(calib.lidar_to_novatel.translation().z(), 1.95, 1e-9);
  }
  for (const auto& f : ds.infrastructureFrames())
  {
    EXPECT_GT(ds.loadInfrastructureCloud(f).size(), 10000u);
    ds.loadInfrastructureLidarLabels(f);
    ds.loadInfrastructureCalib(f);
  }
  std::set<std::string> split_ids;
  const auto split = ds.loadSplit();
  ASSERT_TRUE(split.has_value());
  for (const auto* part :
       {&split->cooperative_split.train, &split->cooperative_split.val, &split->cooperative_split.test})
  {
    split_ids.insert(part->begin(), part->end());
  }
  EXPECT_EQ(split_ids.size(), 4u);
  EXPECT_FALSE(split->cooperative_split.val.empty());
  for (const auto& id : ds.sequenceIds())
  {
    const auto& seq = ds.sequence(id);
    ASSERT_TRUE(ds.hasMap(seq.intersection_loc));
    const auto map = ds.loadMap(seq.intersection_loc);
    EXPECT_FALSE(map.lanes.empty());
    // The ego drives on the mapped lanes: its first pose lies within a lane width of a centre line.
    const auto poses = ds.vehiclePoses(id);
    ASSERT_EQ(poses.size(), 50u);
    const Eigen::Vector2d p = poses.front().lidar_to_world.translation().head<2>();
    double best = 1e9;
    for (const auto& lane : map.lanes)
    {
      for (const auto& q : lane.centerline)
      {
        best = std::min(best, (q - p).norm());
      }
    }
    EXPECT_LT(best, 6.0);
  }
}

TEST_F(SimSynthesize, HiddenAgentsHaveNoVehicleReturns)
{
  SpdDataset ds(*dir_);
  int hidden = 0;
  double counted = 0.0;
  double reported = 0.0;
  for (const auto& seq : stats_->per_sequence)
  {
    for (const auto& ft : seq.truth)
    {
      const auto cloud = ds.loadVehicleCloud(ds.vehicleFrame(ft.vehicle_frame));
      for (const auto& ob : ft.objects)
      {
        if (ob.vehicle_returns == 0)
        {
          ++hidden;
          EXPECT_EQ(pointsInBox(cloud, ob.box_vehicle, 0.0, 0.15), 0) << ft.vehicle_frame << " agent " << ob.agent;
        }
        else if (ob.box_vehicle.center.head<2>().norm() < 60.0)
        {
          reported += ob.vehicle_returns;
          counted += pointsInBox(cloud, ob.box_vehicle, 0.1, 0.15);
        }
      }
      // Cooperative labels that only the roadside saw have fewer points than a label needs.
      for (const auto& l : ds.loadCooperativeLabels(*ds.pairOfVehicleFrame(ft.vehicle_frame)))
      {
        if (l.cooperative.from_side == "inf")
        {
          // The reader maps the file's "-1" (absent) to an empty id.
          EXPECT_TRUE(l.cooperative.veh_track_id.empty()) << l.cooperative.veh_track_id;
          EXPECT_LT(pointsInBox(cloud, l.box, 0.0, 0.15), 3);
        }
      }
    }
  }
  EXPECT_GT(hidden, 50);
  // The counting itself finds the returns of visible agents (a few sit on the bottom 15 cm).
  EXPECT_GT(counted, 0.8 * reported);
}

TEST_F(SimSynthesize, NobodyOverlapsAndTheExpertNeverCollides)
{
  int pairs = 0;
  for (const auto& seq : stats_->per_sequence)
  {
    EXPECT_EQ(seq.ego_guard_stops, 0) << seq.scenario;
    for (const auto& ft : seq.truth)
    {
      std::vector<Box3d> boxes{ft.ego_world};
      for (const auto& ob : ft.objects)
      {
        boxes.push_back(ob.box_world);
      }
      for (std::size_t i = 0; i < boxes.size(); ++i)
      {
        for (std::size_t j = i + 1; j < boxes.size(); ++j)
        {
          if ((boxes[i].center - boxes[j].center).head<2>().norm() < 15.0)
          {
            ++pairs;
            EXPECT_LT(overlapArea(boxes[i], boxes[j]), 1e-6) << seq.scenario << " " << ft.vehicle_frame;
          }
        }
      }
    }
  }
  EXPECT_GT(pairs, 1000);
}

TEST_F(SimSynthesize, TrackIdsAreStableAndPosesConsistent)
{
  // Vehicle labels taken to the world with the written calibration move smoothly per track.
  SpdDataset ds(*dir_);
  std::map<std::string, std::pair<std::int64_t, Eigen::Vector3d>> last;
  int steps = 0;
  for (const auto& f : ds.vehicleFrames())
  {
    const auto calib = ds.loadVehicleCalib(f);
    for (const auto& l : ds.loadVehicleLidarLabels(f))
    {
      const Eigen::Vector3d w = calib.lidarToWorld() * l.box.center;
      const std::string key = f.sequence_id + "/" + l.track_id;
      auto it = last.find(key);
      if (it != last.end() && f.pointcloud_timestamp_us - it->second.first < 120000)
      {
        ++steps;
        EXPECT_LT((w - it->second.second).norm(), 1.6) << key;
      }
      last[key] = {f.pointcloud_timestamp_us, w};
    }
  }
  EXPECT_GT(steps, 500);
}

TEST_F(SimSynthesize, SystemErrorOffsetCorrectsTheRoadsidePose)
{
  // Stationary agents seen by both sides: the infrastructure box mapped with the SPD
  // alignment (offset applied) lands on the cooperative label; without the offset it does not.
  SpdDataset ds(*dir_);
  std::vector<double> with_offset;
  std::vector<double> without;
  for (const auto& pair : ds.cooperativePairs())
  {
    const auto& vf = ds.vehicleFrame(pair.vehicle_frame);
    const auto& inf = ds.infrastructureFrame(pair.infrastructure_frame);
    const Eigen::Isometry3d t = ds.infraToVehicleLidar(pair);
    const auto vcal = ds.loadVehicleCalib(vf);
    const auto ical = ds.loadInfrastructureCalib(inf);
    const Eigen::Isometry3d t0 =
        dh_vlm::data::infraLidarToVehicleLidar(ical.virtuallidar_to_world, vcal.lidar_to_novatel, vcal.novatel_to_world,
                                               dh_vlm::data::SystemErrorOffset{}, dh_vlm::data::OffsetConvention::kSpd);
    std::map<std::string, Eigen::Vector3d> inf_boxes;
    for (const auto& l : ds.loadInfrastructureLidarLabels(inf))
    {
      inf_boxes[l.track_id] = l.box.center;
    }
    for (const auto& l : ds.loadCooperativeLabels(pair))
    {
      auto it = inf_boxes.find(l.cooperative.inf_track_id);
      if (l.cooperative.from_side != "coop" || it == inf_boxes.end())
      {
        continue;
      }
      with_offset.push_back((t * it->second - l.box.center).norm());
      without.push_back((t0 * it->second - l.box.center).norm());
    }
  }
  ASSERT_GT(with_offset.size(), 100u);
  auto quantile = [](std::vector<double> v, double q)
  {
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(q * (v.size() - 1))];
  };
  EXPECT_LT(quantile(with_offset, 0.25), 0.01);
  EXPECT_GT(quantile(without, 0.25), quantile(with_offset, 0.25) + 0.02);
}

TEST_F(SimSynthesize, EachFamilyProducesItsConflict)
{
  ASSERT_EQ(stats_->per_sequence.size(), 4u);
  const auto& ped = stats_->per_sequence[0];
  const auto& left = stats_->per_sequence[1];
  const auto& stalled = stats_->per_sequence[2];
  const auto& dense = stats_->per_sequence[3];
  EXPECT_EQ(ped.scenario, "occluded_pedestrian");
  EXPECT_EQ(left.scenario, "unprotected_left");
  EXPECT_EQ(stalled.scenario, "stalled_vehicle");
  EXPECT_EQ(dense.scenario, "dense");
  for (const auto* s : {&ped, &left, &stalled})
  {
    EXPECT_GT(s->key_conflict_frames, 5) << s->scenario;
    // Recount from the per-frame truth: the key agent in the corridor, no vehicle return,
    // enough roadside returns.
    int frames = 0;
    for (const auto& ft : s->truth)
    {
      for (const auto& ob : ft.objects)
      {
        frames += (ob.is_key && ob.in_corridor && ob.vehicle_returns == 0 && ob.infra_returns >= 3) ? 1 : 0;
      }
    }
    EXPECT_EQ(frames, s->key_conflict_frames) << s->scenario;
  }
  // The expert yields: it slows for the pedestrian, creeps to the line behind the oncoming car
  // and slows for the blockage (each started at 5 m/s or more).
  EXPECT_LT(ped.ego_min_speed, 4.0);
  EXPECT_LT(left.ego_min_speed, 2.0);
  EXPECT_LT(stalled.ego_min_speed, 4.0);
  EXPECT_GT(dense.agents_per_frame, 15.0);
  EXPECT_GT(dense.corridor_frames, 0);
  EXPECT_GE(stats_->cooperation_value, 0.3);
}

// Frame conventions of the release: the road lies ~1.7 m below the level virtual-LiDAR frame
// (whose calibrated height above the world road agrees) and 1.95 m below the roof LiDAR; the
// files store uint8 (vehicle) and float 0..1 (infrastructure) intensity.
TEST_F(SimSynthesize, FrameAndIntensityConventionsOfTheRelease)
{
  SpdDataset ds(*dir_);
  int checked = 0;
  for (std::size_t i = 0; i < ds.infrastructureFrames().size(); i += 10)
  {
    const auto& f = ds.infrastructureFrames()[i];
    const double height = ds.loadInfrastructureCalib(f).virtuallidar_to_world.translation().z();
    EXPECT_GE(height, 1.6 - 1e-9);
    EXPECT_LE(height, 1.8 + 1e-9);
    dh_vlm::data::CloudStatsAccumulator acc("infrastructure");
    acc.addCloud(ds.loadInfrastructureCloud(f),
                 dh_vlm::data::pcdFieldType(ds.resolve("infrastructure-side", f.pointcloud_path), "intensity"));
    acc.addLabels(ds.loadInfrastructureLidarLabels(f));
    const auto st = acc.finish();
    EXPECT_EQ(st.intensity_type, "float32");
    EXPECT_NEAR(st.ground_z, -height, 0.06) << f.frame_id;
    if (std::isfinite(st.car_bottom_z))
    {
      EXPECT_NEAR(st.car_bottom_z, -height, 0.1) << f.frame_id;
    }
    EXPECT_GE(st.intensity_percentiles[0], 0.0);
    EXPECT_LE(st.intensity_max, 1.0);
    EXPECT_GT(st.ahead_fraction, 0.999);
    EXPECT_GT(st.range_max, 150.0);
    ++checked;
  }
  for (std::size_t i = 0; i < ds.vehicleFrames().size(); i += 10)
  {
    const auto& f = ds.vehicleFrames()[i];
    dh_vlm::data::CloudStatsAccumulator acc("vehicle");
    acc.addCloud(ds.loadVehicleCloud(f),
                 dh_vlm::data::pcdFieldType(ds.resolve("vehicle-side", f.pointcloud_path), "intensity"));
    const auto st = acc.finish();
    EXPECT_EQ(st.intensity_type, "uint8");
    EXPECT_NEAR(st.ground_z, -1.95, 0.06) << f.frame_id;
    EXPECT_GT(st.intensity_percentiles[1], 20.0);
    EXPECT_LE(st.intensity_max, 255.0);
    EXPECT_LT(st.elevation_min, -24.0);
    EXPECT_GT(st.elevation_max, 10.0);
    ++checked;
  }
  EXPECT_EQ(checked, 40);
}

// The new classes of the release's mix appear in the labels: motorcyclists and tricyclists in
// traffic, barrow pushers on the crosswalks, cones and barrels at the kerbs.
TEST_F(SimSynthesize, RealClassMixIsLabelled)
{
  SpdDataset ds(*dir_);
  std::map<std::string, int> counts;
  for (const auto& p : ds.cooperativePairs())
  {
    for (const auto& l : ds.loadCooperativeLabels(p))
    {
      ++counts[dh_vlm::data::objectClassName(l.type)];
      if (l.type == dh_vlm::data::ObjectClass::kTrafficCone)
      {
        EXPECT_LT(l.box.h, 1.05);
        EXPECT_LT(l.box.l, 0.65);
      }
    }
  }
  for (const char* name : {"Car", "Motorcyclist", "TrafficCone", "Pedestrian", "Barrowlist"})
  {
    EXPECT_GT(counts[name], 0) << name;
  }
  // Tricyclists are 7 % of the two-wheelers and ride at the kerb, where the street clutter
  // hides them from both sides in this seed's 200 frames (2 labels without clutter): they are
  // in the traffic, and labelled whenever a side has enough points on one.
  int tricyclists = 0;
  for (const auto& seq : stats_->per_sequence)
  {
    for (const auto& ft : seq.truth)
    {
      for (const auto& ob : ft.objects)
      {
        if (ob.type == dh_vlm::data::ObjectClass::kTricyclist)
        {
          ++tricyclists;
          if (ob.vehicle_returns >= 3)
          {
            bool found = false;
            for (const auto& l : ds.loadVehicleLidarLabels(ds.vehicleFrame(ft.vehicle_frame)))
            {
              found = found || l.type == dh_vlm::data::ObjectClass::kTricyclist;
            }
            EXPECT_TRUE(found) << ft.vehicle_frame;
          }
        }
      }
    }
  }
  EXPECT_GT(tricyclists, 0);
}

// Street clutter is in both LiDARs' clouds (per-box returns of the ray caster, and for the
// vehicle recounted from the written cloud inside the clutter boxes), and no label sits on it.
TEST_F(SimSynthesize, ClutterInBothCloudsNeverLabelled)
{
  SpdDataset ds(*dir_);
  for (const auto& seq : stats_->per_sequence)
  {
    ASSERT_FALSE(seq.clutter.empty()) << seq.sequence_id;
    ASSERT_EQ(seq.vehicle_clutter_returns.size(), static_cast<std::size_t>(seq.frames));
    ASSERT_EQ(seq.infra_clutter_returns.size(), static_cast<std::size_t>(seq.frames));
    long veh = 0;
    long inf = 0;
    for (int k = 0; k < seq.frames; ++k)
    {
      veh += seq.vehicle_clutter_returns[k];
      inf += seq.infra_clutter_returns[k];
    }
    EXPECT_GT(veh, 200L * seq.frames) << seq.sequence_id;
    EXPECT_GT(inf, 200L * seq.frames) << seq.sequence_id;
    EXPECT_NEAR(seq.vehicle_clutter_points_per_frame, static_cast<double>(veh) / seq.frames, 1e-9);
    int kinds = 0;
    for (std::size_t k = 1; k < seq.clutter_items.size(); ++k)
    {
      kinds += seq.clutter_items[k] > 0 ? 1 : 0;
    }
    EXPECT_GE(kinds, 5) << seq.sequence_id;
    // Recount every 10th vehicle frame from the file: points inside the clutter boxes (moved
    // into the LiDAR frame with the written calibration), each point once.
    for (std::size_t t = 0; t < seq.truth.size(); t += 10)
    {
      const auto& frame = ds.vehicleFrame(seq.truth[t].vehicle_frame);
      const auto calib = ds.loadVehicleCalib(frame);
      const Eigen::Isometry3d world_to_lidar = (calib.novatel_to_world * calib.lidar_to_novatel).inverse();
      const auto cloud = ds.loadVehicleCloud(frame);
      std::vector<Box3d> boxes;
      for (const auto& c : seq.clutter)
      {
        boxes.push_back(dh_vlm::data::transformBox(c.box_world, world_to_lidar));
      }
      // Points binned on a 2 m grid, so that each box looks only at the points near it.
      std::map<std::pair<int, int>, std::vector<int>> cells;
      for (std::size_t i = 0; i < cloud.points.size(); ++i)
      {
        cells[{static_cast<int>(std::floor(cloud.points[i].x() / 2.0)),
               static_cast<int>(std::floor(cloud.points[i].y() / 2.0))}]
            .push_back(static_cast<int>(i));
      }
      std::vector<bool> inside(cloud.points.size(), false);
      for (const auto& b : boxes)
      {
        const double reach = 0.5 * std::hypot(b.l, b.w) + 0.1;
        for (int cx = static_cast<int>(std::floor((b.center.x() - reach) / 2.0));
             cx <= static_cast<int>(std::floor((b.center.x() + reach) / 2.0)); ++cx)
        {
          for (int cy = static_cast<int>(std::floor((b.center.y() - reach) / 2.0));
               cy <= static_cast<int>(std::floor((b.center.y() + reach) / 2.0)); ++cy)
          {
            const auto it = cells.find({cx, cy});
            if (it == cells.end())
            {
              continue;
            }
            for (int i : it->second)
            {
              dh_vlm::data::PointCloud one;
              one.points.push_back(cloud.points[i]);
              // Grown by 8 cm (range noise), the bottom 5 cm left out (ground returns).
              if (!inside[i] && pointsInBox(one, b, 0.08, 0.05) > 0)
              {
                inside[i] = true;
              }
            }
          }
        }
      }
      const int counted = static_cast<int>(std::count(inside.begin(), inside.end(), true));
      const int reported = seq.vehicle_clutter_returns[t];
      EXPECT_GT(reported, 0);
      EXPECT_GE(counted, 0.85 * reported) << seq.truth[t].vehicle_frame;
      // Ground returns at the foot of a porous box may also fall inside its grown bottom.
      EXPECT_LE(counted, 1.1 * reported + 30) << seq.truth[t].vehicle_frame;
      // No label of this frame or of its pair stands on clutter.
      auto labels = ds.loadVehicleLidarLabels(frame);
      const auto coop = ds.loadCooperativeLabels(*ds.pairOfVehicleFrame(seq.truth[t].vehicle_frame));
      labels.insert(labels.end(), coop.begin(), coop.end());
      for (const auto& l : labels)
      {
        for (const auto& b : boxes)
        {
          const double h = b.center.z() - b.h / 2.0;
          if (h < l.box.center.z() + l.box.h / 2.0)
          {
            EXPECT_EQ(overlapArea(l.box, b), 0.0) << seq.truth[t].vehicle_frame << " label " << l.track_id;
          }
        }
      }
    }
  }
}

// The same seed with and without clutter: the same traffic (every agent's pose), and clutter
// hides agents but adds no label. Point counts are compared with a little slack: a ray ending
// on clutter instead of the sky draws its drop-out and noise, which shifts the per-sweep noise
// stream and so which later returns drop out (2-6 % each).
TEST(SimSynthesizeRuns, ClutterOnlyHides)
{
  SynthesisOptions o;
  o.sequences = 4;
  o.frames = 8;
  o.seed = 31;
  o.keep_truth = true;
  o.out_dir = tempDir("clutter_on");
  const SynthesisStats with = dh_vlm::sim::synthesizeSpd(o);
  const std::string with_dir = o.out_dir;
  o.clutter.enabled = false;
  o.out_dir = tempDir("clutter_off");
  const SynthesisStats without = dh_vlm::sim::synthesizeSpd(o);
  EXPECT_TRUE(without.per_sequence[0].clutter.empty());
  EXPECT_EQ(without.per_sequence[0].clutter_boxes, 0);
  int fewer = 0;
  int more = 0;
  int compared = 0;
  for (std::size_t s = 0; s < with.per_sequence.size(); ++s)
  {
    const auto& tw = with.per_sequence[s].truth;
    const auto& tn = without.per_sequence[s].truth;
    ASSERT_EQ(tw.size(), tn.size());
    for (std::size_t k = 0; k < tw.size(); ++k)
    {
      ASSERT_EQ(tw[k].objects.size(), tn[k].objects.size());
      for (std::size_t i = 0; i < tw[k].objects.size(); ++i)
      {
        const auto& a = tw[k].objects[i];
        const auto& b = tn[k].objects[i];
        EXPECT_EQ(a.agent, b.agent);
        EXPECT_EQ(a.box_world.center, b.box_world.center);
        for (const auto& [x, y] :
             {std::make_pair(a.vehicle_returns, b.vehicle_returns), std::make_pair(a.infra_returns, b.infra_returns)})
        {
          EXPECT_LE(x, 1.15 * y + 4) << "agent " << a.agent;
          fewer += x < 0.5 * y ? 1 : 0;
          more += x > y ? 1 : 0;
          ++compared;
        }
      }
    }
  }
  // Clutter hides a real share of the agents' points; gains stay the drop-out's wobble.
  EXPECT_GT(fewer, compared / 50);
  EXPECT_LT(more, compared / 5);
  SpdDataset a(with_dir);
  SpdDataset b(o.out_dir);
  ASSERT_EQ(a.vehicleFrames().size(), b.vehicleFrames().size());
  int labels = 0;
  int new_labels = 0;
  int hidden = 0;
  for (std::size_t f = 0; f < a.vehicleFrames().size(); ++f)
  {
    std::set<std::string> ids_without;
    for (const auto& l : b.loadVehicleLidarLabels(b.vehicleFrames()[f]))
    {
      ids_without.insert(l.track_id);
    }
    const auto with_labels = a.loadVehicleLidarLabels(a.vehicleFrames()[f]);
    for (const auto& l : with_labels)
    {
      new_labels += ids_without.count(l.track_id) == 0 ? 1 : 0;
    }
    labels += static_cast<int>(with_labels.size());
    hidden += static_cast<int>(ids_without.size()) - static_cast<int>(with_labels.size());
  }
  // A label only clutter's drop-out wobble lifts over min_points is rare; hidden ones are not.
  EXPECT_LE(new_labels, labels / 100 + 1);
  EXPECT_GT(hidden, 0);
  fs::remove_all(with_dir);
  fs::remove_all(o.out_dir);
}

TEST(SimSynthesizeRuns, ByteIdenticalForEqualArguments)
{
  SynthesisOptions o;
  o.sequences = 2;
  o.frames = 6;
  o.seed = 99;
  o.out_dir = tempDir("det_a");
  dh_vlm::sim::synthesizeSpd(o);
  const std::uint64_t a = hashTree(o.out_dir);
  fs::remove_all(o.out_dir);
  o.out_dir = tempDir("det_b");
  o.threads = false;
  dh_vlm::sim::synthesizeSpd(o);
  const std::uint64_t b = hashTree(o.out_dir);
  fs::remove_all(o.out_dir);
  EXPECT_EQ(a, b);
  o.seed = 100;
  o.out_dir = tempDir("det_c");
  dh_vlm::sim::synthesizeSpd(o);
  EXPECT_NE(hashTree(o.out_dir), a);
  fs::remove_all(o.out_dir);
}

TEST(SimSynthesizeRuns, ImagesAndCameraCalibration)
{
  SynthesisOptions o;
  o.sequences = 1;
  o.frames = 3;
  o.seed = 5;
  o.scenario = "dense";
  o.images = true;
  o.image_width = 480;
  o.image_height = 270;
  o.out_dir = tempDir("img");
  dh_vlm::sim::synthesizeSpd(o);
  SpdDataset ds(o.out_dir);
  int boxes = 0;
  for (const auto& f : ds.vehicleFrames())
  {
    const cv::Mat img = ds.loadVehicleImage(f);
    ASSERT_EQ(img.cols, 480);
    ASSERT_EQ(img.rows, 270);
    const auto calib = ds.loadVehicleCalib(f);
    ASSERT_TRUE(calib.camera_intrinsic.has_value());
    ASSERT_TRUE(calib.lidar_to_camera.has_value());
    for (const auto& l : ds.loadVehicleCameraLabels(f))
    {
      ++boxes;
      // The 2D box is the projection of the 3D box centre's neighbourhood: the centre projects inside it.
      const Eigen::Vector3d c = *calib.lidar_to_camera * l.box.center;
      ASSERT_GT(c.z(), 0.0);
      const Eigen::Vector3d uv = calib.camera_intrinsic->K * c;
      // A box cut by the image border (cones and parked cars at the kerb, since issue 16) has
      // its centre outside the image, where the clamped 2D box cannot contain it.
      const double u = uv.x() / uv.z();
      if (u >= 0.0 && u <= img.cols)
      {
        EXPECT_GE(u, l.box_2d.xmin - 1.0);
        EXPECT_LE(u, l.box_2d.xmax + 1.0);
      }
      EXPECT_GE(l.box_2d.xmin, 0.0);
      EXPECT_LE(l.box_2d.xmax, 479.0);
    }
  }
  EXPECT_GT(boxes, 0);
  for (const auto& f : ds.infrastructureFrames())
  {
    EXPECT_EQ(ds.loadInfrastructureImage(f).cols, 480);
  }
  fs::remove_all(o.out_dir);
}

TEST(SimSynthesizeRuns, BadOptionsNameTheField)
{
  SynthesisOptions o;
  o.out_dir = tempDir("bad");
  o.scenario = "rainy";
  try
  {
    dh_vlm::sim::synthesizeSpd(o);
    FAIL() << "expected an error";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_EQ(e.field(), "scenario family");
  }
  o.scenario = "mix";
  o.frames = 0;
  try
  {
    dh_vlm::sim::synthesizeSpd(o);
    FAIL() << "expected an error";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_EQ(e.field(), "frames");
  }
  fs::remove_all(o.out_dir);
}
