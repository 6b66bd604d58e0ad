// IDLE: vehicle latent MLP, guidance adapter and multi-head cross-attention (paper eq. 6-8).
#include "dh_vlm/model/idle.h"

#include <cmath>
#include <limits>

#include <torch/nn/functional.h>
#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace F = torch::nn::functional;

const char* integrationKindName(IntegrationKind kind)
{
  return kind == IntegrationKind::kMlp ? "mlp" : "idle";
}

IntegrationKind parseIntegrationKind(const std::string& name)
{
  if (name == "idle")
    return IntegrationKind::kIdle;
  if (name == "mlp")
    return IntegrationKind::kMlp;
  throw Error("", "integration", "unknown kind '" + name + "' (idle or mlp)");
}

void IdleConfig::validate() const
{
  if (ego_hidden <= 0)
    throw Error("", "idle.ego_hidden", "must be positive, got " + std::to_string(ego_hidden));
  if (infra_hidden <= 0)
    throw Error("", "idle.infra_hidden", "must be positive, got " + std::to_string(infra_hidden));
  if (num_heads <= 0 || ego_hidden % num_heads != 0)
    throw Error("", "idle.num_heads",
                std::to_string(num_heads) + " heads do not divide the ego width " + std::to_string(ego_hidden));
  if (mlp_hidden < 0)
    throw Error("", "idle.mlp_hidden", "must be >= 0 (0: ego width), got " + std::to_string(mlp_hidden));
  if (!(eps > 0))
    throw Error("", "idle.eps", "must be positive");
}

namespace
{
QueryProjectorConfig adapterConfig(const IdleConfig& c)
{
  c.validate();
  QueryProjectorConfig a;
  a.in_dim = c.infra_hidden;
  a.hidden_dim = c.mlp_hidden > 0 ? c.mlp_hidden : c.ego_hidden;
  a.out_dim = c.ego_hidden;
  a.eps = c.eps;
  return a;
}
}  // namespace

Idle::Idle(const IdleConfig& config, HeadWeights& weights) : config_(config)
{
  config_.validate();
  const int64_t he = config_.ego_hidden, d = config_.mlp_hidden > 0 ? config_.mlp_hidden : he;
  if (config_.kind == IntegrationKind::kMlp)
  {
    mlp_fc1_w_ = weights.declare("idle.mlp.fc1.weight", {d, he + config_.infra_hidden});
    mlp_fc1_b_ = weights.declare("idle.mlp.fc1.bias", {d}, HeadInit::Zeros);
    mlp_fc2_w_ = weights.declare("idle.mlp.fc2.weight", {he, d}, HeadInit::Zeros);
    mlp_fc2_b_ = weights.declare("idle.mlp.fc2.bias", {he}, HeadInit::Zeros);
    return;
  }
  // Declaration order as before the variants (the adapter first): fresh weights are seeded by
  // declaration order.
  adapter_ = std::make_shared<const QueryProjector>(adapterConfig(config_), weights, "idle.adapter");
  veh_fc1_w_ = weights.declare("idle.veh_mlp.fc1.weight", {d, he});
  veh_fc1_b_ = weights.declare("idle.veh_mlp.fc1.bias", {d}, HeadInit::Zeros);
  veh_fc2_w_ = weights.declare("idle.veh_mlp.fc2.weight", {he, d});
  veh_fc2_b_ = weights.declare("idle.veh_mlp.fc2.bias", {he}, HeadInit::Zeros);
  q_w_ = weights.declare("idle.attn.q.weight", {he, he});
  q_b_ = weights.declare("idle.attn.q.bias", {he}, HeadInit::Zeros);
  k_w_ = weights.declare("idle.attn.k.weight", {he, he});
  k_b_ = weights.declare("idle.attn.k.bias", {he}, HeadInit::Zeros);
  v_w_ = weights.declare("idle.attn.v.weight", {he, he});
  v_b_ = weights.declare("idle.attn.v.bias", {he}, HeadInit::Zeros);
  o_w_ = weights.declare("idle.attn.o.weight", {he, he});
  o_b_ = weights.declare("idle.attn.o.bias", {he}, HeadInit::Zeros);
}

torch::Tensor Idle::vehicleLatent(const torch::Tensor& states) const
{
  const torch::Tensor x = checkShape(states, "idle", "states", {-1, -1, config_.ego_hidden});
  return F::linear(torch::gelu(F::linear(x, veh_fc1_w_, veh_fc1_b_)), veh_fc2_w_, veh_fc2_b_);  // [B, P, He]
}

torch::Tensor Idle::adapt(const torch::Tensor& z_inf) const
{
  if (!adapter_)
    throw Error("", "idle", "the MLP integration (w/o IDLE) has no guidance adapter");
  return adapter_->forward(checkShape(z_inf, "idle", "z_inf", {-1, -1, config_.infra_hidden}));  // [B, M, He]
}

torch::Tensor Idle::crossAttention(const torch::Tensor& queries, const torch::Tensor& keys,
                                   const torch::Tensor& key_valid, torch::Tensor* attention) const
{
  const int64_t he = config_.ego_hidden, nh = config_.num_heads, hd = he / nh;
  const torch::Tensor qx = checkShape(queries, "idle", "queries", {-1, -1, he});
  const torch::Tensor kx = checkShape(keys, "idle", "keys", {queries.size(0), -1, he});
  const int64_t b = queries.size(0), p = queries.size(1), m = keys.size(1);
  torch::Tensor valid = key_valid;
  checkMask(valid, "idle", "guidance_valid", b, m);
  if (!valid.defined())
    valid = torch::ones({b, m}, torch::kBool);
  const torch::Tensor any = valid.any(1);  // [B]: samples with guidance
  // Samples without any key get a uniform (finite) softmax that is then zeroed, not NaN.
  const torch::Tensor usable = valid.logical_or(any.logical_not().unsqueeze(1));  // [B, M]

  const torch::Tensor q = F::linear(qx, q_w_, q_b_).view({b, p, nh, hd}).transpose(1, 2);             // [B, nh, P, hd]
  const torch::Tensor k = F::linear(kx, k_w_, k_b_).view({b, m, nh, hd}).transpose(1, 2);             // [B, nh, M, hd]
  const torch::Tensor v = F::linear(kx, v_w_, v_b_).view({b, m, nh, hd}).transpose(1, 2);             // [B, nh, M, hd]
  torch::Tensor scores = torch::matmul(q, k.transpose(-1, -2)) / std::sqrt(static_cast<double>(hd));  // [B, nh, P, M]
  scores = scores.masked_fill(usable.logical_not().view({b, 1, 1, m}), -std::numeric_limits<float>::infinity());
  const torch::Tensor has = any.to(torch::kFloat32);
  const torch::Tensor attn = torch::softmax(scores, -1) * has.view({b, 1, 1, 1});  // [B, nh, P, M]
  if (attention)
    *attention = attn;
  const torch::Tensor ctx = torch::matmul(attn, v).transpose(1, 2).reshape({b, p, he});  // [B, P, He]
  return F::linear(ctx, o_w_, o_b_) * has.view({b, 1, 1});                               // [B, P, He]
}

IdleOutput Idle::forward(const torch::Tensor& states, const torch::Tensor& z_inf,
                         const torch::Tensor& guidance_valid) const
{
  if (config_.kind == IntegrationKind::kMlp)
    return mlpForward(states, z_inf, guidance_valid);
  IdleOutput out;
  out.z_veh = vehicleLatent(states);  // [B, P, He]
  out.guidance = adapt(z_inf);        // [B, M, He]
  if (z_inf.size(0) != states.size(0))
    throw Error("", "idle: z_inf",
                "batch " + std::to_string(z_inf.size(0)) + ", states have " + std::to_string(states.size(0)));
  out.refined = out.z_veh + crossAttention(out.z_veh, out.guidance, guidance_valid, &out.attention);
  return out;
}

IdleOutput Idle::mlpForward(const torch::Tensor& states, const torch::Tensor& z_inf,
                            const torch::Tensor& guidance_valid) const
{
  const torch::Tensor s = checkShape(states, "idle", "states", {-1, -1, config_.ego_hidden});
  const torch::Tensor g = checkShape(z_inf, "idle", "z_inf", {states.size(0), -1, config_.infra_hidden});
  const int64_t b = s.size(0), p = s.size(1), m = g.size(1);
  torch::Tensor valid = guidance_valid;
  checkMask(valid, "idle", "guidance_valid", b, m);
  if (!valid.defined())
    valid = torch::ones({b, m}, torch::kBool);
  const torch::Tensor w = valid.to(torch::kFloat32);                   // [B, M]
  const torch::Tensor has = valid.any(1).to(torch::kFloat32);          // [B]
  const torch::Tensor count = w.sum(1, true).clamp_min(1.0);           // [B, 1]
  const torch::Tensor gz = torch::where(valid.unsqueeze(-1), g, 0.0);  // [B, M, Hi]: masked rows cannot leak
  const torch::Tensor mean = gz.sum(1) / count;                        // [B, Hi]
  const torch::Tensor x =
      torch::cat({s, mean.unsqueeze(1).expand({b, p, config_.infra_hidden})}, -1);  // [B, P, He + Hi]
  const torch::Tensor delta = F::linear(torch::gelu(F::linear(x, mlp_fc1_w_, mlp_fc1_b_)), mlp_fc2_w_, mlp_fc2_b_);
  IdleOutput out;
  out.z_veh = s;
  out.refined = s + delta * has.view({b, 1, 1});  // [B, P, He]
  return out;
}

}  // namespace model
}  // namespace dh_vlm
