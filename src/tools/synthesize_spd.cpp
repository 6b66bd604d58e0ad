// synthesize_spd: writes a synthetic V2X-Seq-SPD data set (intersections with occluders, an
// expert ego, unlabelled street clutter, both LiDARs ray-cast, cooperative labels) and prints its
// statistics as JSON.
#include "cli.h"
#include "dh_vlm/sim/synthesize.h"

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  using dh_vlm::tools::integerIn;
  dh_vlm::sim::SynthesisOptions options;
  CLI::App app{
      "Writes a synthetic V2X-Seq-SPD data set and prints its statistics as JSON (stdout); "
      "per-sequence lines go to stderr. Equal arguments give byte-identical output.",
      "synthesize_spd"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--out", options.out_dir, "output folder (created)")->required();
  app.add_option("--sequences", options.sequences, "number of sequences, at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--frames", options.frames, "vehicle frames per sequence (10 Hz), at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--seed", options.seed, "random seed")->capture_default_str();
  app.add_option("--scenario", options.scenario, "scenario family; mix cycles through the four")
      ->check(CLI::IsMember(dh_vlm::sim::scenarioChoices()))
      ->capture_default_str();
  app.add_option("--lanes", options.lanes, "lanes per approach, 1..4 (0: each family's own)")
      ->check(integerIn(0, 4))
      ->capture_default_str();
  app.add_flag("--images", options.images, "also render 1920x1080 camera views per side");
  app.add_option("--min-points", options.min_points, "LiDAR returns a side needs to label an object, at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  bool single_thread = false;
  app.add_flag("--single-thread", single_thread, "ray-cast the two LiDARs one after the other");
  std::string clutter_config;
  app.add_option("--clutter-config", clutter_config,
                 "YAML file of street-clutter amounts and shapes (config/synthesis/clutter.yaml; default: built-in)");
  bool no_clutter = false;
  app.add_flag("--no-clutter", no_clutter, "no street clutter (trees, fences, poles, furniture, bikes, facades)");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  options.threads = !single_thread;

  try
  {
    if (!clutter_config.empty())
    {
      options.clutter = dh_vlm::sim::loadClutterConfig(clutter_config);
    }
    if (no_clutter)
    {
      options.clutter.enabled = false;
    }
    const auto stats = dh_vlm::sim::synthesizeSpd(options);
    for (const auto& s : stats.per_sequence)
    {
      std::fprintf(stderr,
                   "sequence %s %-20s frames %d  agents/frame %.1f  labels veh %.1f inf %.1f  cooperation %.0f%%  "
                   "clutter %d boxes, points/frame veh %.0f inf %.0f\n",
                   s.sequence_id.c_str(), s.scenario.c_str(), s.frames, s.agents_per_frame, s.vehicle_labels_per_frame,
                   s.infra_labels_per_frame, 100.0 * s.cooperation_frames / std::max(1, s.frames), s.clutter_boxes,
                   s.vehicle_clutter_points_per_frame, s.infra_clutter_points_per_frame);
      for (const auto& g : s.guard_events)
      {
        std::fprintf(stderr, "  overlap guard: %s\n", g.c_str());
      }
    }
    std::fprintf(stderr, "total: %d frames, %.1f agents/frame, cooperation value %.1f%%, %.2f frames/s\n", stats.frames,
                 stats.agents_per_frame, 100.0 * stats.cooperation_value, stats.frames_per_second);
    std::cout << dh_vlm::sim::statsToJson(stats) << std::endl;
  }
  catch (const std::exception& e)
  {
    std::cerr << "synthesize_spd: "
              << dh_vlm::tools::flagMessage(e, {{"output folder", "--out"},
                                                {"sequences", "--sequences"},
                                                {"frames", "--frames"},
                                                {"lanes", "--lanes"},
                                                {"min_points", "--min-points"},
                                                {"scenario family", "--scenario"}})
              << std::endl;
    return 1;
  }
  return 0;
}
