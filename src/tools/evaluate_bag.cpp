// evaluate_bag: open-loop planning metrics of trajectories recorded off the cooperative pipeline
// against the converted bag's ground truth (the library and its rules:
// include/dh_vlm/ros/bag_evaluation.h); this file is the command line and the report.
//
//   rosrun dh_vlm evaluate_bag --bag RECORDED --truth CONVERTED [--waypoints model|driven] [--json]
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/bag_evaluation.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <string>

namespace
{
namespace dataset = dh_vlm::dataset;
namespace rosglue = dh_vlm::rosglue;

nlohmann::json toJson(const rosglue::BagEvaluation& r, const std::string& waypoints)
{
  nlohmann::json j;
  j["trajectories"] = r.trajectories;
  j["matched"] = r.matched;
  j["without_truth"] = r.without_truth;
  j["truth_frames"] = r.truth_frames;
  j["cooperative_share"] = static_cast<double>(r.cooperative) / static_cast<double>(r.trajectories);
  j["fallbacks"] = r.fallbacks;
  j["speed_limited"] = r.speed_limited;
  j["model_plans"] = r.trajectories - r.fallbacks - r.speed_limited;
  j["waypoints"] = waypoints;
  j["l2_m"] = r.metrics.l2;
  j["l2_avg_m"] = r.metrics.l2_avg;
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    const char* name = dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p));
    j[std::string("collision_") + name] = r.metrics.collision[p];
    j[std::string("collision_avg_") + name] = r.metrics.collision_avg[p];
  }
  j["recording_s"] = r.recording_s;
  for (const auto& [topic, g] : r.guidance)
  {
    j["guidance"][topic] = {{"messages", g.messages},
                            {"mean_bytes", g.bytes / static_cast<double>(g.messages)},
                            {"rate_hz", r.recording_s > 0 ? g.messages / r.recording_s : 0.0},
                            {"bits_per_second", r.recording_s > 0 ? 8.0 * g.bytes / r.recording_s : 0.0}};
  }
  return j;
}

void printReport(const rosglue::BagEvaluation& r, const std::string& waypoints)
{
  std::printf(
      "evaluate_bag: %ld trajectories, %ld matched to ground truth (%zu truth frames), %.0f %% cooperative; "
      "plans: %ld the model's, %ld speed-limited, %ld braking fallbacks; scoring the %s waypoints\n",
      r.trajectories, r.matched, r.truth_frames, 100.0 * r.cooperative / static_cast<double>(r.trajectories),
      r.trajectories - r.fallbacks - r.speed_limited, r.speed_limited, r.fallbacks, waypoints.c_str());
  const dataset::MetricsRow& m = r.metrics;
  std::printf("  L2 (m)           1s %.3f  2s %.3f  3s %.3f  4s %.3f  5s %.3f  avg %.3f\n", m.l2[0], m.l2[1], m.l2[2],
              m.l2[3], m.l2[4], m.l2_avg);
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    const auto& c = m.collision[p];
    std::printf("  collision %-8s 1s %.3f  2s %.3f  3s %.3f  4s %.3f  5s %.3f  avg %.3f\n",
                dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p)), c[0], c[1], c[2], c[3],
                c[4], m.collision_avg[p]);
  }
  for (const auto& [topic, g] : r.guidance)
  {
    std::printf("  guidance on %s: %ld messages, %.0f bytes each, %.2f Hz, %.0f bit/s over %.1f s\n", topic.c_str(),
                g.messages, g.bytes / g.messages, r.recording_s > 0 ? g.messages / r.recording_s : 0.0,
                r.recording_s > 0 ? 8.0 * g.bytes / r.recording_s : 0.0, r.recording_s);
  }
}

}  // namespace

int main(int argc, char** argv)
{
  CLI::App app{
      "Open-loop planning metrics of trajectories recorded off the cooperative pipeline against the "
      "converted bag's ground truth",
      "evaluate_bag"};
  dh_vlm::tools::configureApp(app);
  rosglue::BagEvaluationOptions options;
  std::string waypoints = "model";
  bool json = false;
  app.add_option("--bag", options.recording_path,
                 "bag recorded off the pipeline (/vehicle/trajectory, optionally /v2x/guidance)")
      ->required();
  app.add_option("--truth", options.truth_path, "the converted bag it was played from (dairv2x_to_bag)")->required();
  app.add_option("--waypoints", waypoints,
                 "score the planner head's waypoints (model) or the driven ones after the "
                 "safety check and the speed limit (driven)")
      ->check(CLI::IsMember({"model", "driven"}));
  app.add_option("--tolerance", options.tolerance_s, "max time between a future step and its ground-truth objects (s)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_flag("--json", json, "one JSON line instead of the table");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *code;
  }
  options.waypoints = waypoints == "model" ? rosglue::ScoredWaypoints::kModel : rosglue::ScoredWaypoints::kDriven;
  try
  {
    const rosglue::BagEvaluation result = rosglue::evaluateBag(options);
    if (json)
    {
      std::cout << toJson(result, waypoints).dump() << "\n";
    }
    else
    {
      printReport(result, waypoints);
    }
    return 0;
  }
  catch (const std::exception& e)
  {
    std::cerr << "evaluate_bag: " << e.what() << "\n";
    return 1;
  }
}
