// The activation figure of the planning evaluation: the ego-only and the cooperative activation
// maps of one sample side by side (sigmoid of the logits, viridis colour map, 0 dark .. 1
// yellow), x forward pointing up and y left pointing left, the ground-truth boxes outlined
// (white; magenta for the agents that only the roadside labelled) and the ego box (cyan) at the
// vehicle_lidar origin. Written as PNG with OpenCV.
#pragma once

#include <string>

#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/evaluation/planning_evaluator.h"

namespace dh_vlm
{
namespace evaluation
{
// scale: pixels per grid cell. Throws dh_vlm::Error naming the path when the example has no
// maps or the file cannot be written.
void writeActivationFigure(const ActivationExample& example, const dataset::BevGridConfig& grid,
                           const std::string& path, int scale = 4);

}  // namespace evaluation
}  // namespace dh_vlm
