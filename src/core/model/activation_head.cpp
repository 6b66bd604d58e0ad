// Activation head: ego latent -> BEV occupancy logits.
#include "dh_vlm/model/activation_head.h"

#include <cmath>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/ops.h"
#include <torch/nn/functional.h>

namespace dh_vlm
{
namespace model
{
namespace F = torch::nn::functional;

namespace
{
int64_t cells(double size, double res, const char* field)
{
  const double n = size / res;
  const double r = std::round(n);
  if (!(r >= 1) || std::abs(n - r) > 1e-6)
    throw Error("", std::string("activation.") + field,
                "extent / resolution = " + std::to_string(n) + " is not a positive whole number of cells");
  return static_cast<int64_t>(r);
}
}  // namespace

int64_t ActivationConfig::cellsX() const
{
  return cells(size_x_m, resolution_m, "size_x_m");
}
int64_t ActivationConfig::cellsY() const
{
  return cells(size_y_m, resolution_m, "size_y_m");
}
int64_t ActivationConfig::coarseX() const
{
  const int64_t f = int64_t{1} << upsample_stages;
  return (cellsX() + f - 1) / f;
}
int64_t ActivationConfig::coarseY() const
{
  const int64_t f = int64_t{1} << upsample_stages;
  return (cellsY() + f - 1) / f;
}

void ActivationConfig::validate() const
{
  if (hidden <= 0)
    throw Error("", "activation.hidden", "must be positive, got " + std::to_string(hidden));
  if (!(resolution_m > 0) || !std::isfinite(resolution_m))
    throw Error("", "activation.resolution_m", "must be positive");
  if (!std::isfinite(x_min_m) || !std::isfinite(y_min_m))
    throw Error("", std::isfinite(x_min_m) ? "activation.y_min_m" : "activation.x_min_m", "grid origin must be finite");
  if (channels <= 0)
    throw Error("", "activation.channels", "must be positive, got " + std::to_string(channels));
  if (upsample_stages < 0 || upsample_stages > 8)
    throw Error("", "activation.upsample_stages", "must lie in 0..8, got " + std::to_string(upsample_stages));
  if (!(eps > 0))
    throw Error("", "activation.eps", "must be positive");
  cellsX();
  cellsY();
}

ActivationHead::ActivationHead(const ActivationConfig& config, HeadWeights& weights) : config_(config)
{
  config_.validate();
  const int64_t h = config_.hidden, c = config_.channels, coarse = c * config_.coarseY() * config_.coarseX();
  norm_w_ = weights.declare("activation.norm.weight", {h}, HeadInit::Ones);
  fc_w_ = weights.declare("activation.fc.weight", {coarse, h});
  fc_b_ = weights.declare("activation.fc.bias", {coarse}, HeadInit::Zeros);
  // He-like spread for the 3x3 convolutions (fan-in 9 C) so that the activations neither
  // vanish nor blow up through the stages at initialisation.
  const double conv_std = std::sqrt(2.0 / (9.0 * static_cast<double>(c)));
  for (int64_t i = 0; i < config_.upsample_stages; ++i)
  {
    const std::string p = "activation.up" + std::to_string(i);
    up_w_.push_back(weights.declare(p + ".weight", {c, c, 3, 3}, HeadInit::Normal, conv_std));
    up_b_.push_back(weights.declare(p + ".bias", {c}, HeadInit::Zeros));
  }
  out_w_ = weights.declare("activation.out.weight", {1, c, 1, 1}, HeadInit::Normal, 1.0 / std::sqrt(double(c)));
  out_b_ = weights.declare("activation.out.bias", {1}, HeadInit::Zeros);
}

torch::Tensor ActivationHead::forward(const torch::Tensor& latent, const torch::Tensor& valid) const
{
  const torch::Tensor lat = checkShape(latent, "activation", "latent", {-1, -1, config_.hidden});
  const int64_t b = lat.size(0), n = lat.size(1);
  torch::Tensor v = valid;
  checkMask(v, "activation", "valid", b, n);
  if (!v.defined())
    v = torch::ones({b, n}, torch::kBool);
  if (n == 0 || !v.any(1).all().item<bool>())
    throw Error("", "activation: valid", "a batch row has no valid latent token");
  const torch::Tensor w = v.to(torch::kFloat32).unsqueeze(-1);      // [B, N, 1]
  const torch::Tensor x = torch::where(v.unsqueeze(-1), lat, 0.0);  // [B, N, He]
  const torch::Tensor mean = (x * w).sum(1) / w.sum(1);             // [B, He]
  torch::Tensor g = F::linear(nn::rmsNorm(mean, norm_w_, config_.eps), fc_w_, fc_b_);
  g = torch::gelu(g).view({b, config_.channels, config_.coarseY(), config_.coarseX()});  // [B, C, cy, cx]
  for (size_t i = 0; i < up_w_.size(); ++i)
  {
    g = torch::upsample_nearest2d(g, {g.size(2) * 2, g.size(3) * 2});  // [B, C, 2h, 2w]
    g = torch::gelu(F::conv2d(g, up_w_[i], F::Conv2dFuncOptions().bias(up_b_[i]).padding(1)));
  }
  g = F::conv2d(g, out_w_, F::Conv2dFuncOptions().bias(out_b_));  // [B, 1, cy 2^U, cx 2^U]
  return g.index({torch::indexing::Slice(), 0, torch::indexing::Slice(0, config_.cellsY()),
                  torch::indexing::Slice(0, config_.cellsX())});  // [B, cellsY, cellsX]
}

}  // namespace model
}  // namespace dh_vlm
