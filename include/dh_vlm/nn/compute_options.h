// How a model's weights are stored and multiplied at inference: storage and compute dtypes,
// whether layer matrices are packed for the panel GEMM, whether kernels follow the fixed rule
// (the default: same choice, same numbers, same speed on every run) or are timed at load,
// and the one-team few-row forward. Read by the inference plan (qwen2_plan.h).
#pragma once

#include <string>

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
// Whether layer matrices are packed for the packed-panel GEMM (packed_gemm.h).
enum class Packing
{
  Rule,   // wherever the CPU and dtypes allow it (kernel_selection.h); with tune: where faster
  Never,  // row-major kernels only (comparisons)
};

// The few-row passes (decode, IDLE's second pass) in one OpenMP team instead of one
// parallel region per op (qwen2_plan.h).
enum class TeamForward
{
  Auto,    // where a layer's packed matrices hold at most kTeamMaxLayerBytes
  Always,  // wherever possible (batch 1, 1..kFewRows tokens, every layer matrix packed)
  Never,
};

struct ComputeOptions
{
  // Weight matrices (norms and biases stay fp32). kInt8: quantized per output row when the plan
  // is built, the token embedding / vocabulary head included, fp32 activations (int8_kernels.h).
  torch::ScalarType storage = torch::kFloat32;
  torch::ScalarType compute = torch::kFloat32;  // matrix-multiply precision: F32 or BF16
  // false: the documented kernel rule per CPU feature set (kernel_selection.h); true: time
  // the candidates on each weight shape at load time and keep the fastest (--tune).
  bool tune = false;
  bool allow_bf16 = true;  // false: behave as on a CPU without BF16 (tests)
  Packing packing = Packing::Rule;
  TeamForward team_forward = TeamForward::Auto;
};

// "f32" | "f16" | "bf16" | "int8" (or the long and upper-case spellings) -> scalar type; throws
// dh_vlm::Error naming `field` otherwise. int8 is a storage dtype only (the kernel selector
// rejects it as a compute dtype).
torch::ScalarType parseDtype(const std::string& name, const std::string& field);
std::string dtypeName(torch::ScalarType t);

}  // namespace nn
}  // namespace dh_vlm
