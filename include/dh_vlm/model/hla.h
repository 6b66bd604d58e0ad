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
#pragma once

#include <map>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
struct HlaConfig
{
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

// Weights: hla.queries [M, H] (zeros; N(0, 0.02) for M > 1), hla.layer_logits [|S|] (zeros).
class Hla
{
public:
  Hla(const HlaConfig& config, HeadWeights& weights);

  const HlaConfig& config() const
  {
    return config_;
  }
  const torch::Tensor& queries() const  // [M, H]
  {
    return queries_;
  }
  const torch::Tensor& layerLogits() const  // [|S|]
  {
    return layer_logits_;
  }
  // alpha = softmax(w) [|S|].
  torch::Tensor alpha() const;

  // states [B, |S|, T, H] (layer s = config.layers[s]); valid [B, T] bool, undefined =
  // all valid. Every batch row needs a valid token (error otherwise). Differentiable.
  HlaOutput forward(const torch::Tensor& states, const torch::Tensor& valid) const;
  // Same over the taps of a forward (layer -> [B, T, H]); a layer of S missing from taps is an
  // error naming it. Taps not in S are ignored.
  HlaOutput forward(const std::map<int64_t, torch::Tensor>& taps, const torch::Tensor& valid) const;

private:
  HlaConfig config_;
  torch::Tensor queries_;       // [M, H]
  torch::Tensor layer_logits_;  // [|S|]
};

}  // namespace model
}  // namespace dh_vlm
