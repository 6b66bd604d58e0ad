// Driving command message conversion (see include/dh_vlm/ros/cooperative_guidance.h).
#include "dh_vlm/ros/cooperative_guidance.h"

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace rosglue
{
data::DrivingCommand fromDrivingCommandMsg(const dh_vlm::DrivingCommand& msg)
{
  switch (msg.command)
  {
    case dh_vlm::DrivingCommand::LEFT:
      return data::DrivingCommand::kLeft;
    case dh_vlm::DrivingCommand::STRAIGHT:
      return data::DrivingCommand::kStraight;
    case dh_vlm::DrivingCommand::RIGHT:
      return data::DrivingCommand::kRight;
    default:
      throw Error("", "DrivingCommand.command", "unknown value " + std::to_string(msg.command));
  }
}

}  // namespace rosglue
}  // namespace dh_vlm
