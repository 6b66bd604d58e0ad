// Activation head of the ego model: a light decoder from the ego latent to a BEV grid of
// occupancy logits around the ego (the paper's "spatial activation map", §4.5), trained
// against the occupancy of every labelled agent. Layout: the mean of the valid latent
// tokens, RMSNorm, one Linear to a coarse C-channel grid of ceil(cells / 2^U) per side, then
// U stages of (nearest 2x upsampling, 3x3 convolution, GELU), a 1x1 convolution to one
// channel, cropped to the grid.
//
// Grid convention (that of nav_msgs/OccupancyGrid): logits[b, iy, ix] is the cell whose
// centre is (x_min + (ix + 0.5) res, y_min + (iy + 0.5) res) in vehicle_lidar (x forward,
// y left, metres).
#pragma once

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/head_weights.h"

namespace dh_vlm
{
namespace model
{
struct ActivationConfig
{
  int64_t hidden = 0;      // ego LLM width He
  double x_min_m = -50.0;  // grid origin (m, vehicle_lidar)
  double y_min_m = -50.0;
  double size_x_m = 100.0;  // extent (m)
  double size_y_m = 100.0;
  double resolution_m = 1.0;    // cell size (m)
  int64_t channels = 8;         // C (8: about 1.5 ms per frame on one core at 100 x 100, 16: about 3-4 ms)
  int64_t upsample_stages = 3;  // U
  double eps = 1e-6;

  // Cells along x and y: size / resolution, which must be a whole number (within 1e-6).
  int64_t cellsX() const;
  int64_t cellsY() const;
  int64_t coarseX() const;  // ceil(cellsX / 2^U)
  int64_t coarseY() const;
  void validate() const;  // throws dh_vlm::Error("", "activation.<field>", ...)
};

// Weights (prefix "activation."): norm.weight [He], fc.{weight [C cy cx, He], bias [C cy cx]},
// up<i>.{weight [C, C, 3, 3], bias [C]} for i in 0..U-1, out.{weight [1, C, 1, 1], bias [1]}.
class ActivationHead
{
public:
  ActivationHead(const ActivationConfig& config, HeadWeights& weights);

  const ActivationConfig& config() const
  {
    return config_;
  }
  // latent [B, N, He], valid [B, N] bool (undefined: all valid; each row needs a valid
  // token) -> logits [B, cellsY, cellsX]; differentiable.
  torch::Tensor forward(const torch::Tensor& latent, const torch::Tensor& valid = {}) const;

private:
  ActivationConfig config_;
  torch::Tensor norm_w_, fc_w_, fc_b_;
  std::vector<torch::Tensor> up_w_, up_b_;
  torch::Tensor out_w_, out_b_;
};

}  // namespace model
}  // namespace dh_vlm
