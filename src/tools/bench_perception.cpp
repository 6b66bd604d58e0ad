// bench_perception: wall time of SidePerception per sweep for each side on generator clouds
// (vehicle sweeps of ~60k points, roadside sweeps of the generator's size) with the detector's
// stage breakdown, and of QueryFusion on 100 x 100 agent queries. One thread: the detector and
// the fusion are single-threaded code, PCL's filters and clustering used here have no OpenMP,
// and OMP_NUM_THREADS=1 is set before anything runs for any library that might. Data: an
// existing SPD root (--root) or a small data set the generator writes to a temporary folder.
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/perception/side_perception.h"
#include "dh_vlm/sim/synthesize.h"

#include <nlohmann/json.hpp>

#include <unistd.h>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <random>
#include <string>
#include <vector>

namespace
{
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Summary
{
  double min = 0.0, median = 0.0, mean = 0.0, max = 0.0;
};

Summary summarize(std::vector<double> v)
{
  Summary s;
  if (v.empty())
  {
    return s;
  }
  std::sort(v.begin(), v.end());
  s.min = v.front();
  s.max = v.back();
  s.median = v[v.size() / 2];
  double sum = 0.0;
  for (double x : v)
  {
    sum += x;
  }
  s.mean = sum / v.size();
  return s;
}

nlohmann::json summaryJson(const Summary& s)
{
  return {{"min", s.min}, {"median", s.median}, {"mean", s.mean}, {"max", s.max}};
}

struct SideBench
{
  std::string side;
  int sweeps = 0;
  double mean_points = 0.0;
  // Per sweep: the minimum over the repeats of each sweep, then summarised over the sweeps.
  Summary total, detect, crop, voxel, ground, cluster, fit, track;
  double mean_detections = 0.0;
};

SideBench benchSide(dh_vlm::perception::Side side, const std::vector<dh_vlm::data::PointCloud>& clouds,
                    const std::vector<Eigen::Isometry3d>& poses, const std::vector<double>& stamps, int repeats)
{
  using namespace dh_vlm::perception;
  const std::size_t n = clouds.size();
  std::vector<double> total(n, 1e300), detect(n, 1e300), crop(n, 1e300), voxel(n, 1e300), ground(n, 1e300),
      cluster(n, 1e300), fit(n, 1e300), track(n, 1e300);
  double detections = 0.0;
  for (int r = 0; r < repeats; ++r)
  {
    SidePerceptionConfig config = SidePerceptionConfig::defaults(side);
    config.map_queries = false;
    SidePerception perception(config);
    for (std::size_t k = 0; k < n; ++k)
    {
      const auto t0 = Clock::now();
      const SideOutput o = perception.process(clouds[k], stamps[k], poses[k], nullptr);
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      total[k] = std::min(total[k], ms);
      detect[k] = std::min(detect[k], o.timing.detect_ms);
      crop[k] = std::min(crop[k], o.detector.crop_ms);
      voxel[k] = std::min(voxel[k], o.detector.voxel_ms);
      ground[k] = std::min(ground[k], o.detector.ground_ms);
      cluster[k] = std::min(cluster[k], o.detector.cluster_ms);
      fit[k] = std::min(fit[k], o.detector.fit_ms);
      track[k] = std::min(track[k], o.timing.track_ms + o.timing.queries_ms);
      if (r == 0)
      {
        detections += o.detections.size();
      }
    }
  }
  SideBench b;
  b.side = sideName(side);
  b.sweeps = static_cast<int>(n);
  for (const auto& c : clouds)
  {
    b.mean_points += c.size();
  }
  b.mean_points /= std::max<std::size_t>(n, 1);
  b.mean_detections = detections / std::max<std::size_t>(n, 1);
  b.total = summarize(total);
  b.detect = summarize(detect);
  b.crop = summarize(crop);
  b.voxel = summarize(voxel);
  b.ground = summarize(ground);
  b.cluster = summarize(cluster);
  b.fit = summarize(fit);
  b.track = summarize(track);
  return b;
}

dh_vlm::perception::AgentQuery randomAgent(std::mt19937_64& rng, const Eigen::Vector2d& centre, int id,
                                           dh_vlm::perception::QuerySource source)
{
  using namespace dh_vlm::perception;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  AgentQuery q;
  q.track_id = id;
  q.source = source;
  const bool car = (id % 4) != 0;
  q.category = car ? "Car" : "Pedestrian";
  q.score = 0.5 + 0.4 * std::abs(u(rng));
  q.center = Eigen::Vector3d(centre.x(), centre.y(), -1.0);
  q.length = car ? 4.5 : 0.6;
  q.width = car ? 1.85 : 0.6;
  q.height = car ? 1.5 : 1.7;
  q.yaw = M_PI * u(rng);
  q.velocity = Eigen::Vector3d(3.0 * u(rng), 3.0 * u(rng), 0.0);
  q.feature.assign(kAgentFeatureDim, 0.1f);
  return q;
}

// 100 vehicle and 100 infrastructure agents, 60 of them seen by both sides (the roadside's
// copies off by up to 0.5 m), spread over +-80 m; the transform is a 30 deg turn and 40 m shift.
Summary benchFusion(int agents, int repeats, int* fused_out)
{
  using namespace dh_vlm;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> pos(-80.0, 80.0), jitter(-0.5, 0.5);
  fusion::FusionInput in;
  in.infrastructure_to_vehicle =
      Eigen::Translation3d(40.0, -10.0, 0.5) * Eigen::AngleAxisd(M_PI / 6, Eigen::Vector3d::UnitZ());
  const Eigen::Isometry3d v2i = in.infrastructure_to_vehicle.inverse();
  in.vehicle.stamp = 100.0;
  in.infrastructure.stamp = 100.03;
  in.transform_stamp = 100.0;
  in.fusion_time = 100.0;
  const int shared = agents * 3 / 5;
  for (int k = 0; k < agents; ++k)
  {
    Eigen::Vector2d c(pos(rng), pos(rng));
    if (std::hypot(c.x(), c.y()) < 5.0)
    {
      c.x() += 10.0;  // keep clear of the ego footprint
    }
    in.vehicle.agents.push_back(randomAgent(rng, c, k, perception::QuerySource::kVehicle));
    Eigen::Vector2d ci;
    if (k < shared)
    {
      const Eigen::Vector3d p = v2i * Eigen::Vector3d(c.x() + jitter(rng), c.y() + jitter(rng), -1.0);
      ci = p.head<2>();
    }
    else
    {
      ci = Eigen::Vector2d(pos(rng), pos(rng));
    }
    perception::AgentQuery q = randomAgent(rng, ci, k, perception::QuerySource::kInfrastructure);
    q.category = in.vehicle.agents.back().category;
    in.infrastructure.agents.push_back(q);
  }
  fusion::QueryFusion fusion;
  std::vector<double> times;
  for (int r = 0; r < repeats; ++r)
  {
    const auto t0 = Clock::now();
    const fusion::FusedQueries out = fusion.fuse(in);
    times.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    *fused_out = static_cast<int>(out.counters.fused);
  }
  return summarize(times);
}

std::string ms(const Summary& s)
{
  char buf[96];
  std::snprintf(buf, sizeof(buf), "%7.2f %7.2f %7.2f %7.2f", s.min, s.median, s.mean, s.max);
  return buf;
}

}  // namespace

int main(int argc, char** argv)
{
  setenv("OMP_NUM_THREADS", "1", 1);
  std::string root;
  int sweeps = 20;
  int repeats = 3;
  int fusion_agents = 100;
  int fusion_repeats = 200;
  std::uint64_t seed = 5;
  bool json = false;
  CLI::App app{"Times SidePerception per sweep and side on generator clouds, and QueryFusion on N x N queries.",
               "bench_perception"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--root", root, "SPD root to read sweeps from (default: generate one into a temporary folder)");
  app.add_option("--sweeps", sweeps, "consecutive sweeps per side")
      ->check(dh_vlm::tools::integerIn(1, 1000))
      ->capture_default_str();
  app.add_option("--repeats", repeats, "passes over the sweeps; each sweep's minimum is kept")
      ->check(dh_vlm::tools::integerIn(1, 100))
      ->capture_default_str();
  app.add_option("--fusion-agents", fusion_agents, "agents per side for the fusion timing")
      ->check(dh_vlm::tools::integerIn(1, 10000))
      ->capture_default_str();
  app.add_option("--fusion-repeats", fusion_repeats, "fusion calls timed")
      ->check(dh_vlm::tools::integerIn(1, 100000))
      ->capture_default_str();
  app.add_option("--seed", seed, "generator seed when no --root is given")->capture_default_str();
  app.add_flag("--json", json, "print JSON instead of a table");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  fs::path temp;
  try
  {
    if (root.empty())
    {
      temp = fs::temp_directory_path() / ("bench_perception_" + std::to_string(::getpid()));
      dh_vlm::sim::SynthesisOptions o;
      o.out_dir = temp.string();
      o.sequences = 1;
      o.frames = sweeps;
      o.seed = seed;
      o.scenario = "dense";
      dh_vlm::sim::synthesizeSpd(o);
      root = temp.string();
    }
    dh_vlm::data::SpdDataset ds(root);
    const std::string seq_id = ds.sequenceIds().at(0);
    const dh_vlm::data::SpdSequence& seq = ds.sequence(seq_id);
    std::vector<dh_vlm::data::PointCloud> vc, ic;
    std::vector<Eigen::Isometry3d> vp, ip;
    std::vector<double> vs, is;
    for (std::size_t k = 0; k < seq.vehicle_frames.size() && static_cast<int>(k) < sweeps; ++k)
    {
      const auto& f = ds.vehicleFrames()[seq.vehicle_frames[k]];
      vc.push_back(ds.loadVehicleCloud(f));
      vp.push_back(ds.loadVehicleCalib(f).lidarToWorld());
      vs.push_back(f.pointcloud_timestamp_us * 1e-6);
    }
    for (std::size_t k = 0; k < seq.infrastructure_frames.size() && static_cast<int>(k) < sweeps; ++k)
    {
      const auto& f = ds.infrastructureFrames()[seq.infrastructure_frames[k]];
      ic.push_back(ds.loadInfrastructureCloud(f));
      ip.push_back(dh_vlm::data::orthonormalized(ds.loadInfrastructureCalib(f).virtuallidar_to_world));
      is.push_back(f.pointcloud_timestamp_us * 1e-6);
    }
    if (!temp.empty())
    {
      fs::remove_all(temp);
      temp.clear();
    }
    const SideBench veh = benchSide(dh_vlm::perception::Side::kVehicle, vc, vp, vs, repeats);
    const SideBench inf = benchSide(dh_vlm::perception::Side::kInfrastructure, ic, ip, is, repeats);
    int fused = 0;
    const Summary fusion = benchFusion(fusion_agents, fusion_repeats, &fused);
    if (json)
    {
      nlohmann::json j;
      for (const SideBench* b : {&veh, &inf})
      {
        j[b->side] = {{"sweeps", b->sweeps},
                      {"mean_points", b->mean_points},
                      {"mean_detections", b->mean_detections},
                      {"total_ms", summaryJson(b->total)},
                      {"detect_ms", summaryJson(b->detect)},
                      {"crop_ms", summaryJson(b->crop)},
                      {"voxel_ms", summaryJson(b->voxel)},
                      {"ground_ms", summaryJson(b->ground)},
                      {"cluster_ms", summaryJson(b->cluster)},
                      {"fit_ms", summaryJson(b->fit)},
                      {"track_ms", summaryJson(b->track)}};
      }
      j["fusion"] = {{"agents_per_side", fusion_agents}, {"fused_pairs", fused}, {"ms", summaryJson(fusion)}};
      j["repeats"] = repeats;
      j["threads"] = 1;
      std::printf("%s\n", j.dump(2).c_str());
    }
    else
    {
      std::printf(
          "bench_perception: one thread; per sweep the minimum of %d passes, then over sweeps: min median "
          "mean max (ms)\n",
          repeats);
      for (const SideBench* b : {&veh, &inf})
      {
        std::printf("\n%s: %d sweeps, %.0f points per sweep, %.1f detections per sweep\n", b->side.c_str(), b->sweeps,
                    b->mean_points, b->mean_detections);
        std::printf("  %-22s %s\n", "total", ms(b->total).c_str());
        std::printf("  %-22s %s\n", "detect", ms(b->detect).c_str());
        std::printf("  %-22s %s\n", "  crop", ms(b->crop).c_str());
        std::printf("  %-22s %s\n", "  voxel grid", ms(b->voxel).c_str());
        std::printf("  %-22s %s\n", "  ground filter", ms(b->ground).c_str());
        std::printf("  %-22s %s\n", "  clustering", ms(b->cluster).c_str());
        std::printf("  %-22s %s\n", "  box fit + class", ms(b->fit).c_str());
        std::printf("  %-22s %s\n", "track + queries", ms(b->track).c_str());
      }
      std::printf("\nfusion %d x %d queries (%d fused pairs), %d calls: %s ms\n", fusion_agents, fusion_agents, fused,
                  fusion_repeats, ms(fusion).c_str());
    }
  }
  catch (const std::exception& e)
  {
    if (!temp.empty())
    {
      std::error_code ec;
      fs::remove_all(temp, ec);
    }
    std::cerr << "bench_perception: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
