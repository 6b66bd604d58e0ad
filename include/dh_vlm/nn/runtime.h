// Process-wide settings for the engine's CPU kernels, in one place that tools and nodelets
// call explicitly (the nn library itself changes no process-wide setting):
//   - OpenBLAS single-threaded: our kernels and libtorch's element-wise ops run on OpenMP
//     threads, and OpenBLAS's own pool (which only reads OPENBLAS_NUM_THREADS when it loads)
//     took the cores they need; a tool re-executes itself with it set, a nodelet process sets
//     it in its launch environment (warnOpenblasThreads tells it when it did not);
//   - torch's intra-op thread count;
//   - glibc heap thresholds: while a model loads, matrix-sized blocks come from their own
//     mmap and go back to the system when freed (the freed row-major copies were not reused
//     by the packed ones: peak RSS 1 GB higher for 0.5B f32); for inference, MB-sized
//     activations stay on the heap (a fresh mmap per activation paid page faults in every
//     pass).
// OMP_WAIT_POLICY and OPENBLAS_CORETYPE are left alone. Measurements: docs/benchmarks.md.
#pragma once

#include <string>

namespace dh_vlm
{
namespace nn
{
// Sets OPENBLAS_NUM_THREADS=1 and re-executes the program (argv unchanged) when it is unset;
// returns only without a re-exec (set already, or exec failed).
void reexecWithSingleThreadedOpenblas(char** argv);
// Empty when OPENBLAS_NUM_THREADS=1 holds; otherwise a warning text for the log.
std::string openblasThreadsWarning();
// torch intra-op threads (OpenMP) for this process.
void setComputeThreads(int threads);
// Heap thresholds for the inference phase (call once at start-up).
void useInferenceHeap();

// While alive, the load-phase heap thresholds; on destruction, trims the heap and returns to
// the inference thresholds. Wrap model loading and plan building in one.
class LoadHeapScope
{
public:
  LoadHeapScope();
  ~LoadHeapScope();
  LoadHeapScope(const LoadHeapScope&) = delete;
  LoadHeapScope& operator=(const LoadHeapScope&) = delete;
};

// What a command-line tool does first: reexecWithSingleThreadedOpenblas, setComputeThreads,
// useInferenceHeap.
void configureToolProcess(char** argv, int threads);

}  // namespace nn
}  // namespace dh_vlm
