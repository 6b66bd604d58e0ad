// Process-level settings for the engine's CPU kernels.
#pragma once

namespace dh_vlm
{
namespace nn
{
// libtorch runs element-wise ops and oneDNN on OpenMP threads, while fp32 GEMMs run on
// OpenBLAS's own threads. With libgomp's default (active) wait policy, idle OpenMP workers
// spin and take the cores OpenBLAS needs: on 2 cores that made prefill ~4x slower. The wait
// policy is read once when libgomp loads, so a tool that finds OMP_WAIT_POLICY unset sets it
// to PASSIVE and re-executes itself (argv unchanged). It also sets OPENBLAS_NUM_THREADS=1
// unless given: OpenBLAS's idle worker yield-spins (a third of all samples in a perf profile
// of prefill) and competes with the OpenMP threads; with it off, the load-time kernel timing
// moves fp32 GEMMs to oneDNN, which runs on the OpenMP threads (measured: prefill +10 %,
// decode +20 % on the 0.5B shape). OPENBLAS_CORETYPE is left alone.
// Returns only if no re-exec happened.
void ensurePassiveOpenMp(char** argv);

}  // namespace nn
}  // namespace dh_vlm
