// bench_synthesize: generation speed of the synthetic SPD data set (both LiDARs on) in frames
// per second, printed as JSON. A benchmark, not a test: it asserts nothing.
#include "cli.h"
#include "dh_vlm/sim/synthesize.h"

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  using dh_vlm::tools::integerIn;
  dh_vlm::sim::SynthesisOptions o;
  o.sequences = 4;
  o.frames = 50;
  o.seed = 1;
  std::string out = (std::filesystem::temp_directory_path() / "dh_vlm_bench_synthesize").string();
  CLI::App app{
      "Generates the synthetic SPD data set twice (LiDARs on two threads, then on one) and prints "
      "frames per second as JSON. The output folder is removed before and after each run.",
      "bench_synthesize"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--sequences", o.sequences, "number of sequences, at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--frames", o.frames, "vehicle frames per sequence, at least 1")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--scenario", o.scenario, "scenario family")
      ->check(CLI::IsMember(dh_vlm::sim::scenarioChoices()))
      ->capture_default_str();
  app.add_option("--out", out, "scratch folder (removed)")->capture_default_str();
  bool no_clutter = false;
  app.add_flag("--no-clutter", no_clutter, "without street clutter (the generator before clutter, for comparison)");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }

  o.clutter.enabled = !no_clutter;
  try
  {
    std::filesystem::remove_all(out);
    o.out_dir = out;
    o.threads = true;
    const auto threaded = dh_vlm::sim::synthesizeSpd(o);
    std::filesystem::remove_all(out);
    o.threads = false;
    const auto single = dh_vlm::sim::synthesizeSpd(o);
    std::filesystem::remove_all(out);
    std::printf(
        "{\"frames\": %d, \"frames_per_second_two_threads\": %.2f, \"frames_per_second_one_thread\": %.2f, "
        "\"agents_per_frame\": %.2f, \"cooperation_value\": %.4f}\n",
        threaded.frames, threaded.frames_per_second, single.frames_per_second, threaded.agents_per_frame,
        threaded.cooperation_value);
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_synthesize: "
              << dh_vlm::tools::flagMessage(e, {{"output folder", "--out"},
                                                {"sequences", "--sequences"},
                                                {"frames", "--frames"},
                                                {"scenario family", "--scenario"}})
              << std::endl;
    return 1;
  }
  return 0;
}
