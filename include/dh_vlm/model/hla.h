// Hierarchical Latent Aggregation (paper §3.2, eq. 2-3) of the infrastructure model: per
// selected layer l in S, attention pooling of that layer's token states with a learned query
// q, beta_{l,i} = softmax_i(q^T h_{l,i}) over the valid tokens; then a softmax over learned
// layer logits, alpha_l = softmax_l(w_l), and z~ = sum_l alpha_l Agg(h_l).
//
// Eq. 2 writes q without a layer index: one query is shared by every layer of S (only the
// layer weights w_l are per layer), and we follow it. M > 1 latents use M such queries, each
// shared across layers, and share alpha. Also as in eq. 2, the score is the raw dot product
// (no 1/sqrt(H) temperature, no normalisation of h): q is initialised to zero, so that HLA
// starts as the mean of the valid tokens of each layer, and w to zero (uniform alpha). With
// M > 1 the queries start as N(0, 0.02) draws instead: equal queries would stay equal.
//
// The ablation "w/o HLA" (paper Table 6) is the same module with kind kMlp: S is the final
// layer alone, its valid tokens are mean-pooled and an MLP maps the pooled state to the same
// z~ [B, M, H] (so the temporal aggregator, the codec and the ego side are unchanged).
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
enum class LatentKind
{
  kHla,  // attention pooling per layer of S, layer softmax (eq. 2-3)
  kMlp,  // "w/o HLA": MLP on the final layer's mean-pooled state
};
const char* latentKindName(LatentKind kind);          // "hla", "mlp"
LatentKind parseLatentKind(const std::string& name);  // throws Error("", "latent", ...) for another name

struct HlaConfig
{
  LatentKind kind = LatentKind::kHla;
  int64_t mlp_hidden = 0;       // kMlp: hidden width of the MLP (0: H)
  int64_t hidden = 0;           // infrastructure LLM width H
  std::vector<int64_t> layers;  // S as 0-based tap indices (ForwardOptions::taps), strictly increasing
  int64_t num_latents = 1;      // M
  // Throws dh_vlm::Error("", "hla.<field>", ...); num_layers (> 0) also bounds the layer indices.
  void validate(int64_t num_layers = 0) const;
};

struct HlaOutput
{
  torch::Tensor z;      // z~_t [B, M, H]
  torch::Tensor alpha;  // layer weights [|S|] (sum 1), in config.layers order
  torch::Tensor beta;   // token weights [B, |S|, M, T] (0 at padding; sum 1 over T)
};

// Weights, kHla: hla.queries [M, H] (zeros; N(0, 0.02) for M > 1), hla.layer_logits [|S|]
// (zeros). kMlp (|S| = 1): hla.mlp.fc1.{weight [D, H], bias [D]}, hla.mlp.fc2.{weight
// [M * H, D], bias [M * H]} (D = mlp_hidden or H); alpha is then [1] = 1 and beta the uniform
// mean over the valid tokens.
class Hla
{
public:
  Hla(const HlaConfig& config, HeadWeights& weights);

  const HlaConfig& config() const
  {
    return config_;
  }
  // kHla only (undefined for kMlp).
  const torch::Tensor& queries() const  // [M, H]
  {
    return queries_;
  }
  const torch::Tensor& layerLogits() const  // [|S|]
  {
    return layer_logits_;
  }
  // kMlp: one of its four weights by declared name (hla.mlp.fc1.weight, ...); another name
  // is an error naming it.
  const torch::Tensor& mlpWeight(const std::string& name) const;
  // alpha = softmax(w) [|S|] (kMlp: [1] = 1).
  torch::Tensor alpha() const;

  // states [B, |S|, T, H] (layer s = config.layers[s]); valid [B, T] bool, undefined =
  // all valid. Every batch row needs a valid token (error otherwise). Differentiable.
  HlaOutput forward(const torch::Tensor& states, const torch::Tensor& valid) const;
  // Same over the taps of a forward (layer -> [B, T, H]); a layer of S missing from taps is an
  // error naming it. Taps not in S are ignored.
  HlaOutput forward(const std::map<int64_t, torch::Tensor>& taps, const torch::Tensor& valid) const;

private:
  // kMlp: final_states [B, T, H], valid [B, T] bool (defined) -> z [B, M, H].
  HlaOutput mlpPool(const torch::Tensor& final_states, const torch::Tensor& valid) const;

  HlaConfig config_;
  torch::Tensor queries_;                        // [M, H] (kHla)
  torch::Tensor layer_logits_;                   // [|S|] (kHla)
  torch::Tensor fc1_w_, fc1_b_, fc2_w_, fc2_b_;  // [D, H], [D], [M * H, D], [M * H] (kMlp)
};

}  // namespace model
}  // namespace dh_vlm
