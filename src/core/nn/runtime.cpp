// Re-exec with a passive OpenMP wait policy and single-threaded OpenBLAS (see runtime.h).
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
  setenv("OPENBLAS_NUM_THREADS", "1", 0);  // only where the caller has not chosen
  execv("/proc/self/exe", argv);
  // execv failed: carry on with the default policies (slower, still correct).
}

}  // namespace nn
}  // namespace dh_vlm
