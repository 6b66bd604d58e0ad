// Re-exec with a passive OpenMP wait policy (see runtime.h).
#include "dh_vlm/nn/runtime.h"

#include <unistd.h>

#include <cstdlib>

namespace dh_vlm
{
namespace nn
{
void ensurePassiveOpenMp(char** argv)
{
  if (std::getenv("OMP_WAIT_POLICY") != nullptr)
    return;
  setenv("OMP_WAIT_POLICY", "PASSIVE", 1);
  execv("/proc/self/exe", argv);
  // execv failed: carry on with the active policy (slower, still correct).
}

}  // namespace nn
}  // namespace dh_vlm
