// Dumps of forward passes as raw little-endian float32 files plus an index.json of shapes
// (the layout of test/data/golden/*): logits.f32, l_out_{i}.f32, result_norm.f32.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/qwen2_plan.h"

namespace dh_vlm
{
namespace nn
{
// Writes each tensor (fp32, flattened to [rows, cols] by its last dim) as NAME.f32 and an
// index.json {"tokens": [...], "tensors": {NAME: [rows, cols]}} into folder (created).
void writeTensorDump(const std::string& folder, const std::vector<int64_t>& tokens,
                     const std::map<std::string, torch::Tensor>& tensors);
// Reads one NAME.f32 of a dump folder with the shape from its index.json.
torch::Tensor readTensorDump(const std::string& folder, const std::string& name);

// One batch-1 forward of `tokens` with logits at every position and the residual stream
// after each layer in `layers`; returns name -> [T, *] tensors as writeTensorDump names them.
std::map<std::string, torch::Tensor> forwardForDump(const Qwen2Plan& model, const std::vector<int64_t>& tokens,
                                                    const std::vector<int64_t>& layers);

}  // namespace nn
}  // namespace dh_vlm
