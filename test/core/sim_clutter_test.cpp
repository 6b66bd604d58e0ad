// Street clutter of the generator: the shipped YAML is the built-in default, bad configs name
// their key, every kind appears, nothing stands on a lane (HD-map lane areas) or where an agent
// drives or walks while the traffic runs, the junction square stays free, placement is
// deterministic and leaves the traffic's random stream alone, and foliage returns come from
// inside the crown (the LiDAR's scatter).
#include "dh_vlm/common/error.h"
#include "dh_vlm/sim/clutter.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/scenario.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

using namespace dh_vlm::sim;
namespace fs = std::filesystem;

namespace
{
const std::string kShipped = std::string(DH_VLM_TEST_DATA_DIR) + "/../../config/synthesis/clutter.yaml";

// Every field, in one list, so that a new field missing from the comparison shows up here.
std::vector<double> fields(const ClutterConfig& c)
{
  return {c.enabled ? 1.0 : 0.0, c.length,
          c.corner_clearance,    c.lane_margin,
          c.tree_spacing,        c.tree_height_min,
          c.tree_height_max,     c.crown_width_min,
          c.crown_width_max,     static_cast<double>(c.crown_clumps),
          c.bush_spacing,        c.bush_size_max,
          c.shrub_bed_spacing,   c.hedge_chance,
          c.fence_chance,        c.guard_rail_chance,
          c.post_spacing,        c.light_spacing,
          c.sign_spacing,        c.traffic_light_chance,
          c.furniture_spacing,   c.bollard_spacing,
          c.bike_row_spacing,    static_cast<double>(c.bike_row_max),
          c.facades ? 1.0 : 0.0};
}

std::string writeYaml(const std::string& text)
{
  static int counter = 0;
  const fs::path p = fs::temp_directory_path() /
                     ("dh_vlm_clutter_" + std::to_string(::getpid()) + "_" + std::to_string(counter++) + ".yaml");
  std::ofstream(p) << text;
  return p.string();
}

std::string fieldOfError(const std::string& path)
{
  try
  {
    loadClutterConfig(path);
  }
  catch (const dh_vlm::Error& e)
  {
    return e.field();
  }
  return "<no error>";
}

// Distance between an oriented rectangle and a segment (0 when they touch or cross).
double rectSegmentDistance(const Rect2& r, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  if (pointRectDistance(a, r) == 0.0 || pointRectDistance(b, r) == 0.0)
  {
    return 0.0;
  }
  const auto c = rectCorners(r);
  double best = 1e18;
  for (int i = 0; i < 4; ++i)
  {
    best = std::min(best, segmentDistance(c[i], c[(i + 1) % 4], a, b));
  }
  return best;
}

Rect2 footprint(const Occluder& o)
{
  return Rect2{o.box.center.head<2>(), o.box.yaw, o.box.l, o.box.w};
}

bool isClutter(const Occluder& o)
{
  return o.kind != OccluderKind::kStructure;
}

// Poles' parts high above the road (traffic-light and street-light arms, signal heads, lamps)
// may span lanes.
bool elevated(const Occluder& o)
{
  return o.box.center.z() - o.box.h / 2.0 >= 4.4;
}
}  // namespace

TEST(SimClutter, ShippedConfigIsTheBuiltInDefault)
{
  ASSERT_TRUE(fs::exists(kShipped)) << kShipped;
  EXPECT_EQ(fields(loadClutterConfig(kShipped)), fields(ClutterConfig()));
  // Missing keys keep their defaults; a key read changes only its field.
  const ClutterConfig c = loadClutterConfig(writeYaml("tree_spacing: 4.5\nfacades: false\n"));
  ClutterConfig want;
  want.tree_spacing = 4.5;
  want.facades = false;
  EXPECT_EQ(fields(c), fields(want));
}

TEST(SimClutter, BadConfigNamesTheKey)
{
  EXPECT_EQ(fieldOfError(writeYaml("tree_spacin: 3\n")), "tree_spacin");
  EXPECT_EQ(fieldOfError(writeYaml("bush_spacing: lots\n")), "bush_spacing");
  EXPECT_EQ(fieldOfError(writeYaml("hedge_chance: 1.5\n")), "hedge_chance");
  EXPECT_EQ(fieldOfError(writeYaml("light_spacing: 0.3\n")), "light_spacing");
  EXPECT_EQ(fieldOfError(writeYaml("tree_height_min: 9\ntree_height_max: 7\n")), "tree_height_min");
  EXPECT_EQ(fieldOfError(writeYaml("length: .nan\n")), "length");
  EXPECT_EQ(fieldOfError(writeYaml("- 1\n- 2\n")), "");
  EXPECT_EQ(fieldOfError("/nonexistent/clutter.yaml"), "");
  EXPECT_THROW(loadClutterConfig(writeYaml("bike_row_max: 2\n")), dh_vlm::Error);
}

// Every family, three seeds: the clutter stays off the lanes, out of the junction square (but
// for the traffic-light poles), and no agent's body ever meets it while the traffic runs.
TEST(SimClutter, NeverOnALaneNorWhereAgentsGo)
{
  std::vector<int> kinds(static_cast<int>(OccluderKind::kCount), 0);
  for (const ScenarioFamily family : {ScenarioFamily::kOccludedPedestrian, ScenarioFamily::kUnprotectedLeft,
                                      ScenarioFamily::kStalledVehicle, ScenarioFamily::kDense})
  {
    for (std::uint64_t seed : {1u, 2u, 3u})
    {
      Rng rng(seed);
      auto sc = buildScenario(family, rng);
      const std::size_t structures = sc->world->occluders().size();
      const ClutterSummary summary = addClutter(*sc, ClutterConfig(), seed * 31);
      const auto& occ = sc->world->occluders();
      ASSERT_EQ(occ.size(), structures + summary.boxes);
      const Intersection& w = *sc->world;
      const dh_vlm::data::HdMap map = w.toHdMap("t", Eigen::Isometry2d::Identity());
      const double half_lane = w.config().lane_width / 2.0;
      const double square = w.crosswalkFar() + ClutterConfig().corner_clearance;
      // Footprints and bottom heights of the clutter below the signal arms.
      std::vector<std::pair<Rect2, double>> ground_level;
      for (std::size_t k = structures; k < occ.size(); ++k)
      {
        const Occluder& o = occ[k];
        ASSERT_TRUE(isClutter(o));
        ++kinds[static_cast<int>(o.kind)];
        if (o.kind == OccluderKind::kPole && elevated(o))
        {
          continue;
        }
        const Rect2 r = footprint(o);
        ground_level.push_back({r, o.box.center.z() - o.box.h / 2.0});
        double nearest = 1e18;
        for (const auto& lane : map.lanes)
        {
          for (std::size_t i = 0; i + 1 < lane.centerline.size(); ++i)
          {
            nearest = std::min(nearest, rectSegmentDistance(r, lane.centerline[i], lane.centerline[i + 1]));
          }
        }
        EXPECT_GE(nearest, half_lane) << scenarioName(family) << " seed " << seed << " kind "
                                      << occluderKindName(o.kind) << " at " << o.box.center.transpose();
        if (o.kind != OccluderKind::kPole)
        {
          EXPECT_FALSE(std::fabs(o.box.center.x()) < square && std::fabs(o.box.center.y()) < square)
              << occluderKindName(o.kind) << " at " << o.box.center.transpose();
        }
      }
      // Run the traffic for 12 s, spawning as the generator does, and look every 0.5 s.
      Rng traffic_rng(seed + 100);
      TrafficSim& t = *sc->traffic;
      for (int step = 0; t.time() < 12.0; ++step)
      {
        sc->spawn(traffic_rng);
        t.step();
        if (step % 10 != 0)
        {
          continue;
        }
        for (const auto& a : t.agents())
        {
          if (!a.active)
          {
            continue;
          }
          const Rect2 fp = t.footprint(a);
          for (const auto& [r, bottom] : ground_level)
          {
            // Crowns over a parked van (their bottom above its roof) do not meet it.
            if (bottom < a.h && (r.center - fp.center).norm() < 0.5 * (std::hypot(r.l, r.w) + std::hypot(fp.l, fp.w)))
            {
              EXPECT_FALSE(rectsOverlap(fp, r))
                  << scenarioName(family) << " seed " << seed << " agent " << a.id << " (" << agentKindName(a.kind)
                  << ") meets clutter at " << r.center.transpose();
            }
          }
        }
      }
    }
  }
  for (int k = 1; k < static_cast<int>(OccluderKind::kCount); ++k)
  {
    EXPECT_GT(kinds[k], 0) << occluderKindName(static_cast<OccluderKind>(k));
  }
}

TEST(SimClutter, DeterministicAndLeavesTheTrafficAlone)
{
  Rng a_rng(9);
  Rng b_rng(9);
  Rng c_rng(9);
  auto a = buildScenario(ScenarioFamily::kDense, a_rng);
  auto b = buildScenario(ScenarioFamily::kDense, b_rng);
  auto c = buildScenario(ScenarioFamily::kDense, c_rng);
  addClutter(*a, ClutterConfig(), 5);
  addClutter(*b, ClutterConfig(), 5);
  ASSERT_EQ(a->world->occluders().size(), b->world->occluders().size());
  for (std::size_t k = 0; k < a->world->occluders().size(); ++k)
  {
    const auto& p = a->world->occluders()[k];
    const auto& q = b->world->occluders()[k];
    EXPECT_EQ(p.box.center, q.box.center);
    EXPECT_EQ(p.box.l, q.box.l);
    EXPECT_EQ(p.box.h, q.box.h);
    EXPECT_EQ(p.kind, q.kind);
  }
  // Another clutter seed moves the clutter; no clutter keeps the world as built.
  auto d_rng = Rng(9);
  auto d = buildScenario(ScenarioFamily::kDense, d_rng);
  addClutter(*d, ClutterConfig(), 6);
  EXPECT_NE(d->world->occluders().back().box.center, a->world->occluders().back().box.center);
  ClutterConfig off;
  off.enabled = false;
  const std::size_t before = c->world->occluders().size();
  EXPECT_EQ(addClutter(*c, off, 5).boxes, 0);
  EXPECT_EQ(c->world->occluders().size(), before);
  // The scenario's own stream is untouched: the agents (and what the stream draws next) agree.
  ASSERT_EQ(a->traffic->agents().size(), c->traffic->agents().size());
  for (std::size_t k = 0; k < a->traffic->agents().size(); ++k)
  {
    EXPECT_EQ(a->traffic->agents()[k].path.points(), c->traffic->agents()[k].path.points());
    EXPECT_EQ(a->traffic->agents()[k].l, c->traffic->agents()[k].l);
  }
  EXPECT_EQ(a_rng.bits(), c_rng.bits());
}

// A ray into a foliage box returns from inside it; without scatter, from its entry face.
TEST(SimClutter, FoliageReturnsComeFromInsideTheCrown)
{
  LidarConfig cfg = vehicleLidarConfig();
  cfg.range_noise = 0.0;
  cfg.dropout = 0.0;
  const LidarSimulator lidar(cfg);
  RayBox crown;
  crown.box.center = Eigen::Vector3d(12.0, 0.0, 2.0);
  crown.box.l = 4.0;  // x from 10 to 14
  crown.box.w = 4.0;
  crown.box.h = 2.0;
  crown.labelled = false;
  // Every ray that reaches the box (sensor 1 m up, level) enters it through its near face
  // x = 10 and leaves through the far face or the top.
  std::vector<int> hits;
  auto xs = [&](float scatter)
  {
    crown.scatter = scatter;
    Rng rng(1);
    const ScanResult res = lidar.scan(Eigen::Isometry3d::Identity(), {crown}, rng, false, 0.0, 1.0);
    hits.push_back(res.returns[0]);
    std::vector<double> out;
    for (const auto& p : res.cloud.points)
    {
      if (p.z() > 0.5f)  // not the ground
      {
        out.push_back(p.x());
      }
    }
    return out;
  };
  const auto surface = xs(0.0f);
  const auto inside = xs(1.0f);
  ASSERT_GT(surface.size(), 50u);
  ASSERT_EQ(static_cast<int>(surface.size()), hits[0]);
  ASSERT_EQ(hits[0], hits[1]);  // the same rays stop in the box either way
  ASSERT_EQ(surface.size(), inside.size());
  for (double x : surface)
  {
    EXPECT_NEAR(x, 10.0, 1e-3);
  }
  int deep = 0;
  for (double x : inside)
  {
    EXPECT_GE(x, 10.0 - 1e-3);
    EXPECT_LE(x, 14.0 + 1e-3);
    deep += x > 11.0 ? 1 : 0;
  }
  // Depths spread evenly over each ray's path through the box: rays leaving through the far face
  // return beyond the first metre 3 times in 4, steep ones leaving through the top less often;
  // on the surface none does.
  EXPECT_GT(deep, static_cast<int>(0.45 * inside.size()));
}
