// Re-exec with single-threaded OpenBLAS (see runtime.h).
#include "dh_vlm/nn/runtime.h"

#include <unistd.h>

#include <cstdlib>

namespace dh_vlm
{
namespace nn
{
void configureCpuThreads(char** argv)
{
  if (std::getenv("OPENBLAS_NUM_THREADS") != nullptr)
    return;
  setenv("OPENBLAS_NUM_THREADS", "1", 1);
  execv("/proc/self/exe", argv);
  // execv failed: carry on with OpenBLAS's own threads (slower, still correct).
}
}  // namespace nn
}  // namespace dh_vlm
