// CPU feature detection (see cpu_features.h).
#include "dh_vlm/nn/cpu_features.h"

#include <fstream>
#include <sstream>
#include <string>

namespace dh_vlm
{
namespace nn
{
bool cpuHasAvx512()
{
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
}

bool cpuHasAvx2Fma()
{
  static const bool has = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
}

bool cpuHasBf16()
{
  // GCC 12's __builtin_cpu_supports has no avx512bf16 key; the kernel's flags do.
  static const bool has = []
  {
    if (!cpuHasAvx512())
      return false;
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line))
    {
      if (line.rfind("flags", 0) != 0)
        continue;
      std::istringstream words(line);
      std::string w;
      while (words >> w)
        if (w == "avx512_bf16")
          return true;
      return false;
    }
    return false;
  }();
  return has;
}
}  // namespace nn
}  // namespace dh_vlm
