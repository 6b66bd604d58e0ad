// Planner head of the ego model: 10 waypoints (x, y) at 0.5 s steps (5 s) in vehicle_lidar
// (x forward, y left, metres) regressed from the planning state. As UniV2X, it regresses the
// per-step displacements d_k and accumulates them, w_k = sum_{j <= k} d_j (the ego sits at
// the origin at t = 0), which makes a small error in one step shift the rest of the path
// instead of making it jagged. The same head serves the cooperative (pass-2 state) and the
// ego-only (pass-1 state) modes.
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
struct PlannerConfig
{
  int64_t hidden = 0;      // ego LLM width He
  int64_t mlp_hidden = 0;  // 0: He
  int64_t waypoints = 10;
  double step_s = 0.5;    // time between waypoints (s); metadata for consumers
  double eps = 1e-6;      // RMSNorm epsilon
  void validate() const;  // throws dh_vlm::Error("", "planner.<field>", ...)
};

struct PlannerOutput
{
  torch::Tensor offsets;    // d [B, N, 2] (m, vehicle_lidar)
  torch::Tensor waypoints;  // w [B, N, 2] = cumsum of d over N (m, vehicle_lidar)
};

// Weights (prefix "planner."): norm.weight [He], fc1.{weight [D, He], bias [D]},
// fc2.{weight [2 N, D], bias [2 N]}.
class PlannerHead
{
public:
  PlannerHead(const PlannerConfig& config, HeadWeights& weights);

  const PlannerConfig& config() const
  {
    return config_;
  }
  // state [B, He] -> offsets and waypoints [B, N, 2]; differentiable.
  PlannerOutput forward(const torch::Tensor& state) const;

private:
  PlannerConfig config_;
  torch::Tensor norm_w_, fc1_w_, fc1_b_, fc2_w_, fc2_b_;
};

}  // namespace model
}  // namespace dh_vlm
