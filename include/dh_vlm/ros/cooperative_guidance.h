// dh_vlm/LatentGuidance <-> model::LatentGuidance (the codec's ROS-free mirror), field for
// field, and the driving command message -> core; shared by the InfraVlm and EgoVlm wrappers.
#pragma once

#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/model/guidance_codec.h"

#include <dh_vlm/DrivingCommand.h>
#include <dh_vlm/LatentGuidance.h>

namespace dh_vlm
{
namespace rosglue
{
dh_vlm::LatentGuidance toLatentGuidanceMsg(const model::LatentGuidance& guidance);
model::LatentGuidance fromLatentGuidanceMsg(const dh_vlm::LatentGuidance& msg);

// LEFT / STRAIGHT / RIGHT; throws dh_vlm::Error("", "DrivingCommand.command", ...) otherwise.
data::DrivingCommand fromDrivingCommandMsg(const dh_vlm::DrivingCommand& msg);

}  // namespace rosglue
}  // namespace dh_vlm
