// Temporal aggregator G of the infrastructure guidance (paper eq. 4) over the last k HLA
// outputs of one stream, and the run state that holds them (TemporalWindow).
//
// G is an attention pooling over the window whose scores know each entry's content and age:
//   s_{tau,m} = g^T z~_{tau,m} / sqrt(H) + c[age_tau],   gamma = softmax over the valid entries,
//   z_{t,m}   = sum_tau gamma_{tau,m} z~_{tau,m},
// with g [H] and the age bias c [max_age + 1] learned; age_tau is the distance in
// infrastructure frames (t - frame of the entry), so a gap (a missing frame) shows as a larger
// age, not as a shifted slot. The result is a convex combination of the window: with one
// entry (the start of a sequence) it is that entry, and it never leaves the range the
// entries span (the smoothing eq. 4 asks for). Both weights start at zero: the plain mean.
#pragma once

#include <cstdint>
#include <deque>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
struct TemporalConfig
{
  int64_t hidden = 0;     // H
  int64_t window = 5;     // k: entries kept
  int64_t max_age = 10;   // oldest usable entry (frames); older ones are dropped
  void validate() const;  // throws dh_vlm::Error("", "temporal.<field>", ...)
};

// Weights: temporal.content_query [H] (zeros), temporal.age_bias [max_age + 1] (zeros).
class TemporalAggregator
{
public:
  TemporalAggregator(const TemporalConfig& config, HeadWeights& weights);

  const TemporalConfig& config() const
  {
    return config_;
  }
  const torch::Tensor& contentQuery() const  // [H]
  {
    return content_query_;
  }
  const torch::Tensor& ageBias() const  // [max_age + 1]
  {
    return age_bias_;
  }

  // entries [B, K, M, H], ages [B, K] int64 in 0..max_age, valid [B, K] bool
  // (undefined = all valid); every row needs a valid entry, K <= window. Returns z [B, M, H];
  // weights (optional out) gamma [B, K, M]. Differentiable.
  torch::Tensor forward(const torch::Tensor& entries, const torch::Tensor& ages, const torch::Tensor& valid,
                        torch::Tensor* weights = nullptr) const;

private:
  TemporalConfig config_;
  torch::Tensor content_query_;  // [H]
  torch::Tensor age_bias_;       // [max_age + 1]
};

// One stream's window for G (one batch row).
struct TemporalBatch
{
  torch::Tensor entries;  // [1, K, M, H], oldest first
  torch::Tensor ages;     // [1, K] int64
  torch::Tensor valid;    // [1, K] bool (all true)
};

// Run state of G: the last `window` HLA outputs of one stream with their frame indices
// (infrastructure frame counter, or source_stamp / period rounded, chosen by the caller).
// Kept apart from the weights: one per stream. The tensors are stored as given (pass detached
// ones at inference).
class TemporalWindow
{
public:
  explicit TemporalWindow(const TemporalConfig& config);

  // Adds the HLA output z~ [M, H] of `frame`. A frame not after the newest one starts a new
  // sequence (bag loop, reset): the window is cleared first and true is returned.
  bool push(int64_t frame, const torch::Tensor& z);
  // The entries no older than max_age at `current` (>= the newest frame, else an error);
  // an error too when none is left (see empty()).
  TemporalBatch gather(int64_t current) const;
  // Whether no entry is usable at `current`.
  bool empty(int64_t current) const;
  size_t size() const
  {
    return entries_.size();
  }
  void clear()
  {
    entries_.clear();
  }

private:
  TemporalConfig config_;
  std::deque<std::pair<int64_t, torch::Tensor>> entries_;  // (frame, [M, H]), oldest first
};

}  // namespace model
}  // namespace dh_vlm
