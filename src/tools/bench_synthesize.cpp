// bench_synthesize: generation speed of the synthetic SPD data set (both LiDARs on) in frames
// per second, printed as JSON. A benchmark, not a test: it asserts nothing.
#include "dh_vlm/sim/synthesize.h"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>

int main(int argc, char** argv)
{
  dh_vlm::sim::SynthesisOptions o;
  o.sequences = 4;
  o.frames = 50;
  o.seed = 1;
  std::string out = (std::filesystem::temp_directory_path() / "dh_vlm_bench_synthesize").string();
  for (int i = 1; i + 1 < argc; i += 2)
  {
    const std::string a = argv[i];
    if (a == "--sequences")
      o.sequences = std::atoi(argv[i + 1]);
    else if (a == "--frames")
      o.frames = std::atoi(argv[i + 1]);
    else if (a == "--out")
      out = argv[i + 1];
    else if (a == "--scenario")
      o.scenario = argv[i + 1];
    else
    {
      std::cerr << "usage: bench_synthesize [--sequences N] [--frames F] [--scenario S] [--out DIR]\n";
      return 1;
    }
  }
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
  return 0;
}
