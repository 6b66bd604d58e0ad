// Writes the small hand-built V2X-Seq-SPD example data set (dh_vlm/data/example_sequence.h).
// Usage: write_example_spd --out DIR [--frames N] [--images] [--seed S]
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/example_sequence.h"

#include <cstdlib>
#include <iostream>
#include <string>

namespace
{
int usage(const char* argv0)
{
  std::cerr << "usage: " << argv0 << " --out DIR [--frames N] [--images] [--seed S]\n"
            << "  Writes a V2X-Seq-SPD example: one intersection, a vehicle driving through it at 10 Hz,\n"
            << "  an infrastructure LiDAR on a pole, cooperative pairs with a system_error_offset.\n";
  return 2;
}

bool parseInt(const std::string& text, long& value)
{
  char* end = nullptr;
  value = std::strtol(text.c_str(), &end, 10);
  return !text.empty() && end != nullptr && *end == '\0';
}
}  // namespace

int main(int argc, char** argv)
{
  std::string out;
  dh_vlm::data::ExampleSpdOptions options;
  for (int i = 1; i < argc; ++i)
  {
    const std::string arg = argv[i];
    long value = 0;
    if (arg == "--out" && i + 1 < argc)
      out = argv[++i];
    else if (arg == "--frames" && i + 1 < argc && parseInt(argv[i + 1], value) && value >= 1 && value <= 100000)
      options.frames = static_cast<int>(value), ++i;
    else if (arg == "--seed" && i + 1 < argc && parseInt(argv[i + 1], value) && value >= 0)
      options.seed = static_cast<unsigned>(value), ++i;
    else if (arg == "--images")
      options.with_images = true;
    else if (arg == "-h" || arg == "--help")
      return usage(argv[0]), 0;
    else
    {
      std::cerr << "write_example_spd: bad argument \"" << arg << "\"\n";
      return usage(argv[0]);
    }
  }
  if (out.empty())
    return usage(argv[0]);
  try
  {
    const std::string sequence = dh_vlm::data::writeExampleSpd(out, options);
    std::cout << "wrote V2X-Seq-SPD example to " << out << ": sequence " << sequence << ", " << options.frames
              << " vehicle frames, " << options.frames << " infrastructure frames, " << options.frames
              << " cooperative pairs, map maps/" << dh_vlm::data::kExampleMapLocation << ".json\n";
  }
  catch (const std::exception& e)
  {
    std::cerr << "write_example_spd: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
