// Process-wide settings (see runtime.h).
#include "dh_vlm/nn/runtime.h"

#include <malloc.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
namespace
{
// Inference: blocks below 256 MB stay on the heap, which is not trimmed back eagerly.
constexpr int kInferenceMmapThreshold = 256 << 20;
constexpr int kInferenceTrimThreshold = 512 << 20;
// Loading: each block of 1 MB or more gets its own mmap.
constexpr int kLoadMmapThreshold = 1 << 20;
}  // namespace

void reexecWithSingleThreadedOpenblas(char** argv)
{
  if (std::getenv("OPENBLAS_NUM_THREADS") != nullptr)
    return;
  setenv("OPENBLAS_NUM_THREADS", "1", 1);
  execv("/proc/self/exe", argv);
  // execv failed: carry on with OpenBLAS's own threads (slower, still correct).
}

std::string openblasThreadsWarning()
{
  const char* v = std::getenv("OPENBLAS_NUM_THREADS");
  if (v != nullptr && std::strcmp(v, "1") == 0)
    return "";
  return std::string("OPENBLAS_NUM_THREADS is ") + (v != nullptr ? v : "unset") +
         ": set it to 1 in the launch environment (OpenBLAS's own threads slow the engine's OpenMP kernels)";
}

void setComputeThreads(int threads)
{
  torch::set_num_threads(threads < 1 ? 1 : threads);
}

void useInferenceHeap()
{
  mallopt(M_MMAP_THRESHOLD, kInferenceMmapThreshold);
  mallopt(M_TRIM_THRESHOLD, kInferenceTrimThreshold);
}

LoadHeapScope::LoadHeapScope()
{
  mallopt(M_MMAP_THRESHOLD, kLoadMmapThreshold);
}

LoadHeapScope::~LoadHeapScope()
{
  malloc_trim(0);
  useInferenceHeap();
}

void configureToolProcess(char** argv, int threads)
{
  reexecWithSingleThreadedOpenblas(argv);
  setComputeThreads(threads);
  useInferenceHeap();
}

}  // namespace nn
}  // namespace dh_vlm
