// Temporal aggregator G (paper eq. 4) and its window.
#include "dh_vlm/model/temporal_aggregator.h"

#include <cmath>
#include <limits>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
void TemporalConfig::validate() const
{
  if (hidden <= 0)
    throw Error("", "temporal.hidden", "must be positive, got " + std::to_string(hidden));
  if (window <= 0)
    throw Error("", "temporal.window", "must be positive, got " + std::to_string(window));
  if (max_age < window - 1)
    throw Error("", "temporal.max_age",
                "must be at least window - 1 = " + std::to_string(window - 1) + ", got " + std::to_string(max_age));
}

TemporalAggregator::TemporalAggregator(const TemporalConfig& config, HeadWeights& weights) : config_(config)
{
  config_.validate();
  content_query_ = weights.declare("temporal.content_query", {config_.hidden}, HeadInit::Zeros);
  age_bias_ = weights.declare("temporal.age_bias", {config_.max_age + 1}, HeadInit::Zeros);
}

torch::Tensor TemporalAggregator::forward(const torch::Tensor& entries, const torch::Tensor& ages,
                                          const torch::Tensor& valid, torch::Tensor* weights) const
{
  const torch::Tensor ex = checkShape(entries, "temporal", "entries", {-1, -1, -1, config_.hidden});
  const int64_t b = entries.size(0), k = entries.size(1);
  if (k == 0 || k > config_.window)
    throw Error("", "temporal: entries", std::to_string(k) + " entries, expected 1.." + std::to_string(config_.window));
  if (!ages.defined() || ages.scalar_type() != torch::kLong || ages.dim() != 2 || ages.size(0) != b ||
      ages.size(1) != k)
    throw Error("", "temporal: ages",
                "expected int64 [" + std::to_string(b) + ", " + std::to_string(k) + "], got " + shapeOf(ages));
  torch::Tensor v = valid;
  checkMask(v, "temporal", "valid", b, k);
  if (!v.defined())
    v = torch::ones({b, k}, torch::kBool);
  if (!v.any(1).all().item<bool>())
    throw Error("", "temporal: valid", "a batch row has no valid entry");
  // Ages of masked entries are not looked at (they may hold anything, e.g. -1).
  const torch::Tensor used_ages = torch::where(v, ages, torch::zeros_like(ages));
  if (used_ages.min().item<int64_t>() < 0 || used_ages.max().item<int64_t>() > config_.max_age)
    throw Error("", "temporal: ages", "ages must lie in 0.." + std::to_string(config_.max_age) + " (frames)");

  const auto keep = v.unsqueeze(-1).unsqueeze(-1);      // [B, K, 1, 1]
  const torch::Tensor z = torch::where(keep, ex, 0.0);  // [B, K, M, H]
  const double inv_sqrt_h = 1.0 / std::sqrt(static_cast<double>(config_.hidden));
  torch::Tensor scores = torch::matmul(z, content_query_) * inv_sqrt_h;  // [B, K, M]
  scores = scores + age_bias_.index({used_ages}).unsqueeze(-1);          // + c[age] [B, K, 1]
  scores = scores.masked_fill(v.logical_not().unsqueeze(-1), -std::numeric_limits<float>::infinity());
  const torch::Tensor gamma = torch::softmax(scores, 1);  // [B, K, M]
  if (weights)
    *weights = gamma;
  return (gamma.unsqueeze(-1) * z).sum(1);  // [B, M, H]
}

TemporalWindow::TemporalWindow(const TemporalConfig& config) : config_(config)
{
  config_.validate();
}

bool TemporalWindow::push(int64_t frame, const torch::Tensor& z)
{
  const torch::Tensor zf = checkShape(z, "temporal window", "z", {-1, config_.hidden});
  if (!entries_.empty() && zf.sizes() != entries_.back().second.sizes())
    throw Error("", "temporal window: z",
                "shape " + shapeOf(zf) + " differs from the window's " + shapeOf(entries_.back().second));
  bool reset = false;
  if (!entries_.empty() && frame <= entries_.back().first)
  {
    entries_.clear();
    reset = true;
  }
  entries_.emplace_back(frame, zf);
  while (static_cast<int64_t>(entries_.size()) > config_.window)
    entries_.pop_front();
  return reset;
}

bool TemporalWindow::empty(int64_t current) const
{
  return entries_.empty() || current - entries_.back().first > config_.max_age;
}

TemporalBatch TemporalWindow::gather(int64_t current) const
{
  if (!entries_.empty() && current < entries_.back().first)
    throw Error(
        "", "temporal window: current",
        "frame " + std::to_string(current) + " is before the newest entry " + std::to_string(entries_.back().first));
  std::vector<torch::Tensor> zs;
  std::vector<int64_t> ages;
  for (const auto& [frame, z] : entries_)
    if (current - frame <= config_.max_age)
    {
      zs.push_back(z);
      ages.push_back(current - frame);
    }
  if (zs.empty())
    throw Error(
        "", "temporal window",
        "no entry within max_age = " + std::to_string(config_.max_age) + " frames of frame " + std::to_string(current));
  const int64_t k = static_cast<int64_t>(zs.size());
  return {torch::stack(zs, 0).unsqueeze(0), torch::tensor(ages, torch::kLong).view({1, k}),
          torch::ones({1, k}, torch::kBool)};
}

}  // namespace model
}  // namespace dh_vlm
