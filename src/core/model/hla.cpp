// Hierarchical Latent Aggregation (paper eq. 2-3).
#include "dh_vlm/model/hla.h"

#include <limits>

#include <torch/nn/functional.h>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
const char* latentKindName(LatentKind kind)
{
  return kind == LatentKind::kMlp ? "mlp" : "hla";
}

LatentKind parseLatentKind(const std::string& name)
{
  if (name == "hla")
    return LatentKind::kHla;
  if (name == "mlp")
    return LatentKind::kMlp;
  throw Error("", "latent", "unknown kind '" + name + "' (hla or mlp)");
}

void HlaConfig::validate(int64_t num_layers) const
{
  if (mlp_hidden < 0)
    throw Error("", "hla.mlp_hidden", "must be >= 0 (0: the LLM width), got " + std::to_string(mlp_hidden));
  if (kind == LatentKind::kMlp && layers.size() != 1)
    throw Error("", "hla.layers", "the MLP latent (w/o HLA) reads one layer, got " + std::to_string(layers.size()));
  if (hidden <= 0)
    throw Error("", "hla.hidden", "must be positive, got " + std::to_string(hidden));
  if (num_latents <= 0)
    throw Error("", "hla.num_latents", "must be positive, got " + std::to_string(num_latents));
  if (layers.empty())
    throw Error("", "hla.layers", "the layer set S is empty");
  for (size_t i = 0; i < layers.size(); ++i)
  {
    if (layers[i] < 0 || (num_layers > 0 && layers[i] >= num_layers))
      throw Error("", "hla.layers",
                  "layer " + std::to_string(layers[i]) + " outside 0.." + std::to_string(num_layers - 1));
    if (i > 0 && layers[i] <= layers[i - 1])
      throw Error("", "hla.layers",
                  "layers must be strictly increasing (" + std::to_string(layers[i - 1]) + " then " +
                      std::to_string(layers[i]) + ")");
  }
}

Hla::Hla(const HlaConfig& config, HeadWeights& weights) : config_(config)
{
  config_.validate();
  if (config_.kind == LatentKind::kMlp)
  {
    const int64_t h = config_.hidden, d = config_.mlp_hidden > 0 ? config_.mlp_hidden : h,
                  out = config_.num_latents * h;
    fc1_w_ = weights.declare("hla.mlp.fc1.weight", {d, h});
    fc1_b_ = weights.declare("hla.mlp.fc1.bias", {d}, HeadInit::Zeros);
    fc2_w_ = weights.declare("hla.mlp.fc2.weight", {out, d});
    fc2_b_ = weights.declare("hla.mlp.fc2.bias", {out}, HeadInit::Zeros);
    return;
  }
  // M > 1 queries that start equal pool the same vector, get the same gradient and stay equal:
  // they start as small distinct draws instead (scores ~ 0, so still close to the mean).
  queries_ = weights.declare("hla.queries", {config_.num_latents, config_.hidden},
                             config_.num_latents > 1 ? HeadInit::Normal : HeadInit::Zeros);
  layer_logits_ = weights.declare("hla.layer_logits", {static_cast<int64_t>(config_.layers.size())}, HeadInit::Zeros);
}

torch::Tensor Hla::alpha() const
{
  if (config_.kind == LatentKind::kMlp)
    return torch::ones({1});
  return torch::softmax(layer_logits_, 0);
}

const torch::Tensor& Hla::mlpWeight(const std::string& name) const
{
  if (config_.kind == LatentKind::kMlp)
  {
    if (name == "hla.mlp.fc1.weight")
      return fc1_w_;
    if (name == "hla.mlp.fc1.bias")
      return fc1_b_;
    if (name == "hla.mlp.fc2.weight")
      return fc2_w_;
    if (name == "hla.mlp.fc2.bias")
      return fc2_b_;
  }
  throw Error("", "hla: " + name, "not a weight of this latent module");
}

HlaOutput Hla::mlpPool(const torch::Tensor& final_states, const torch::Tensor& valid) const
{
  namespace F = torch::nn::functional;
  const int64_t b = final_states.size(0), t = final_states.size(1);
  const torch::Tensor w = valid.to(torch::kFloat32);                             // [B, T]
  const torch::Tensor beta = w / w.sum(1, true);                                 // [B, T] (rows have a valid token)
  const torch::Tensor h = torch::where(valid.unsqueeze(-1), final_states, 0.0);  // [B, T, H]: NaN padding cannot leak
  const torch::Tensor pooled = torch::matmul(beta.unsqueeze(1), h).squeeze(1);   // [B, H]
  const torch::Tensor z = F::linear(torch::gelu(F::linear(pooled, fc1_w_, fc1_b_)), fc2_w_, fc2_b_);  // [B, M * H]
  return {z.view({b, config_.num_latents, config_.hidden}), alpha(),
          beta.view({b, 1, 1, t}).expand({b, 1, config_.num_latents, t}).contiguous()};  // beta [B, 1, M, T]
}

namespace
{
// layer_states: |S| tensors [B, T, H]; valid [B, T] bool (defined).
HlaOutput pool(const std::vector<torch::Tensor>& layer_states, const torch::Tensor& valid, const torch::Tensor& queries,
               const torch::Tensor& alpha)
{
  const auto keep = valid.unsqueeze(-1);       // [B, T, 1]
  const auto score_mask = valid.unsqueeze(1);  // [B, 1, T]
  const bool padded = !valid.all().item<bool>();
  std::vector<torch::Tensor> betas;
  torch::Tensor z;
  for (size_t s = 0; s < layer_states.size(); ++s)
  {
    // Padding is zeroed before anything reads it, so that even NaN there cannot leak through
    // 0 * NaN into the pooled vector or its gradient (no copy without padding).
    const torch::Tensor h = padded ? torch::where(keep, layer_states[s], 0.0) : layer_states[s];  // [B, T, H]
    torch::Tensor scores = torch::matmul(queries, h.transpose(1, 2));  // [M, H] x [B, H, T] -> [B, M, T]
    if (padded)
      scores = scores.masked_fill(score_mask.logical_not(), -std::numeric_limits<float>::infinity());
    const torch::Tensor beta = torch::softmax(scores, -1);  // [B, M, T]
    const torch::Tensor pooled = torch::matmul(beta, h);    // [B, M, H]
    z = s == 0 ? alpha[0] * pooled : z + alpha[static_cast<int64_t>(s)] * pooled;
    betas.push_back(beta);
  }
  return {z, alpha, torch::stack(betas, 1)};  // beta [B, |S|, M, T]
}
}  // namespace

HlaOutput Hla::forward(const torch::Tensor& states, const torch::Tensor& valid) const
{
  const int64_t n_layers = static_cast<int64_t>(config_.layers.size());
  const torch::Tensor st = checkShape(states, "hla", "states", {-1, n_layers, -1, config_.hidden});
  std::vector<torch::Tensor> layer_states = st.unbind(1);
  torch::Tensor v = valid;
  checkMask(v, "hla", "valid", states.size(0), states.size(2));
  if (!v.defined())
    v = torch::ones({states.size(0), states.size(2)}, torch::kBool);
  if (states.size(2) == 0 || !v.any(1).all().item<bool>())
    throw Error("", "hla: valid", "a batch row has no valid token to pool");
  if (config_.kind == LatentKind::kMlp)
    return mlpPool(layer_states.front(), v);
  return pool(layer_states, v, queries_, alpha());
}

HlaOutput Hla::forward(const std::map<int64_t, torch::Tensor>& taps, const torch::Tensor& valid) const
{
  std::vector<torch::Tensor> layer_states;
  for (int64_t layer : config_.layers)
  {
    auto it = taps.find(layer);
    if (it == taps.end())
      throw Error("", "hla: taps", "layer " + std::to_string(layer) + " of the layer set was not tapped");
    torch::Tensor tap =
        checkShape(it->second, "hla", "tap of layer " + std::to_string(layer), {-1, -1, config_.hidden});
    if (!layer_states.empty() && it->second.sizes() != layer_states.front().sizes())
      throw Error("", "hla: taps",
                  "tap of layer " + std::to_string(layer) + " has shape " + shapeOf(it->second) + ", the first one " +
                      shapeOf(layer_states.front()));
    layer_states.push_back(tap);
  }
  const int64_t b = layer_states.front().size(0), t = layer_states.front().size(1);
  torch::Tensor v = valid;
  checkMask(v, "hla", "valid", b, t);
  if (!v.defined())
    v = torch::ones({b, t}, torch::kBool);
  if (t == 0 || !v.any(1).all().item<bool>())
    throw Error("", "hla: valid", "a batch row has no valid token to pool");
  if (config_.kind == LatentKind::kMlp)
    return mlpPool(layer_states.front(), v);
  return pool(layer_states, v, queries_, alpha());
}

}  // namespace model
}  // namespace dh_vlm
