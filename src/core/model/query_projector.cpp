// Perception-query projector (RMSNorm -> Linear -> GELU -> Linear).
#include "dh_vlm/model/query_projector.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/ops.h"
#include <torch/nn/functional.h>

namespace dh_vlm
{
namespace model
{
void QueryProjectorConfig::validate(const std::string& name) const
{
  if (in_dim <= 0)
    throw Error("", name + ".in_dim", "must be positive, got " + std::to_string(in_dim));
  if (out_dim <= 0)
    throw Error("", name + ".out_dim", "must be positive, got " + std::to_string(out_dim));
  if (hidden_dim < 0)
    throw Error("", name + ".hidden_dim", "must be >= 0 (0: out_dim), got " + std::to_string(hidden_dim));
  if (!(eps > 0))
    throw Error("", name + ".eps", "must be positive");
}

QueryProjector::QueryProjector(const QueryProjectorConfig& config, HeadWeights& weights, const std::string& name)
    : config_(config), name_(name)
{
  config_.validate(name);
  const int64_t in = config_.in_dim, hid = config_.hiddenDim(), out = config_.out_dim;
  norm_w_ = weights.declare(name + ".norm.weight", {in}, HeadInit::Ones);
  fc1_w_ = weights.declare(name + ".fc1.weight", {hid, in}, HeadInit::Normal, 0.02);
  fc1_b_ = weights.declare(name + ".fc1.bias", {hid}, HeadInit::Zeros);
  fc2_w_ = weights.declare(name + ".fc2.weight", {out, hid}, HeadInit::Normal, 0.02);
  fc2_b_ = weights.declare(name + ".fc2.bias", {out}, HeadInit::Zeros);
}

torch::Tensor QueryProjector::forward(const torch::Tensor& x) const
{
  if (!x.defined() || x.dim() < 1 || x.size(-1) != config_.in_dim || !x.is_floating_point())
    throw Error("", name_ + ": input",
                "expected a floating tensor [..., " + std::to_string(config_.in_dim) + "], got " + shapeOf(x));
  torch::Tensor h = nn::rmsNorm(x.to(torch::kFloat32), norm_w_, config_.eps);  // [..., in]
  h = torch::gelu(torch::nn::functional::linear(h, fc1_w_, fc1_b_));           // [..., hid]
  return torch::nn::functional::linear(h, fc2_w_, fc2_b_);                     // [..., out]
}

}  // namespace model
}  // namespace dh_vlm
