// What the models see of a data set sample (dataset/sample.h), shared by training and
// evaluation so that both feed the models exactly alike:
//   - the ego prompt: the vehicle's own queries (vehicle_lidar at the vehicle stamp), the
//     planning label's driving command and the ego state;
//   - the infrastructure prompt: the fused queries (vehicle_lidar at the vehicle stamp), the
//     same command and ego state, and the ego grounding (the vehicle_lidar origin and heading
//     in infrastructure_lidar, from the sample's infrastructure_to_vehicle);
//   - which sample feeds the infrastructure model at each scheduled sweep (the 5:1 schedule,
//     dataset::scheduledGuidance): the first sample, in vehicle-frame order, that uses that
//     sweep (its fused queries are what the vehicle had sent when the sweep arrived).
#pragma once

#include <cstddef>
#include <map>
#include <vector>

#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/model/scene_prompt.h"

namespace dh_vlm
{
namespace training
{
model::SceneInput egoScene(const dataset::Sample& sample);
// Throws dh_vlm::Error naming the sample when it has no infrastructure sweep.
model::SceneInput infraScene(const dataset::Sample& sample);
model::EgoGrounding egoGrounding(const dataset::Sample& sample);

// Scheduled sweep index (index % ratio == 0) -> position in `samples` of the sample whose fused
// queries feed the infrastructure model for it. A scheduled sweep no sample uses is absent: it
// produces no guidance, and the samples scheduled on it plan ego-only.
std::map<int, std::size_t> guidanceInputs(const std::vector<dataset::Sample>& samples, int ratio);

}  // namespace training
}  // namespace dh_vlm
