// dh_vlm/LatentGuidance <-> model::LatentGuidance (see include/dh_vlm/ros/conversions.h).
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/conversions.h"

#include <sstream>
#include <string>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
std::string guidanceContext(const dh_vlm::LatentGuidance& msg)
{
  std::ostringstream out;
  out << "LatentGuidance " << msg.sequence << " on frame '" << msg.header.frame_id << "' at " << msg.header.stamp.sec
      << "." << std::to_string(1000000000u + msg.header.stamp.nsec).substr(1) << " s";
  return out.str();
}
}  // namespace

dh_vlm::LatentGuidance toLatentGuidanceMsg(const model::LatentGuidance& guidance)
{
  dh_vlm::LatentGuidance msg;
  msg.header.stamp = ros::Time(guidance.stamp.sec, guidance.stamp.nsec);
  msg.header.frame_id = guidance.frame_id;
  msg.sequence = guidance.sequence;
  msg.source_stamp = ros::Time(guidance.source_stamp.sec, guidance.source_stamp.nsec);
  msg.model_fingerprint = guidance.model_fingerprint;
  msg.layer_indices = guidance.layer_indices;
  msg.dim = guidance.dim;
  msg.encoding = guidance.encoding;
  msg.scale = guidance.scale;
  msg.payload = guidance.payload;
  msg.auth_tag.assign(guidance.auth_tag.begin(), guidance.auth_tag.end());
  return msg;
}

model::LatentGuidance fromLatentGuidanceMsg(const dh_vlm::LatentGuidance& msg)
{
  if (msg.auth_tag.size() != model::kGuidanceTagBytes)
  {
    throw Error(guidanceContext(msg), "auth_tag",
                std::to_string(msg.auth_tag.size()) + " bytes, an HMAC-SHA256 tag has " +
                    std::to_string(model::kGuidanceTagBytes));
  }
  model::LatentGuidance g;
  g.stamp = {msg.header.stamp.sec, msg.header.stamp.nsec};
  g.frame_id = msg.header.frame_id;
  g.sequence = msg.sequence;
  g.source_stamp = {msg.source_stamp.sec, msg.source_stamp.nsec};
  g.model_fingerprint = msg.model_fingerprint;
  g.layer_indices = msg.layer_indices;
  g.dim = msg.dim;
  g.encoding = msg.encoding;
  g.scale = msg.scale;
  g.payload = msg.payload;
  std::copy(msg.auth_tag.begin(), msg.auth_tag.end(), g.auth_tag.begin());
  return g;
}

}  // namespace rosglue
}  // namespace dh_vlm
