// Infrastructure-Driven Latent Evolution (paper §3.3, eq. 6-8) on the vehicle:
//   z_veh = MLP(pass-1 states at a few positions)                 (eq. 8, right)
//   z_bar = Adapter(z_inf), RMSNorm -> Linear -> GELU -> Linear    (eq. 7)
//   z~    = z_veh + MultiHeadCrossAttn(q = z_veh, k = v = z_bar)  (eq. 8, left, with a residual)
// The refined latent z~ [B, P, He] is what pass 2 takes as input embeddings (eq. 9). With
// M = 1 guidance vector the softmax over keys is 1, so the cross-attention reduces to
// W_o W_v z_bar + b: the query only matters for M > 1 (as in the paper's M = 1).
//
// The ablation "w/o IDLE" (paper Table 6) is kind kMlp: z~ = s + MLP([s, g]) for each pass-1
// state s [He] with g [Hi] the mean of the valid guidance vectors (a sample without guidance
// keeps s). The MLP's output layer starts at zero, so that the path starts as ego-only, as the
// cooperative residuals of ego_model.h do.
#pragma once

#include <memory>
#include <string>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"
#include "dh_vlm/model/query_projector.h"

namespace dh_vlm
{
namespace model
{
enum class IntegrationKind
{
  kIdle,  // vehicle latent MLP + adapter + cross-attention (eq. 6-8)
  kMlp,   // "w/o IDLE": MLP on [pass-1 state, guidance] added to the state
};
const char* integrationKindName(IntegrationKind kind);          // "idle", "mlp"
IntegrationKind parseIntegrationKind(const std::string& name);  // throws Error("", "integration", ...)

struct IdleConfig
{
  IntegrationKind kind = IntegrationKind::kIdle;
  int64_t ego_hidden = 0;    // He, the ego LLM width
  int64_t infra_hidden = 0;  // Hi, the width of z_inf
  int64_t num_heads = 8;     // cross-attention heads (He % num_heads == 0)
  int64_t mlp_hidden = 0;    // hidden width of the z_veh MLP and the adapter (0: He)
  double eps = 1e-6;         // RMSNorm epsilon of the adapter
  void validate() const;     // throws dh_vlm::Error("", "idle.<field>", ...)
};

struct IdleOutput
{
  torch::Tensor refined;    // z~ [B, P, He]
  torch::Tensor z_veh;      // [B, P, He] (kMlp: the pass-1 states)
  torch::Tensor guidance;   // z_bar [B, M, He] (kMlp: undefined)
  torch::Tensor attention;  // [B, heads, P, M] (zero rows where a sample has no guidance; kMlp: undefined)
};

// Weights (prefix "idle."): veh_mlp.fc1.{weight [D, He], bias [D]}, veh_mlp.fc2.{weight
// [He, D], bias [He]}; adapter.* (a QueryProjector Hi -> D -> He); attn.{q,k,v,o}.{weight
// [He, He], bias [He]}. kMlp: idle.mlp.fc1.{weight [D, He + Hi], bias [D]}, idle.mlp.fc2.{weight
// [He, D] (zeros), bias [He]} alone.
class Idle
{
public:
  Idle(const IdleConfig& config, HeadWeights& weights);

  const IdleConfig& config() const
  {
    return config_;
  }
  // z_veh = fc2(GELU(fc1(states))): states [B, P, He] -> [B, P, He].
  torch::Tensor vehicleLatent(const torch::Tensor& states) const;
  // z_bar = Adapter(z_inf): [B, M, Hi] -> [B, M, He].
  torch::Tensor adapt(const torch::Tensor& z_inf) const;
  // Multi-head cross-attention of queries [B, P, He] over keys/values [B, M, He], key mask
  // [B, M] bool (undefined: all valid). A row whose keys are all masked attends to nothing:
  // its output is zero (not the output bias), so the residual leaves z_veh unchanged.
  torch::Tensor crossAttention(const torch::Tensor& queries, const torch::Tensor& keys, const torch::Tensor& key_valid,
                               torch::Tensor* attention = nullptr) const;

  // states [B, P, He] (pass-1 states at the chosen positions), z_inf [B, M, Hi],
  // guidance_valid [B, M] bool (undefined: all valid; a sample without guidance keeps z_veh).
  IdleOutput forward(const torch::Tensor& states, const torch::Tensor& z_inf,
                     const torch::Tensor& guidance_valid = {}) const;

private:
  IdleOutput mlpForward(const torch::Tensor& states, const torch::Tensor& z_inf,
                        const torch::Tensor& guidance_valid) const;

  IdleConfig config_;
  torch::Tensor veh_fc1_w_, veh_fc1_b_, veh_fc2_w_, veh_fc2_b_;
  std::shared_ptr<const QueryProjector> adapter_;                // kIdle (shared: Idle stays copyable)
  torch::Tensor q_w_, q_b_, k_w_, k_b_, v_w_, v_b_, o_w_, o_b_;  // [He, He], [He]
  torch::Tensor mlp_fc1_w_, mlp_fc1_b_, mlp_fc2_w_, mlp_fc2_b_;  // [D, He + Hi], [D], [He, D], [He] (kMlp)
};

}  // namespace model
}  // namespace dh_vlm
