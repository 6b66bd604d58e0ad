// Sample -> model inputs (scene_inputs.h).
#include "dh_vlm/training/scene_inputs.h"

#include <cmath>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace training
{
namespace
{
model::EgoState egoStateOf(const dataset::Sample& sample)
{
  model::EgoState ego;
  ego.speed = sample.ego.speed;
  ego.acceleration = sample.ego.acceleration;
  ego.yaw_rate = sample.ego.yaw_rate;
  return ego;
}
}  // namespace

model::SceneInput egoScene(const dataset::Sample& sample)
{
  model::SceneInput scene;
  scene.agents = sample.vehicle.agents;
  scene.lanes = sample.vehicle.lanes;
  scene.command = sample.future.command;
  scene.ego = egoStateOf(sample);
  return scene;
}

model::EgoGrounding egoGrounding(const dataset::Sample& sample)
{
  // infrastructure_to_vehicle maps infrastructure_lidar into vehicle_lidar; its inverse puts
  // the vehicle's origin and x axis into the infrastructure frame.
  const Eigen::Isometry3d vehicle_to_infra = sample.infrastructure_to_vehicle.inverse();
  const Eigen::Vector3d origin = vehicle_to_infra.translation();
  const Eigen::Vector3d x_axis = vehicle_to_infra.linear() * Eigen::Vector3d::UnitX();
  model::EgoGrounding g;
  g.x = origin.x();
  g.y = origin.y();
  g.yaw = std::atan2(x_axis.y(), x_axis.x());
  return g;
}

model::SceneInput infraScene(const dataset::Sample& sample)
{
  if (sample.infrastructure_frame_index < 0)
  {
    throw Error(sample.sequence_id, "sample " + sample.vehicle_frame,
                "has no infrastructure sweep: no infrastructure prompt");
  }
  model::SceneInput scene;
  scene.agents = sample.fused.agents;
  scene.lanes = sample.fused.lanes;
  scene.command = sample.future.command;
  scene.ego = egoStateOf(sample);
  scene.grounding = egoGrounding(sample);
  return scene;
}

std::map<int, std::size_t> guidanceInputs(const std::vector<dataset::Sample>& samples, int ratio)
{
  if (ratio < 1)
  {
    throw Error("", "ratio", "must be at least 1");
  }
  std::map<int, std::size_t> out;
  for (std::size_t i = 0; i < samples.size(); ++i)
  {
    const int j = samples[i].infrastructure_frame_index;
    if (j >= 0 && j % ratio == 0 && out.count(j) == 0)
    {
      out[j] = i;
    }
  }
  return out;
}

}  // namespace training
}  // namespace dh_vlm
