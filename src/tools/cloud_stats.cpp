// cloud_stats: per-side statistics of a V2X-Seq-SPD or DAIR-V2X-C data set (points per sweep,
// ground height, elevation / range / azimuth percentiles, intensity type and percentiles, class
// counts, object clusters by footprint and height), so that a synthetic data set can be held
// against the real release. Links only dh_vlm_data (no ROS, no libtorch).
#include "dh_vlm/data/cloud_stats.h"
#include "cli.h"

#include <cstdio>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  std::string root;
  std::string format = "spd";
  int frames = 20;
  bool json = false;
  CLI::App app{"Prints per-side point-cloud and label statistics of a data set.", "cloud_stats"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--root", root, "data set root")->required();
  app.add_option("--format", format, "data set layout")
      ->check(CLI::IsMember({"spd", "dair-v2x-c"}))
      ->capture_default_str();
  app.add_option("--frames", frames, "sweeps per side, spread evenly over the data set (0: all)")
      ->check(dh_vlm::tools::integerIn(0))
      ->capture_default_str();
  app.add_flag("--json", json, "print JSON instead of a table");
  dh_vlm::data::ClusterParams clusters;
  app.add_option("--cluster-range", clusters.max_range, "horizontal range (m) of the points clustered")
      ->check(CLI::Range(1.0, 1000.0))
      ->capture_default_str();
  app.add_option("--cluster-tolerance", clusters.tolerance, "Euclidean clustering distance (m)")
      ->check(CLI::Range(0.05, 5.0))
      ->capture_default_str();
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  try
  {
    const auto stats = dh_vlm::data::cloudStatsOfDataset(root, format, frames, clusters);
    if (json)
    {
      std::printf("%s\n", dh_vlm::data::cloudStatsToJson(stats).c_str());
    }
    else
    {
      std::printf("%s", dh_vlm::data::cloudStatsToText(stats).c_str());
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "cloud_stats: " << dh_vlm::tools::flagMessage(e, {{"data set format", "--format"}}) << std::endl;
    return 1;
  }
  return 0;
}
