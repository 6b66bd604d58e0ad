// Compute-path selection for the decoder's linear layers: weights may be stored in
// F32/F16/BF16 and multiplied in fp32 or bf16; for each weight shape the fastest kernel is
// chosen at load time by timing the candidates on that weight, separately for one-row
// (decode), few-row (second pass) and many-row (prefill) inputs. BF16 compute falls back to fp32 where the CPU
// lacks BF16 instructions.
#pragma once

#include <map>
#include <string>
#include <tuple>

#include <torch/torch.h>

#include "dh_vlm/nn/packed_gemm.h"

namespace dh_vlm
{
namespace nn
{
enum class Kernel
{
  Linear,   // torch::linear (OpenBLAS sgemm for fp32; oneDNN inside ATen for bf16)
  Mv,       // torch::mv, one row only (a plain GEMV beats GEMM on one row)
  Onednn,   // torch::mkldnn_linear on the dense weight (oneDNN fp32/bf16 GEMM)
  Bf16Dot,  // our AVX512-BF16 dot kernel (vdpbf16ps), up to kSmallRows rows, bf16 weights
  F32Dot,   // our AVX512F dot kernel, up to kSmallRows rows, fp32 weights
};
const char* kernelName(Kernel k);

// Whether layer matrices are packed for the packed-panel GEMM (packed_gemm.h).
enum class Packing
{
  Timed,   // where timing shows it faster than the row-major kernels (needs measure)
  Always,  // wherever the CPU and dtype allow it (tests, reproducible runs)
  Never,   // row-major kernels only
};

enum class TeamForward
{
  Auto,
  Always,
  Never
};

struct ComputeOptions
{
  torch::ScalarType storage = torch::kFloat32;  // weight storage
  torch::ScalarType compute = torch::kFloat32;  // matrix-multiply precision (F32 or BF16)
  bool measure = true;                          // time candidates; otherwise Linear everywhere
  int threads = 2;                              // torch intra-op threads
  bool allow_bf16 = true;                       // false: behave as on a CPU without BF16
  Packing packing = Packing::Timed;
  // Few-row passes (up to Qwen2Model::kTeamRows tokens, batch 1, every layer matrix packed)
  // in one thread team instead of one parallel region per op. Auto: where a layer's packed
  // matrices hold at most 32 MiB, i.e. where the per-region overhead it saves is large
  // against the time to stream one matrix: 0.5B bf16 (30 MB per layer) measured 1.5-2 ms
  // faster per second pass (19.5-19.8 vs 21.0-21.7 ms, alternating runs in one process);
  // 0.5B f32 (60 MB) no faster there and 3-5 ms slower inside bench_llm; 7B bf16 (466 MB)
  // 450 vs 358 ms in one pair of bench_llm runs.
  TeamForward team_forward = TeamForward::Auto;
};
// "f32" | "f16" | "bf16" -> scalar type; throws naming the field otherwise.
torch::ScalarType parseDtype(const std::string& name, const std::string& field);
std::string dtypeName(torch::ScalarType t);
// True when the CPU reports AVX512-BF16 or AMX-BF16 (/proc/cpuinfo flags).
bool cpuHasBf16();

struct KernelChoice
{
  torch::ScalarType compute = torch::kFloat32;
  Kernel decode = Kernel::Linear;   // one input row
  Kernel small = Kernel::Linear;    // 2..kSmallRows rows (a second pass, a short segment)
  Kernel prefill = Kernel::Linear;  // more rows
  double decode_gflops = 0.0;
  double small_gflops = 0.0;
  double prefill_gflops = 0.0;
  // The packed-panel GEMM replaces the row-major weight in memory, so it is all or nothing
  // for a matrix: chosen when its speed-up over the best row-major kernel, geometric mean
  // over the three row counts, is above 1. The row-major choices above stay for unpacking.
  bool packed = false;
  double packed_gflops[3] = {0.0, 0.0, 0.0};  // decode, small, prefill (0: not timed)
  static constexpr int64_t kSmallRows = 32;
};

// One linear map y = x W^T (+ b). W is [out, in] in storage dtype; b is fp32.
// With grad mode on, it is plain torch::linear (trainable); otherwise the chosen kernel, or
// the packed-panel GEMM on `packed` where that is given and packed (inference only).
torch::Tensor applyLinear(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          const KernelChoice& choice, const PackedMatrix* packed = nullptr);

// Chooses kernels per (out, in) shape, caching the result so that equal shapes are timed once.
class KernelSelector
{
public:
  explicit KernelSelector(const ComputeOptions& options);
  // vocabulary_head: the (tied) vocabulary projection, timed on 8 rows (prompts ask for the
  // logits of a few rows) and never packed (it shares its storage with the embedding).
  KernelChoice choose(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head = false);
  // One line per timed shape, for logs and the benchmark.
  std::string report() const;
  const ComputeOptions& options() const
  {
    return options_;
  }

private:
  ComputeOptions options_;
  torch::ScalarType compute_;
  std::map<std::tuple<int64_t, int64_t>, KernelChoice> cache_;
};

}  // namespace nn
}  // namespace dh_vlm
