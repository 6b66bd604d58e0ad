// build_dataset: DH-VLM samples (queries of both sides, fused queries, ego state, planning
// label, occupancy target, ground-truth agents over 5 s) from a V2X-Seq-SPD root, or from a
// DAIR-V2X-C root through its SPD form (data/dair_v2x_c_to_spd.h: one sequence per record),
// written as a sample set folder (include/dh_vlm/dataset/sample_io.h). A progress bar on stderr,
// a summary on stdout.
#include "cli.h"
#include "dh_vlm/data/dair_v2x_c_to_spd.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/fusion/query_fusion.h"

#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  using dh_vlm::tools::integerIn;
  dh_vlm::dataset::BuildOptions o;
  CLI::App app{
      "Builds DH-VLM samples from a V2X-Seq-SPD root: one per vehicle frame with a cooperative pair. "
      "Equal arguments give byte-identical output.",
      "build_dataset"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--root", o.root,
                 "data set root: V2X-Seq-SPD (vehicle-side/, infrastructure-side/, cooperative/, maps/) or "
                 "DAIR-V2X-C (with --format dair-v2x-c)")
      ->required();
  std::string format = "spd";
  app.add_option("--format", format,
                 "spd, or dair-v2x-c: each record (batch) is first written as an SPD sequence under --spd-root")
      ->check(CLI::IsMember({"spd", "dair-v2x-c"}))
      ->capture_default_str();
  std::string spd_root;
  app.add_option("--spd-root", spd_root, "dair-v2x-c: where its SPD form is written (default: OUT-spd)");
  app.add_option("--out", o.out_dir, "output folder (created)")->required();
  app.add_option("--split", o.split, "sequences of the root's cooperative split, or all")
      ->check(CLI::IsMember({"train", "val", "test", "all"}))
      ->capture_default_str();
  std::string queries = "perception";
  app.add_option("--queries", queries,
                 "perception: the LiDAR front end on each side's clouds; labels: each side's labels with its "
                 "visibility")
      ->check(CLI::IsMember({"perception", "labels"}))
      ->capture_default_str();
  double grid_size = 100.0;
  double grid_resolution = 1.0;
  app.add_option("--grid-size", grid_size, "side of the ego-centred BEV occupancy grid (m)")
      ->check(CLI::Range(1.0, 1000.0))
      ->capture_default_str();
  app.add_option("--grid-resolution", grid_resolution, "cell size of the occupancy grid (m)")
      ->check(CLI::Range(0.05, 100.0))
      ->capture_default_str();
  app.add_option("--max-samples", o.max_samples_per_sequence, "at most N samples per sequence (0: all)")
      ->check(integerIn(0))
      ->capture_default_str();
  bool no_point_stats = false;
  app.add_flag("--no-point-stats", no_point_stats,
               "labels mode: leave the queries' point statistics 0 instead of reading each side's cloud");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  const int cells = static_cast<int>(std::lround(grid_size / grid_resolution));
  if (cells < 1 || cells > 4000)
  {
    std::cerr << "build_dataset: error: --grid-size / --grid-resolution must give 1..4000 cells, got " << cells
              << "\nRun with --help for more information.\n";
    return dh_vlm::tools::kUsageError;
  }
  if (format == "dair-v2x-c")
  {
    // The SPD form of the DAIR-V2X-C root is what the sample builder reads.
    if (spd_root.empty())
    {
      spd_root = o.out_dir + "-spd";
    }
    try
    {
      dh_vlm::data::DatasetOptions dataset_options;
      dataset_options.skip_missing = true;
      const dh_vlm::data::DairV2xCDataset dair(o.root, dataset_options);
      const auto c = dh_vlm::data::writeDairV2xCAsSpd(dair, spd_root);
      std::printf("dair-v2x-c: %zu records -> %s (%zu vehicle, %zu roadside frames, %zu pairs; %zu left out)\n",
                  c.sequences.size(), spd_root.c_str(), c.vehicle_frames, c.infrastructure_frames, c.pairs,
                  c.skipped.size() + dair.skipped().count());
      for (const auto& [batch, sequence] : c.sequences)
      {
        std::printf("  record %s -> sequence %s\n", batch.c_str(), sequence.c_str());
      }
      for (const std::string& r : dair.skipped().reasons)
      {
        std::printf("  left out: %s\n", r.c_str());
      }
      for (const std::string& r : c.skipped)
      {
        std::printf("  left out: %s\n", r.c_str());
      }
    }
    catch (const std::exception& e)
    {
      std::cerr << "build_dataset: " << e.what() << std::endl;
      return 1;
    }
    o.root = spd_root;
  }
  o.queries = dh_vlm::dataset::parseQueryMode(queries);
  o.label_point_stats = !no_point_stats;
  o.occupancy.resolution = grid_resolution;
  o.occupancy.width = o.occupancy.height = cells;
  o.occupancy.x_min = o.occupancy.y_min = -0.5 * cells * grid_resolution;

  try
  {
    int last_percent = -1;
    const auto progress = [&](std::size_t done, std::size_t total)
    {
      const int percent = total ? static_cast<int>(100 * done / total) : 100;
      if (percent == last_percent)
        return;
      last_percent = percent;
      const int bar = percent / 4;
      std::fprintf(stderr, "\r[%-25s] %3d%%  %zu / %zu sweeps", std::string(bar, '#').c_str(), percent, done, total);
      if (done >= total)
        std::fprintf(stderr, "\n");
      std::fflush(stderr);
    };
    const auto s = dh_vlm::dataset::buildDataset(o, progress);
    std::printf("samples: %zu from %zu sequences (%zu vehicle frames, %zu without a cooperative pair) -> %s\n",
                s.samples, s.sequences, s.vehicle_frames, s.frames_without_pair, o.out_dir.c_str());
    std::printf(
        "queries: %s; per sample: vehicle %.1f, infrastructure %.1f, fused %.1f agents; labelled %.1f "
        "(%.1f only the roadside sees); occupied cells %.1f\n",
        queries.c_str(), s.vehicle_agents, s.infrastructure_agents, s.fused_agents, s.gt_agents, s.hidden_agents,
        s.occupied_cells);
    std::printf("samples without an infrastructure sweep yet: %zu; with all 10 waypoints valid: %zu\n",
                s.samples_without_infra, s.samples_full_future);
    for (const auto& [family, n] : s.per_scenario)
    {
      std::printf("  %-20s %zu samples\n", family.empty() ? "(unknown family)" : family.c_str(), n);
    }
    std::printf("fusion: %ld fused, %ld vehicle only, %ld complemented", s.fusion.fused, s.fusion.vehicle_only,
                s.fusion.complemented);
    for (int r = 0; r < dh_vlm::fusion::kNumFusionReasons; ++r)
    {
      if (s.fusion.reasons[r])
        std::printf(", %s %ld", dh_vlm::fusion::fusionReasonName(static_cast<dh_vlm::fusion::FusionReason>(r)),
                    s.fusion.reasons[r]);
    }
    std::printf("\ntime: %.1f s (%.1f samples/s)\n", s.seconds, s.samples / std::max(s.seconds, 1e-9));
  }
  catch (const std::exception& e)
  {
    std::cerr << "build_dataset: "
              << dh_vlm::tools::flagMessage(e, {{"split", "--split"}, {"queries", "--queries"}, {"output folder", "--out"}})
              << std::endl;
    return 1;
  }
  return 0;
}
