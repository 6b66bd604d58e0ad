// synthesize_spd: writes a synthetic V2X-Seq-SPD data set (intersections with occluders, an
// expert ego, both LiDARs ray-cast, cooperative labels) and prints its statistics as JSON.
#include "dh_vlm/common/error.h"
#include "dh_vlm/sim/synthesize.h"

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>

namespace
{
void usage()
{
  std::cerr << "usage: synthesize_spd --out DIR [--sequences N] [--frames F] [--seed S]\n"
               "                      [--scenario mix|occluded_pedestrian|unprotected_left|stalled_vehicle|dense]\n"
               "                      [--lanes L] [--images] [--min-points K] [--single-thread]\n";
}

long parseInt(const std::string& flag, const std::string& value)
{
  char* end = nullptr;
  const long v = std::strtol(value.c_str(), &end, 10);
  if (value.empty() || *end != '\0')
  {
    throw dh_vlm::Error("", flag, "expected an integer, got '" + value + "'");
  }
  return v;
}
}  // namespace

int main(int argc, char** argv)
{
  dh_vlm::sim::SynthesisOptions options;
  try
  {
    for (int i = 1; i < argc; ++i)
    {
      const std::string arg = argv[i];
      auto value = [&]() -> std::string
      {
        if (i + 1 >= argc)
        {
          throw dh_vlm::Error("", arg, "missing value");
        }
        return argv[++i];
      };
      if (arg == "--out")
      {
        options.out_dir = value();
      }
      else if (arg == "--sequences")
      {
        options.sequences = static_cast<int>(parseInt(arg, value()));
      }
      else if (arg == "--frames")
      {
        options.frames = static_cast<int>(parseInt(arg, value()));
      }
      else if (arg == "--seed")
      {
        options.seed = static_cast<std::uint64_t>(parseInt(arg, value()));
      }
      else if (arg == "--scenario")
      {
        options.scenario = value();
      }
      else if (arg == "--lanes")
      {
        options.lanes = static_cast<int>(parseInt(arg, value()));
      }
      else if (arg == "--images")
      {
        options.images = true;
      }
      else if (arg == "--min-points")
      {
        options.min_points = static_cast<int>(parseInt(arg, value()));
      }
      else if (arg == "--single-thread")
      {
        options.threads = false;
      }
      else if (arg == "--help" || arg == "-h")
      {
        usage();
        return 0;
      }
      else
      {
        throw dh_vlm::Error("", arg, "unknown option");
      }
    }
    const auto stats = dh_vlm::sim::synthesizeSpd(options);
    for (const auto& s : stats.per_sequence)
    {
      std::fprintf(stderr,
                   "sequence %s %-20s frames %d  agents/frame %.1f  labels veh %.1f inf %.1f  cooperation %.0f%%\n",
                   s.sequence_id.c_str(), s.scenario.c_str(), s.frames, s.agents_per_frame, s.vehicle_labels_per_frame,
                   s.infra_labels_per_frame, 100.0 * s.cooperation_frames / std::max(1, s.frames));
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
    std::cerr << "synthesize_spd: " << e.what() << std::endl;
    usage();
    return 1;
  }
  return 0;
}
