// Process-level settings for the engine's CPU kernels.
#pragma once

namespace dh_vlm
{
namespace nn
{
// Our kernels and libtorch's element-wise ops run on OpenMP threads; OpenBLAS (attention
// products) would start its own pool, whose idle workers yield-spin and take the cores the
// OpenMP threads need (on 2 cores, a third of all samples in a perf profile of prefill). The
// pool size is read once when OpenBLAS loads, so a tool that finds OPENBLAS_NUM_THREADS
// unset sets it to 1 and re-executes itself (argv unchanged); OpenBLAS then runs inside the
// calling thread. OMP_WAIT_POLICY is left at libgomp's default (spin briefly, then sleep):
// with OpenBLAS single-threaded nothing competes with the spinning, and PASSIVE, which we
// used before, paid a futex wake-up per parallel region (0.5B second pass: 33-41 ms
// PASSIVE against 26-28 ms default, same machine, alternating runs). A nodelet process
// should set OPENBLAS_NUM_THREADS=1 in its launch environment. OPENBLAS_CORETYPE is left
// alone. Returns only if no re-exec happened.
void configureCpuThreads(char** argv);
}  // namespace nn
}  // namespace dh_vlm
