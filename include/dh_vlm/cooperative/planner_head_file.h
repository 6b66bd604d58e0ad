// The ego model's planner head on its own, read from an ego model folder (model_folder.h)
// without its backbone: the Planner nodelet maps PlanningLatent (the planning state the ego
// model's pass 2 or pass 1 ended in) to waypoints with exactly the weights the ego model
// holds, while the backbone lives in the EgoVlm nodelet only. Reads dhvlm.yaml (role must be
// ego) and the planner.* tensors of heads.safetensors, each checked against its declared shape.
#pragma once

#include "dh_vlm/model/head_weights.h"
#include "dh_vlm/model/planner_head.h"

#include <Eigen/Core>

#include <memory>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace cooperative
{
class PlannerHeadFile
{
public:
  // Throws dh_vlm::Error naming the file and tensor on a missing folder, a non-ego role, a
  // missing or mis-shaped planner weight.
  explicit PlannerHeadFile(const std::string& ego_model_folder);

  int64_t hidden() const
  {
    return head_->config().hidden;
  }
  const model::PlannerConfig& config() const
  {
    return head_->config();
  }
  const std::string& modelName() const
  {
    return name_;
  }
  // state: the planning state (hidden() floats) -> config().waypoints (x, y) in vehicle_lidar.
  // Throws dh_vlm::Error("", "planning state", ...) on a wrong length or a non-finite value.
  std::vector<Eigen::Vector2d> plan(const std::vector<float>& state) const;

private:
  model::HeadWeights weights_;
  std::unique_ptr<model::PlannerHead> head_;
  std::string name_;
};

}  // namespace cooperative
}  // namespace dh_vlm
