// Plain gtest (no ROS master) of the latent-guidance conversions (include/dh_vlm/ros/conversions.h):
// a signed message survives core -> msg -> ROS serialisation -> msg -> core bit for bit and
// still verifies; its serialised length is the codec's guidanceSerializedBytes and the hand
// count of msg/LatentGuidance.msg; a tag of another length than 32 is refused naming auth_tag.
#include "dh_vlm/common/error.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/ros/conversions.h"

#include <gtest/gtest.h>
#include <ros/serialization.h>

#include <string>

namespace
{
using namespace dh_vlm;
using dh_vlm::rosglue::fromLatentGuidanceMsg;
using dh_vlm::rosglue::toLatentGuidanceMsg;

model::LatentGuidance signedGuidance(const model::GuidanceKey& key)
{
  model::GuidanceMeta meta;
  meta.stamp = model::GuidanceStamp::fromSec(1626155100.25);
  meta.source_stamp = model::GuidanceStamp::fromSec(1626155100.125);
  meta.sequence = 17;
  meta.model_fingerprint = std::string(64, 'c');
  meta.layer_indices = {1, 3, 5, 7};
  return model::encodeGuidance(torch::linspace(-2, 2, 24).reshape({2, 12}), model::GuidanceEncoding::Int8, meta, key);
}

dh_vlm::LatentGuidance throughTheWire(const dh_vlm::LatentGuidance& msg, size_t* length)
{
  namespace ser = ros::serialization;
  *length = ser::serializationLength(msg);
  std::vector<uint8_t> buffer(*length);
  ser::OStream out(buffer.data(), static_cast<uint32_t>(buffer.size()));
  ser::serialize(out, msg);
  dh_vlm::LatentGuidance back;
  ser::IStream in(buffer.data(), static_cast<uint32_t>(buffer.size()));
  ser::deserialize(in, back);
  return back;
}
}  // namespace

TEST(GuidanceConversions, RoundTripKeepsEveryFieldAndTheTag)
{
  const model::GuidanceKey key = model::makeGuidanceKey(std::vector<uint8_t>(32, 0x3c));
  const model::LatentGuidance g = signedGuidance(key);
  const dh_vlm::LatentGuidance msg = toLatentGuidanceMsg(g);
  EXPECT_EQ(msg.header.frame_id, "infrastructure_lidar");
  EXPECT_EQ(msg.header.stamp, ros::Time(1626155100, 250000000));
  EXPECT_EQ(msg.source_stamp, ros::Time(1626155100, 125000000));
  EXPECT_EQ(msg.auth_tag.size(), 32u);
  size_t length = 0;
  const model::LatentGuidance back = fromLatentGuidanceMsg(throughTheWire(msg, &length));
  EXPECT_EQ(back.stamp, g.stamp);
  EXPECT_EQ(back.frame_id, g.frame_id);
  EXPECT_EQ(back.sequence, g.sequence);
  EXPECT_EQ(back.source_stamp, g.source_stamp);
  EXPECT_EQ(back.model_fingerprint, g.model_fingerprint);
  EXPECT_EQ(back.layer_indices, g.layer_indices);
  EXPECT_EQ(back.dim, g.dim);
  EXPECT_EQ(back.encoding, g.encoding);
  EXPECT_EQ(back.scale, g.scale);
  EXPECT_EQ(back.payload, g.payload);
  EXPECT_EQ(back.auth_tag, g.auth_tag);
  model::GuidanceVerifier verifier(key, model::GuidanceExpectation{g.model_fingerprint, {1, 3, 5, 7}, 2, 12});
  const model::GuidanceDecodeResult r = verifier.verify(back);
  EXPECT_TRUE(r.ok()) << r.reason;
  // Header 4 + 8 + 4 + 20, sequence 4, source_stamp 8, fingerprint 4 + 64, layers 4 + 8,
  // dim 4, encoding 1, scale 4, payload 4 + (2 scales * 4 + 24), tag 4 + 32.
  EXPECT_EQ(length, 36u + 4 + 8 + 68 + 12 + 4 + 1 + 4 + 36 + 36);
  EXPECT_EQ(length, model::guidanceSerializedBytes(g));
}

TEST(GuidanceConversions, WrongTagLengthIsRefusedNamingTheField)
{
  const model::GuidanceKey key = model::makeGuidanceKey(std::vector<uint8_t>(32, 0x3c));
  for (size_t n : {0u, 4u, 31u, 33u, 64u})
  {
    dh_vlm::LatentGuidance msg = toLatentGuidanceMsg(signedGuidance(key));
    msg.auth_tag.resize(n);
    try
    {
      fromLatentGuidanceMsg(msg);
      ADD_FAILURE() << n << "-byte tag accepted";
    }
    catch (const Error& e)
    {
      EXPECT_EQ(e.field(), "auth_tag");
      EXPECT_NE(std::string(e.what()).find(std::to_string(n) + " bytes"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("LatentGuidance 17"), std::string::npos) << e.what();
    }
  }
}
