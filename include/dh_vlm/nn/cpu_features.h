// The x86 instruction-set features our kernels are compiled for, read once per process, so
// that every dispatch decision (kernel rule, packing, tests that skip) asks the same question.
#pragma once

namespace dh_vlm
{
namespace nn
{
// AVX-512F: the packed-panel GEMM (fp32, and bf16 panels widened to fp32), the few-row
// fp32 kernels, the fused attention.
bool cpuHasAvx512();
// AVX512-BF16 (vdpbf16ps) on top of AVX-512F: bf16 compute. /proc/cpuinfo's avx512_bf16.
bool cpuHasBf16();
// AVX2 + FMA: the fp32 few-row kernel of hosts without AVX-512 (fewRowGemmF32Avx2).
bool cpuHasAvx2Fma();
}  // namespace nn
}  // namespace dh_vlm
