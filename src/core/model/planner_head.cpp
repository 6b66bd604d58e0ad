// Planner head: offsets regressed from the planning state, accumulated into waypoints.
#include "dh_vlm/model/planner_head.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/ops.h"
#include <torch/nn/functional.h>

namespace dh_vlm
{
namespace model
{
namespace F = torch::nn::functional;

void PlannerConfig::validate() const
{
  if (hidden <= 0)
    throw Error("", "planner.hidden", "must be positive, got " + std::to_string(hidden));
  if (mlp_hidden < 0)
    throw Error("", "planner.mlp_hidden", "must be >= 0 (0: hidden), got " + std::to_string(mlp_hidden));
  if (waypoints <= 0)
    throw Error("", "planner.waypoints", "must be positive, got " + std::to_string(waypoints));
  if (!(step_s > 0))
    throw Error("", "planner.step_s", "must be positive");
  if (!(eps > 0))
    throw Error("", "planner.eps", "must be positive");
}

PlannerHead::PlannerHead(const PlannerConfig& config, HeadWeights& weights) : config_(config)
{
  config_.validate();
  const int64_t h = config_.hidden, d = config_.mlp_hidden > 0 ? config_.mlp_hidden : h;
  norm_w_ = weights.declare("planner.norm.weight", {h}, HeadInit::Ones);
  fc1_w_ = weights.declare("planner.fc1.weight", {d, h});
  fc1_b_ = weights.declare("planner.fc1.bias", {d}, HeadInit::Zeros);
  fc2_w_ = weights.declare("planner.fc2.weight", {2 * config_.waypoints, d});
  fc2_b_ = weights.declare("planner.fc2.bias", {2 * config_.waypoints}, HeadInit::Zeros);
}

PlannerOutput PlannerHead::forward(const torch::Tensor& state) const
{
  const torch::Tensor x = checkShape(state, "planner", "state", {-1, config_.hidden});
  const torch::Tensor h = torch::gelu(F::linear(nn::rmsNorm(x, norm_w_, config_.eps), fc1_w_, fc1_b_));  // [B, D]
  PlannerOutput out;
  out.offsets = F::linear(h, fc2_w_, fc2_b_).view({state.size(0), config_.waypoints, 2});  // [B, N, 2]
  out.waypoints = out.offsets.cumsum(1);                                                   // [B, N, 2]
  return out;
}

}  // namespace model
}  // namespace dh_vlm
