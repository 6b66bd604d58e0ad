// Guidance and command message conversions (see include/dh_vlm/ros/cooperative_guidance.h).
#include "dh_vlm/ros/cooperative_guidance.h"

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace rosglue
{
dh_vlm::LatentGuidance toLatentGuidanceMsg(const model::LatentGuidance& g)
{
  dh_vlm::LatentGuidance m;
  m.header.stamp = ros::Time(g.stamp.sec, g.stamp.nsec);
  m.header.frame_id = g.frame_id;
  m.sequence = g.sequence;
  m.source_stamp = ros::Time(g.source_stamp.sec, g.source_stamp.nsec);
  m.model_fingerprint = g.model_fingerprint;
  m.layer_indices = g.layer_indices;
  m.dim = g.dim;
  m.encoding = g.encoding;
  m.scale = g.scale;
  m.payload = g.payload;
  m.integrity_tag = g.integrity_tag;
  return m;
}

model::LatentGuidance fromLatentGuidanceMsg(const dh_vlm::LatentGuidance& m)
{
  model::LatentGuidance g;
  g.stamp.sec = m.header.stamp.sec;
  g.stamp.nsec = m.header.stamp.nsec;
  g.frame_id = m.header.frame_id;
  g.sequence = m.sequence;
  g.source_stamp.sec = m.source_stamp.sec;
  g.source_stamp.nsec = m.source_stamp.nsec;
  g.model_fingerprint = m.model_fingerprint;
  g.layer_indices = m.layer_indices;
  g.dim = m.dim;
  g.encoding = m.encoding;
  g.scale = m.scale;
  g.payload = m.payload;
  g.integrity_tag = m.integrity_tag;
  return g;
}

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
