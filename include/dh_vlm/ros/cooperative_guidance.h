// The driving command message -> core, for the InfraVlm and EgoVlm wrappers (the guidance
// conversions are in conversions.h).
#pragma once

#include "dh_vlm/data/planning_labels.h"

#include <dh_vlm/DrivingCommand.h>

namespace dh_vlm
{
namespace rosglue
{
// LEFT / STRAIGHT / RIGHT; throws dh_vlm::Error("", "DrivingCommand.command", ...) otherwise.
data::DrivingCommand fromDrivingCommandMsg(const dh_vlm::DrivingCommand& msg);

}  // namespace rosglue
}  // namespace dh_vlm
