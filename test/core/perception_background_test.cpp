// Background model of a fixed LiDAR (background_model.h): a synthetic roadside scene cast by a
// small ray caster (a static wall and road, a moving car, a car stopping at a red light), the
// update rule against hand-computed weights, the file's round trip and refusals, the
// SidePerception hook, and the model learned on the real DAIR-V2X-C roadside sweeps of the
// development subset (numbers printed; skipped naming the path when the data is absent).
#include "dh_vlm/common/error.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/lidar_detector.h"
#include "dh_vlm/perception/roadside_sweeps.h"
#include "dh_vlm/perception/side_perception.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <string>
#include <vector>

namespace
{
using dh_vlm::Error;
using dh_vlm::data::PointCloud;
using dh_vlm::perception::BackgroundExpectation;
using dh_vlm::perception::BackgroundIdentity;
using dh_vlm::perception::BackgroundModel;
using dh_vlm::perception::BackgroundModelConfig;
namespace fs = std::filesystem;

constexpr double kPi = 3.14159265358979323846;

// Axis-aligned box obstacle (m, sensor frame).
struct Block
{
  Eigen::Vector3d lo, hi;
};

// A level LiDAR 1.7 m above a flat road, facing +x, rays on a fixed azimuth x elevation grid at
// the centres of the model's default 0.2 deg cells; a wall at x = wall_x. Returns the nearest
// hit of every ray (road, wall or block), with a deterministic +-2 cm range noise.
PointCloud castSweep(const std::vector<Block>& blocks, int sweep, double wall_x = 30.0)
{
  PointCloud cloud;
  std::uint32_t state = 12345u + 7919u * static_cast<std::uint32_t>(sweep);
  for (double az = -30.0 + 0.1; az < 30.0; az += 0.2)
  {
    for (double el = -20.0 + 0.1; el < 8.0; el += 0.4)
    {
      const Eigen::Vector3d d(std::cos(el * kPi / 180) * std::cos(az * kPi / 180),
                              std::cos(el * kPi / 180) * std::sin(az * kPi / 180), std::sin(el * kPi / 180));
      double t = std::numeric_limits<double>::infinity();
      if (d.z() < 0)
      {
        t = std::min(t, -1.7 / d.z());
      }
      if (d.x() > 0)
      {
        const double tw = wall_x / d.x();
        const Eigen::Vector3d p = tw * d;
        if (std::abs(p.y()) < 20.0 && p.z() < 4.0)
        {
          t = std::min(t, tw);
        }
      }
      for (const Block& b : blocks)
      {
        double t0 = 0.0, t1 = std::numeric_limits<double>::infinity();
        bool hit = true;
        for (int k = 0; k < 3 && hit; ++k)
        {
          if (std::abs(d[k]) < 1e-12)
          {
            hit = b.lo[k] <= 0.0 && 0.0 <= b.hi[k];
            continue;
          }
          double a = b.lo[k] / d[k], c = b.hi[k] / d[k];
          if (a > c)
          {
            std::swap(a, c);
          }
          t0 = std::max(t0, a);
          t1 = std::min(t1, c);
          hit = t0 <= t1;
        }
        if (hit && t0 > 0.0)
        {
          t = std::min(t, t0);
        }
      }
      if (!std::isfinite(t) || t > 120.0)
      {
        continue;
      }
      state = state * 1664525u + 1013904223u;
      const double noise = ((state >> 8) / double(1u << 24) - 0.5) * 0.04;
      cloud.points.push_back(((t + noise) * d).cast<float>());
      cloud.intensity.push_back(1.0f);
    }
  }
  return cloud;
}

Block car(double x, double y)
{
  return Block{Eigen::Vector3d(x - 2.25, y - 0.9, -1.7), Eigen::Vector3d(x + 2.25, y + 0.9, -0.2)};
}

bool inBlock(const Eigen::Vector3f& p, const Block& b, double margin = 0.05)
{
  for (int k = 0; k < 3; ++k)
  {
    if (p[k] < b.lo[k] - margin || p[k] > b.hi[k] + margin)
    {
      return false;
    }
  }
  return true;
}

// Fractions of a sweep's points that the model calls background: on the block more than 0.5 m
// above the road (lower down, a car's returns lie at the range of the road in the cell row
// below, which the lookup's neighbourhood matches: the ground filter takes them anyway), on the
// wall (x > wall_x - 0.2, above the road).
struct Fractions
{
  double block = 0.0, wall = 0.0;
  int block_points = 0, wall_points = 0;
};
Fractions fractions(const BackgroundModel& m, const PointCloud& c, const Block& b)
{
  Fractions f;
  int bb = 0, wb = 0;
  for (const Eigen::Vector3f& p : c.points)
  {
    if (inBlock(p, b) && p.z() > -1.2f)
    {
      ++f.block_points;
      bb += m.isBackground(p);
    }
    else if (p.x() > 29.8 && p.z() > -1.5)
    {
      ++f.wall_points;
      wb += m.isBackground(p);
    }
  }
  f.block = f.block_points ? double(bb) / f.block_points : 0.0;
  f.wall = f.wall_points ? double(wb) / f.wall_points : 0.0;
  return f;
}

TEST(BackgroundModel, StaticWallBecomesBackgroundMovingCarDoesNot)
{
  BackgroundModel model;  // defaults
  const int n = 30;
  for (int k = 0; k < n; ++k)
  {
    // 5 m/s across the sensor's view at 10 Hz, 15 m out.
    const Block moving = car(15.0, -12.0 + 0.5 * k);
    const PointCloud sweep = castSweep({moving}, k);
    if (k == model.config().min_sweeps - 2)
    {
      // Before min_sweeps nothing is background.
      EXPECT_EQ(fractions(model, sweep, moving).wall, 0.0);
    }
    if (k == n - 1)
    {
      const Fractions f = fractions(model, sweep, moving);
      ASSERT_GT(f.block_points, 50);
      ASSERT_GT(f.wall_points, 1000);
      EXPECT_GE(f.wall, 0.99) << "wall points background";
      EXPECT_LE(f.block, 0.01) << "moving car points background";
      const PointCloud fg = model.filter(sweep);
      int car_kept = 0;
      for (const Eigen::Vector3f& p : fg.points)
      {
        car_kept += inBlock(p, moving) && p.z() > -1.2f;
      }
      EXPECT_EQ(car_kept, f.block_points - static_cast<int>(std::lround(f.block * f.block_points)));
      // Only the car (and a few wall points at its shadow's edge) remain.
      const long all_car = std::count_if(sweep.points.begin(), sweep.points.end(),
                                         [&](const Eigen::Vector3f& p) { return inBlock(p, moving); });
      EXPECT_LT(static_cast<long>(fg.points.size()), all_car + 50);
      EXPECT_EQ(fg.points.size(), fg.intensity.size());
    }
    model.update(sweep);
  }
}

TEST(BackgroundModel, RedLightStopStaysForegroundAndKeepsTheWallBehind)
{
  // 400 sweeps (40 s) of the empty street, then a car stands still for 150 sweeps (15 s) in
  // front of the wall: its mode's weight is the fraction 150 / 550 (running average), below
  // 0.6; the wall behind it is hidden, not empty, so it keeps its weight.
  BackgroundModel model;
  const Block stopped = car(20.0, 0.0);
  for (int k = 0; k < 400; ++k)
  {
    model.update(castSweep({}, k));
  }
  PointCloud sweep;
  for (int k = 400; k < 550; ++k)
  {
    sweep = castSweep({stopped}, k);
    model.update(sweep);
  }
  const Fractions f = fractions(model, sweep, stopped);
  ASSERT_GT(f.block_points, 100);
  EXPECT_LE(f.block, 0.01);
  float r = 0.0f;
  const Eigen::Vector3f on_car(17.75f, 0.05f, -0.6f);
  const int cell = model.cellOf(on_car, &r);
  ASSERT_GE(cell, 0);
  float car_weight = 0.0f;
  for (int m = 0; m < model.config().grid.modes_per_cell; ++m)
  {
    if (std::abs(model.modeRange(cell, m) - r) < 0.3f)
    {
      car_weight = model.modeWeight(cell, m);
    }
  }
  EXPECT_NEAR(car_weight, 150.0 / 550.0, 0.01);
  // The wall behind the car (same ray, at the wall's range) is still background.
  const Eigen::Vector3f behind = on_car * (30.0f / on_car.x());
  EXPECT_TRUE(model.isBackground(behind));
  // A car that stands still from the first sweep on is background: occupancy alone cannot tell
  // it from the street (the documented limit of learning from the start).
  BackgroundModel fresh;
  for (int k = 0; k < 30; ++k)
  {
    sweep = castSweep({stopped}, k);
    fresh.update(sweep);
  }
  EXPECT_GE(fractions(fresh, sweep, stopped).block, 0.99);
}

BackgroundModelConfig handConfig(double learning_rate)
{
  BackgroundModelConfig c;
  c.learning_rate = learning_rate;
  c.min_sweeps = 1;
  c.neighbour_cells = 0;
  return c;
}

TEST(BackgroundModel, WeightsFollowTheRateByHand)
{
  const Eigen::Vector3f p(10.0f, 0.05f, 0.05f);
  const std::vector<Eigen::Vector3f> hit{p}, none;
  BackgroundModel m(handConfig(0.25));
  float r = 0.0f;
  const int cell = m.cellOf(p, &r);
  ASSERT_GE(cell, 0);
  // a = max(1/n, 0.25): 1, 1/2, 1/3, 1/4 while hit -> weight 1.
  for (int k = 0; k < 4; ++k)
  {
    m.update(hit);
  }
  EXPECT_FLOAT_EQ(m.modeWeight(cell, 0), 1.0f);
  EXPECT_FLOAT_EQ(m.modeRange(cell, 0), r);
  // Then a = 0.25 (1/5 < 0.25): w = 0.75, 0.5625, 0.421875 while the cell returns nothing.
  const double expected[] = {0.75, 0.5625, 0.421875};
  for (int k = 0; k < 3; ++k)
  {
    m.update(none);
    EXPECT_FLOAT_EQ(m.modeWeight(cell, 0), static_cast<float>(expected[k])) << "miss " << k + 1;
    EXPECT_EQ(m.isBackground(p), expected[k] >= 0.6) << "miss " << k + 1;
  }
  EXPECT_EQ(m.sweeps(), 7);

  // Count-based phase: hits at sweeps 1, 2, misses at 3, 4 -> the running fraction 2 / 4.
  BackgroundModel c(handConfig(0.01));
  c.update(hit);
  c.update(hit);
  c.update(none);
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 0), 2.0f / 3.0f);
  c.update(none);
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 0), 0.5f);
  // A nearer return in the cell hides the mode: unchanged (and a new mode at 5 m appears with
  // weight a = 1/5); a farther return means the cell was seen through: the mode decays.
  c.update(std::vector<Eigen::Vector3f>{p * 0.5f});
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 0), 0.5f);
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 1), 0.2f);
  EXPECT_NEAR(c.modeRange(cell, 1), 0.5f * r, 1e-6);
  c.update(std::vector<Eigen::Vector3f>{p * 1.5f});
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 0), 0.5f * (1.0f - 1.0f / 6.0f));
  // A return within the range tolerance (0.3 m) is the same mode: its weight rises.
  c.update(std::vector<Eigen::Vector3f>{p * (10.2f / 10.0f)});
  EXPECT_FLOAT_EQ(c.modeWeight(cell, 0), 0.5f * (1.0f - 1.0f / 6.0f) * (1.0f - 1.0f / 7.0f) + 1.0f / 7.0f);
}

TEST(BackgroundModel, RejectsUnusableConfig)
{
  BackgroundModelConfig c;
  c.grid.azimuth_resolution_deg = 0.0;
  EXPECT_THROW(BackgroundModel{c}, Error);
  c = BackgroundModelConfig();
  c.background_fraction = 1.5;
  EXPECT_THROW(BackgroundModel{c}, Error);
  c = BackgroundModelConfig();
  c.grid.modes_per_cell = 0;
  EXPECT_THROW(BackgroundModel{c}, Error);
  BackgroundModel m;
  c = BackgroundModelConfig();
  c.grid.elevation_max_deg = 20.0;
  EXPECT_THROW(m.setConfig(c), Error);  // the grid of a model is fixed
  c = BackgroundModelConfig();
  c.background_fraction = 0.8;
  m.setConfig(c);
  EXPECT_DOUBLE_EQ(m.config().background_fraction, 0.8);
}

Eigen::Isometry3d roadsidePose()
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(0.546, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(3390.14, 2087.31, 20.67);
  return t;
}

BackgroundModel learnedModel()
{
  BackgroundModel m(BackgroundModelConfig(), BackgroundIdentity{"yizhuang08", "154", roadsidePose()});
  for (int k = 0; k < 12; ++k)
  {
    m.update(castSweep({car(15.0, -6.0 + 0.5 * k)}, k));
  }
  return m;
}

std::string tempFile(const std::string& name)
{
  const fs::path dir = fs::temp_directory_path() / ("dh_vlm_bg_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return (dir / name).string();
}

std::string readBytes(const std::string& path)
{
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

void writeBytes(const std::string& path, const std::string& bytes)
{
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// The what() of the Error that f throws ("" when it does not throw).
template <typename F>
std::string errorOf(F f)
{
  try
  {
    f();
  }
  catch (const Error& e)
  {
    return e.what();
  }
  return "";
}

TEST(BackgroundModel, SaveLoadRoundTripIsExact)
{
  BackgroundModel m = learnedModel();
  const std::string path = tempFile("yizhuang08.bg");
  m.save(path);
  const BackgroundModel l = BackgroundModel::load(path);
  EXPECT_EQ(l.sweeps(), m.sweeps());
  EXPECT_EQ(l.identity().intersection, "yizhuang08");
  EXPECT_EQ(l.identity().lidar_id, "154");
  EXPECT_TRUE(l.identity().sensor_to_world.matrix() == m.identity().sensor_to_world.matrix());
  ASSERT_EQ(l.rows(), m.rows());
  ASSERT_EQ(l.columns(), m.columns());
  EXPECT_GT(m.activeModes(), 1000u);
  EXPECT_EQ(l.activeModes(), m.activeModes());
  const int modes = m.config().grid.modes_per_cell;
  int differing = 0;
  for (int c = 0; c < m.rows() * m.columns(); ++c)
  {
    for (int k = 0; k < modes; ++k)
    {
      const float a[2] = {m.modeWeight(c, k), m.modeRange(c, k)};
      const float b[2] = {l.modeWeight(c, k), l.modeRange(c, k)};
      differing += m.modeWeight(c, k) > 0.0f && std::memcmp(a, b, sizeof(a)) != 0;
      differing += m.modeWeight(c, k) == 0.0f && l.modeWeight(c, k) != 0.0f;
    }
  }
  EXPECT_EQ(differing, 0);
  // Saving the loaded model gives the same bytes; both go on learning alike.
  const std::string again = tempFile("again.bg");
  l.save(again);
  EXPECT_EQ(readBytes(again), readBytes(path));
  BackgroundModel l2 = l;
  const PointCloud next = castSweep({car(15.0, 2.0)}, 99);
  m.update(next);
  l2.update(next);
  m.save(path);
  l2.save(again);
  EXPECT_EQ(readBytes(again), readBytes(path));
}

TEST(BackgroundModel, LoadRefusesAnotherIntersectionPoseOrLidar)
{
  const std::string path = tempFile("refuse.bg");
  learnedModel().save(path);
  BackgroundExpectation e;
  e.intersection = "yizhuang10";
  const std::string msg = errorOf([&] { BackgroundModel::load(path, e); });
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find("intersection: built for yizhuang08, asked for yizhuang10"), std::string::npos) << msg;

  e = BackgroundExpectation();
  e.intersection = "yizhuang08";
  e.lidar_id = "155";
  EXPECT_NE(errorOf([&] { BackgroundModel::load(path, e); }).find("lidar_id"), std::string::npos);

  e = BackgroundExpectation();
  e.check_pose = true;
  e.sensor_to_world = roadsidePose();
  e.sensor_to_world.translation().x() += 0.5;  // within 1 m
  EXPECT_EQ(errorOf([&] { BackgroundModel::load(path, e); }), "");
  e.sensor_to_world.translation().x() += 1.0;  // 1.5 m
  const std::string moved = errorOf([&] { BackgroundModel::load(path, e); });
  EXPECT_NE(moved.find(path + ": sensor_to_world"), std::string::npos) << moved;
  e.sensor_to_world = roadsidePose();
  e.sensor_to_world.linear() =
      e.sensor_to_world.linear() * Eigen::AngleAxisd(2.0 * kPi / 180, Eigen::Vector3d::UnitZ());
  EXPECT_NE(errorOf([&] { BackgroundModel::load(path, e); }).find("sensor_to_world"), std::string::npos);
  const dh_vlm::perception::PoseDifference d = dh_vlm::perception::poseDifference(roadsidePose(), e.sensor_to_world);
  EXPECT_NEAR(d.rotation_deg, 2.0, 1e-6);
  EXPECT_NEAR(d.translation, 0.0, 1e-9);
}

TEST(BackgroundModel, LoadRefusesDamagedFiles)
{
  const std::string path = tempFile("good.bg");
  learnedModel().save(path);
  const std::string good = readBytes(path);
  const std::string bad = tempFile("bad.bg");
  // Truncated anywhere: in the magic, the header, the records, the checksum.
  for (const std::size_t n : {std::size_t(0), std::size_t(5), std::size_t(12), std::size_t(40), good.size() / 2,
                              good.size() - 9, good.size() - 1})
  {
    writeBytes(bad, good.substr(0, n));
    const std::string msg = errorOf([&] { BackgroundModel::load(bad); });
    EXPECT_NE(msg.find(bad), std::string::npos) << "truncated to " << n << ": '" << msg << "'";
  }
  std::string b = good;
  b[0] = 'X';
  writeBytes(bad, b);
  EXPECT_NE(errorOf([&] { BackgroundModel::load(bad); }).find("magic"), std::string::npos);
  b = good;
  b[8] = 2;  // version 2
  writeBytes(bad, b);
  EXPECT_NE(errorOf([&] { BackgroundModel::load(bad); }).find("version"), std::string::npos);
  b = good;
  b[b.size() - 20] ^= 0x40;  // a record's bit
  writeBytes(bad, b);
  EXPECT_NE(errorOf([&] { BackgroundModel::load(bad); }).find("checksum"), std::string::npos);
  b = good;
  b[16] = '#';  // the JSON header's opening brace
  writeBytes(bad, b);
  EXPECT_NE(errorOf([&] { BackgroundModel::load(bad); }).find(bad + ": header"), std::string::npos);
  writeBytes(bad, good + "x");
  EXPECT_NE(errorOf([&] { BackgroundModel::load(bad); }).find(bad), std::string::npos);
  EXPECT_NE(errorOf([&] { BackgroundModel::load(tempFile("missing.bg")); }).find("missing.bg"), std::string::npos);
}

TEST(BackgroundModel, SidePerceptionDropsStaticClutterKeepsMovingCar)
{
  // A parked-car-sized block stands still from the start (street furniture to the model); a
  // car drives past. Without the model both are detected; with it only the moving car.
  using namespace dh_vlm::perception;
  const Block furniture = car(12.0, 5.0);
  const auto detectsAt = [](const SideOutput& o, double x, double y)
  {
    for (const Detection& d : o.detections)
    {
      // A car seen end-on is one face: its box may be turned (and its centre off) by a metre.
      if (std::hypot(d.box.center.x() - x, d.box.center.y() - y) < 3.0)
      {
        return true;
      }
    }
    return false;
  };
  SidePerception plain(SidePerceptionConfig::defaults(Side::kInfrastructure));
  SidePerception with_bg(SidePerceptionConfig::defaults(Side::kInfrastructure));
  with_bg.setBackground(std::make_shared<BackgroundModel>());
  for (int k = 0; k < 25; ++k)
  {
    const double y = -8.0 + 0.5 * k;
    const PointCloud sweep = castSweep({furniture, car(20.0, y)}, k);
    const SideOutput a = plain.process(sweep, 0.1 * k, Eigen::Isometry3d::Identity(), nullptr);
    const SideOutput b = with_bg.process(sweep, 0.1 * k, Eigen::Isometry3d::Identity(), nullptr);
    EXPECT_TRUE(detectsAt(a, 12.0, 5.0)) << k;
    EXPECT_TRUE(detectsAt(a, 20.0, y)) << k;
    if (k >= 15)
    {
      EXPECT_FALSE(detectsAt(b, 12.0, 5.0)) << k;
      EXPECT_TRUE(detectsAt(b, 20.0, y)) << k;
      EXPECT_GT(b.detector.background_points, 0);
    }
  }
  EXPECT_EQ(with_bg.background()->sweeps(), 25);
  // With updates off the model is used as it is.
  SidePerceptionConfig frozen = SidePerceptionConfig::defaults(Side::kInfrastructure);
  frozen.background_update = false;
  SidePerception f(frozen);
  f.setBackground(std::make_shared<BackgroundModel>(*with_bg.background()));
  f.process(castSweep({}, 0), 0.0, Eigen::Isometry3d::Identity(), nullptr);
  EXPECT_EQ(f.background()->sweeps(), 25);
}

// ---- The real roadside sweeps of the development subset ----

double msSince(std::chrono::steady_clock::time_point t)
{
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}

std::string devSubset()
{
  return (fs::path(DH_VLM_TEST_DATA_DIR).parent_path().parent_path().parent_path() / "shared" / "data" /
          "dair-v2x-c-example")
      .lexically_normal()
      .string();
}

bool inLabel(const Eigen::Vector3f& p, const dh_vlm::data::Box3d& b, double margin, double bottom_cut)
{
  const Eigen::Vector3d d = p.cast<double>() - b.center;
  const double c = std::cos(b.yaw), s = std::sin(b.yaw);
  const double x = c * d.x() + s * d.y(), y = -s * d.x() + c * d.y();
  return std::abs(x) <= b.l / 2 + margin && std::abs(y) <= b.w / 2 + margin && d.z() <= b.h / 2 + margin &&
         d.z() >= -b.h / 2 + bottom_cut;
}

struct Tally
{
  long before = 0, after = 0;
  long moving = 0, moving_kept = 0;
  long stationary = 0, stationary_kept = 0;
  long other = 0, other_removed = 0;
  long raised = 0, raised_removed = 0;
  // Object points and kept points per "Class moving|still".
  std::map<std::string, std::pair<long, long>> by_class;
  void print(const char* name, int sweeps) const
  {
    std::printf(
        "%s over %d sweeps: points per sweep %.0f -> %.0f; moving-object points kept %.3f (%ld), "
        "stationary-object points kept %.3f (%ld), non-object points removed %.3f (%ld), of them 0.5 m above the "
        "road %.3f (%ld)\n",
        name, sweeps, double(before) / sweeps, double(after) / sweeps, double(moving_kept) / std::max(1L, moving),
        moving, double(stationary_kept) / std::max(1L, stationary), stationary,
        double(other_removed) / std::max(1L, other), other, double(raised_removed) / std::max(1L, raised), raised);
    std::printf("  object points kept by class:");
    for (const auto& [name, c] : by_class)
    {
      std::printf(" %s %.3f (%ld);", name.c_str(), double(c.second) / c.first, c.first);
    }
    std::printf("\n");
  }
};

TEST(BackgroundModelRealData, DairV2xCRoadsideSweeps)
{
  using namespace dh_vlm::perception;
  const std::string root = devSubset();
  if (!fs::exists(fs::path(root) / "infrastructure-side" / "data_info.json"))
  {
    GTEST_SKIP() << "DAIR-V2X-C development subset not found at " << root;
  }
  const std::vector<RoadsideSweep> sweeps = readRoadsideSweeps(root, "dair-v2x-c");
  ASSERT_EQ(sweeps.size(), 36u);
  std::vector<PointCloud> clouds;
  std::vector<std::vector<dh_vlm::data::Label>> labels;
  for (const RoadsideSweep& s : sweeps)
  {
    EXPECT_EQ(s.intersection, "yizhuang08");
    clouds.push_back(loadRoadsideCloud(s));
    labels.push_back(loadRoadsideLabels(s));
  }
  // A label is moving when the nearest label of its class half a second away (5 sweeps later,
  // or earlier at the end) lies more than 1 m from it: >= 2 m/s. No track ids in DAIR-V2X-C.
  const int n = static_cast<int>(sweeps.size());
  std::vector<std::vector<bool>> moving(n);
  int labels_moving = 0, labels_still = 0;
  for (int k = 0; k < n; ++k)
  {
    const int o = k + 5 < n ? k + 5 : k - 5;
    for (const auto& l : labels[k])
    {
      double nearest = 1e9;
      for (const auto& m : labels[o])
      {
        if (m.type == l.type)
        {
          nearest = std::min(nearest, (m.box.center - l.box.center).head<2>().norm());
        }
      }
      moving[k].push_back(nearest > 1.0);
      (nearest > 1.0 ? labels_moving : labels_still) += 1;
    }
  }
  std::printf("labels: %d moving, %d standing still (over the %d sweeps)\n", labels_moving, labels_still, n);
  // Points in a label's box (its lowest 0.2 m left out: road returns) are object points; points
  // farther than 0.5 m from every box are non-object points.
  const auto tally = [&](const BackgroundModel& model, int k, Tally& t)
  {
    t.before += static_cast<long>(clouds[k].points.size());
    for (const Eigen::Vector3f& p : clouds[k].points)
    {
      const bool bg = model.isBackground(p);
      t.after += !bg;
      int in = -1;
      bool near = false;
      for (std::size_t i = 0; i < labels[k].size(); ++i)
      {
        if (in < 0 && inLabel(p, labels[k][i].box, 0.0, 0.2))
        {
          in = static_cast<int>(i);
        }
        near = near || inLabel(p, labels[k][i].box, 0.5, -0.5);
      }
      if (in >= 0)
      {
        (moving[k][in] ? t.moving : t.stationary) += 1;
        (moving[k][in] ? t.moving_kept : t.stationary_kept) += !bg;
        auto& c =
            t.by_class[dh_vlm::data::objectClassName(labels[k][in].type) + (moving[k][in] ? " moving" : " still")];
        c.first += 1;
        c.second += !bg;
      }
      else if (!near)
      {
        ++t.other;
        t.other_removed += bg;
        if (p.z() > -1.2f)
        {
          ++t.raised;
          t.raised_removed += bg;
        }
      }
    }
  };

  // Learned over all 36 sweeps, then applied to each (a model built from the record, as
  // build_background does).
  BackgroundModel batch;
  const auto t0 = std::chrono::steady_clock::now();
  for (const PointCloud& c : clouds)
  {
    batch.update(c);
  }
  const double update_ms = msSince(t0) / n;
  Tally b;
  for (int k = 0; k < n; ++k)
  {
    tally(batch, k, b);
  }
  std::printf("modes: %zu active, %zu background (of %d cells x %d); update %.2f ms per sweep\n", batch.activeModes(),
              batch.backgroundModes(), batch.rows() * batch.columns(), batch.config().grid.modes_per_cell, update_ms);
  b.print("learned on all sweeps", n);

  // Online, as the roadside front end runs: each sweep filtered with what the sweeps before
  // it taught, then learned; scored from min_sweeps on.
  BackgroundModel online;
  Tally o;
  int scored = 0;
  for (int k = 0; k < n; ++k)
  {
    if (online.sweeps() >= online.config().min_sweeps)
    {
      tally(online, k, o);
      ++scored;
    }
    online.update(clouds[k]);
  }
  o.print("online (from sweep 11)", scored);

  // Detections per sweep of the roadside detector without and with the learned model, with the
  // size-rule classes (the learned cluster classifier scores clutter itself: its counts are
  // evaluate_perception's).
  DetectorConfig size_rules = SidePerceptionConfig::defaults(Side::kInfrastructure).detector;
  size_rules.classifier = ClusterClassifierKind::kSizeRules;
  const LidarDetector detector(size_rules);
  long without = 0, with = 0;
  double without_ms = 0.0, with_ms = 0.0, lookup_ms = 0.0;
  for (int k = 0; k < n; ++k)
  {
    DetectorStats st;
    without += static_cast<long>(detector.detect(clouds[k], &st).size());
    without_ms += st.total_ms;
    with += static_cast<long>(detector.detect(clouds[k], &st, &batch).size());
    with_ms += st.total_ms;
    lookup_ms += st.background_ms;
  }
  std::printf(
      "roadside detections per sweep: %.1f without the background, %.1f with it (learned on all sweeps); detector "
      "%.1f ms -> %.1f ms per sweep (of it %.2f ms background lookup)\n",
      double(without) / n, double(with) / n, without_ms / n, with_ms / n, lookup_ms / n);

  // Thresholds a little under the values measured with the defaults (learned on all sweeps /
  // online): moving-object points kept 0.977 / 0.981, non-object points removed 0.848 / 0.825,
  // of them above the road 0.965 / 0.959, detections 140.7 -> 30.9 per sweep. Objects that
  // stand still through the record (parked cars, cones, vehicles waiting at the light) are
  // background: 1.7 % / 2.1 % of their points are kept (printed, not asserted).
  ASSERT_GT(b.moving, 1000);
  EXPECT_GE(double(b.moving_kept) / b.moving, 0.95);
  EXPECT_GE(double(b.other_removed) / b.other, 0.80);
  EXPECT_GE(double(b.raised_removed) / b.raised, 0.93);
  EXPECT_GE(double(o.moving_kept) / o.moving, 0.95);
  EXPECT_GE(double(o.other_removed) / o.other, 0.78);
  EXPECT_GE(double(o.raised_removed) / o.raised, 0.93);
  EXPECT_LT(with * 3, without);
}

}  // namespace
