// Projector of perception queries (agent or lane) into the LLM embedding space, as
// OpenDriveVLA's: RMSNorm -> Linear -> GELU -> Linear. Also the shape of IDLE's guidance
// adapter (idle.h), since both map foreign features with their own statistics into a model's
// width.
#pragma once

#include <string>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
struct QueryProjectorConfig
{
  int64_t in_dim = 0;      // query width
  int64_t hidden_dim = 0;  // width after the first Linear (0: out_dim)
  int64_t out_dim = 0;     // LLM hidden width
  double eps = 1e-6;       // RMSNorm epsilon

  int64_t hiddenDim() const
  {
    return hidden_dim > 0 ? hidden_dim : out_dim;
  }
  // Throws dh_vlm::Error("", "<name>.<field>", ...) for a non-positive width.
  void validate(const std::string& name) const;
};

// Weights (prefix "<name>."): norm.weight [in], fc1.weight [hid, in], fc1.bias [hid],
// fc2.weight [out, hid], fc2.bias [out].
class QueryProjector
{
public:
  QueryProjector(const QueryProjectorConfig& config, HeadWeights& weights, const std::string& name);

  const QueryProjectorConfig& config() const
  {
    return config_;
  }
  const std::string& name() const
  {
    return name_;
  }
  // x [..., in] (any floating dtype, computed in float32) -> [..., out] float32; differentiable.
  torch::Tensor forward(const torch::Tensor& x) const;

private:
  QueryProjectorConfig config_;
  std::string name_;
  torch::Tensor norm_w_;         // [in]
  torch::Tensor fc1_w_, fc1_b_;  // [hid, in], [hid]
  torch::Tensor fc2_w_, fc2_b_;  // [out, hid], [out]
};

}  // namespace model
}  // namespace dh_vlm
