// Guidance codec: CRC-32 check value, round trips per encoding within their stated bounds,
// the wire layout and size, and every rejection of the decoder.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "dh_vlm/model/guidance_codec.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
const std::string kPrint(64, 'a');

GuidanceMeta meta(std::vector<int64_t> layers = {2, 4, 6})
{
  GuidanceMeta m;
  m.sequence = 42;
  m.stamp = GuidanceStamp::fromSec(1626163200.25);
  m.source_stamp = GuidanceStamp::fromSec(1626163200.1);
  m.model_fingerprint = kPrint;
  m.layer_indices = std::move(layers);
  return m;
}

GuidanceExpectation expect(int64_t m, int64_t h, std::vector<int64_t> layers = {2, 4, 6})
{
  return GuidanceExpectation{kPrint, std::move(layers), m, h};
}

// A message edited after encoding, re-tagged so that only the intended check fires.
LatentGuidance retagged(LatentGuidance msg)
{
  msg.integrity_tag = guidanceTag(msg);
  return msg;
}
}  // namespace

TEST(ModelGuidanceCodec, Crc32CheckValue)
{
  const char* s = "123456789";  // the standard CRC-32 check input
  EXPECT_EQ(crc32(reinterpret_cast<const uint8_t*>(s), 9), 0xCBF43926u);
  // Chaining over pieces equals one pass.
  EXPECT_EQ(crc32(reinterpret_cast<const uint8_t*>(s + 4), 5, crc32(reinterpret_cast<const uint8_t*>(s), 4)),
            0xCBF43926u);
}

TEST(ModelGuidanceCodec, Float32IsExactAndLittleEndian)
{
  const torch::Tensor z = model_test::randn({2, 5}, 1, 100.0);
  const LatentGuidance msg = encodeGuidance(z, GuidanceEncoding::Float32, meta());
  EXPECT_EQ(msg.dim, 10u);
  EXPECT_EQ(msg.scale, 1.0f);
  ASSERT_EQ(msg.payload.size(), 40u);
  uint32_t bits;
  const float first = z[0][0].item<float>();
  std::memcpy(&bits, &first, 4);
  EXPECT_EQ(msg.payload[0], bits & 0xff);
  EXPECT_EQ(msg.payload[3], bits >> 24);
  EXPECT_EQ(msg.layer_indices, (std::vector<uint16_t>{2, 4, 6}));
  const GuidanceDecodeResult r = decodeGuidance(msg, expect(2, 5));
  ASSERT_TRUE(r.ok()) << r.reason;
  EXPECT_TRUE(torch::equal(r.z, z));
}

TEST(ModelGuidanceCodec, Float16WithinHalfPrecisionBound)
{
  // Normal range and tiny (subnormal in f16) values.
  torch::Tensor z = model_test::randn({1, 200}, 2, 50.0);
  z[0][0] = 65504.0f;
  z[0][1] = 1e-6f;
  z[0][2] = -3e-7f;
  const LatentGuidance msg = encodeGuidance(z, GuidanceEncoding::Float16, meta());
  EXPECT_EQ(msg.payload.size(), 400u);
  const GuidanceDecodeResult r = decodeGuidance(msg, expect(1, 200));
  ASSERT_TRUE(r.ok()) << r.reason;
  for (int64_t i = 0; i < 200; ++i)
  {
    const double a = z[0][i].item<double>(), b = r.z[0][i].item<double>();
    const double bound = std::abs(a) >= std::ldexp(1.0, -14) ? std::ldexp(std::abs(a), -11) : std::ldexp(1.0, -25);
    EXPECT_LE(std::abs(a - b), bound) << i << ": " << a << " -> " << b;
  }
  // Beyond float16's range the encoder refuses instead of sending Inf.
  z[0][5] = 70000.0f;
  EXPECT_NE(errorOf([&] { encodeGuidance(z, GuidanceEncoding::Float16, meta()); }).find("float16 range"),
            std::string::npos);
}

TEST(ModelGuidanceCodec, Int8SingleVectorUsesTheScaleField)
{
  const torch::Tensor z = model_test::randn({1, 300}, 3, 7.0);
  const LatentGuidance msg = encodeGuidance(z, GuidanceEncoding::Int8, meta());
  EXPECT_EQ(msg.payload.size(), 300u);
  const float max_abs = z.abs().max().item<float>();
  EXPECT_FLOAT_EQ(msg.scale, max_abs / 127.0f);
  const GuidanceDecodeResult r = decodeGuidance(msg, expect(1, 300));
  ASSERT_TRUE(r.ok()) << r.reason;
  const double bound = msg.scale / 2.0 * (1 + 1e-6);
  EXPECT_LE((r.z - z).abs().max().item<double>(), bound);
  // The largest value is represented exactly at +-127.
  const int64_t arg = z.abs().argmax().item<int64_t>();
  EXPECT_EQ(std::abs(static_cast<int8_t>(msg.payload[arg])), 127);
}

TEST(ModelGuidanceCodec, Int8ManyVectorsCarryPerVectorScalesInThePayload)
{
  torch::Tensor z = model_test::randn({3, 16}, 4);
  z[1] *= 1000.0;  // very different ranges: one shared scale would flatten vector 0 and 2
  z[2].zero_();    // an all-zero vector: scale 0, decodes to zeros
  const LatentGuidance msg = encodeGuidance(z, GuidanceEncoding::Int8, meta());
  EXPECT_EQ(msg.scale, 0.0f);
  ASSERT_EQ(msg.payload.size(), 3u * 4 + 48);
  EXPECT_EQ(guidancePayloadBytes(3, 16, GuidanceEncoding::Int8), msg.payload.size());
  const GuidanceDecodeResult r = decodeGuidance(msg, expect(3, 16));
  ASSERT_TRUE(r.ok()) << r.reason;
  for (int64_t m = 0; m < 3; ++m)
  {
    float s;
    std::memcpy(&s, msg.payload.data() + 4 * m, 4);
    EXPECT_FLOAT_EQ(s, z[m].abs().max().item<float>() / 127.0f);
    EXPECT_LE((r.z[m] - z[m]).abs().max().item<double>(), s / 2.0 * (1 + 1e-6) + 1e-30) << m;
  }
  EXPECT_EQ(r.z[2].abs().sum().item<float>(), 0.0f);
}

TEST(ModelGuidanceCodec, WireSizeFormula)
{
  const LatentGuidance msg = encodeGuidance(model_test::randn({1, 896}, 5), GuidanceEncoding::Float16, meta());
  // 53 fixed bytes + frame_id + fingerprint + 2 per layer + payload.
  EXPECT_EQ(guidanceSerializedBytes(msg), 53u + 20 + 64 + 6 + 1792);
  EXPECT_EQ(guidanceMessageBytes(1, 896, GuidanceEncoding::Float16, 3), guidanceSerializedBytes(msg));
  EXPECT_EQ(guidanceMessageBytes(1, 3584, GuidanceEncoding::Float32, 8), 53u + 20 + 64 + 16 + 14336);
  EXPECT_EQ(guidanceMessageBytes(2, 100, GuidanceEncoding::Int8, 8), 53u + 20 + 64 + 16 + 8 + 200);
}

TEST(ModelGuidanceCodec, EveryRejectionHasItsReason)
{
  const LatentGuidance good = encodeGuidance(model_test::randn({1, 8}, 6), GuidanceEncoding::Float32, meta());
  ASSERT_TRUE(decodeGuidance(good, expect(1, 8)).ok());
  auto check = [](const GuidanceDecodeResult& r, GuidanceRejection want, const std::string& text)
  {
    EXPECT_EQ(r.rejection, want) << rejectionName(r.rejection) << ": " << r.reason;
    EXPECT_FALSE(r.ok());
    EXPECT_FALSE(r.z.defined());
    EXPECT_NE(r.reason.find(text), std::string::npos) << r.reason;
  };
  {  // a flipped payload bit, not re-tagged
    LatentGuidance m = good;
    m.payload[3] ^= 0x10;
    check(decodeGuidance(m, expect(1, 8)), GuidanceRejection::BadTag, "integrity_tag");
  }
  {  // a changed sequence number is covered by the tag too
    LatentGuidance m = good;
    m.sequence += 1;
    check(decodeGuidance(m, expect(1, 8)), GuidanceRejection::BadTag, "integrity_tag");
  }
  {
    LatentGuidance m = good;
    m.encoding = 3;
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::UnknownEncoding, "encoding");
  }
  {
    GuidanceExpectation e = expect(1, 8);
    e.model_fingerprint = std::string(64, 'b');
    check(decodeGuidance(good, e), GuidanceRejection::FingerprintMismatch, "model_fingerprint");
  }
  check(decodeGuidance(good, expect(1, 8, {2, 4, 7})), GuidanceRejection::LayerMismatch, "layer_indices");
  EXPECT_TRUE(decodeGuidance(good, expect(1, 8, {})).ok());  // layers unchecked when not given
  check(decodeGuidance(good, expect(1, 16)), GuidanceRejection::WrongDim, "dim");
  check(decodeGuidance(good, expect(2, 8)), GuidanceRejection::WrongDim, "dim");
  // M and H apart are not on the wire (only M H): the fingerprint covers them, since it hashes
  // the HLA config; an equal product with the same fingerprint cannot happen.
  {
    LatentGuidance m = good;
    m.payload.pop_back();
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::WrongPayloadSize, "payload");
  }
  {  // float16 payload size with a float32 encoding byte
    LatentGuidance m = encodeGuidance(model_test::randn({1, 8}, 6), GuidanceEncoding::Float16, meta());
    m.encoding = 0;
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::WrongPayloadSize, "32 for float32");
  }
  {
    LatentGuidance m = good;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(m.payload.data() + 8, &nan, 4);
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::NonFinite, "value 2");
  }
  {
    LatentGuidance m = encodeGuidance(model_test::randn({1, 8}, 6), GuidanceEncoding::Float16, meta());
    m.payload[0] = 0x00;
    m.payload[1] = 0x7c;  // +Inf in binary16
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::NonFinite, "value 0");
  }
  const LatentGuidance q1 = encodeGuidance(model_test::randn({1, 8}, 6), GuidanceEncoding::Int8, meta());
  for (float bad : {-1.0f, std::numeric_limits<float>::infinity(), std::numeric_limits<float>::quiet_NaN()})
  {
    LatentGuidance m = q1;
    m.scale = bad;
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::BadScale, "scale");
  }
  const LatentGuidance q2 = encodeGuidance(model_test::randn({2, 8}, 6), GuidanceEncoding::Int8, meta());
  {
    LatentGuidance m = q2;
    m.scale = 1.0f;
    check(decodeGuidance(retagged(m), expect(2, 8)), GuidanceRejection::BadScale, "must be 0");
  }
  {
    LatentGuidance m = q2;
    const float inf = std::numeric_limits<float>::infinity();
    std::memcpy(m.payload.data() + 4, &inf, 4);
    check(decodeGuidance(retagged(m), expect(2, 8)), GuidanceRejection::BadScale, "per-vector scale 1");
  }
}

TEST(ModelGuidanceCodec, EncoderRefusesBadLatents)
{
  torch::Tensor z = model_test::randn({1, 4}, 7);
  z[0][2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_NE(errorOf([&] { encodeGuidance(z, GuidanceEncoding::Float32, meta()); }).find("NaN"), std::string::npos);
  EXPECT_NE(errorOf([&] { encodeGuidance(torch::zeros({4}), GuidanceEncoding::Float32, meta()); }).find("z_inf"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encodeGuidance(torch::zeros({1, 4}, torch::kDouble), GuidanceEncoding::Int8, meta());
                })
                .find("z_inf"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encodeGuidance(torch::zeros({1, 4}), GuidanceEncoding::Int8, meta({70000}));
                })
                .find("layer_indices"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encodeGuidance(torch::zeros({1, 4}), static_cast<GuidanceEncoding>(9), meta());
                })
                .find("encoding"),
            std::string::npos);
  EXPECT_EQ(parseEncoding("float16"), GuidanceEncoding::Float16);
  EXPECT_NE(errorOf([] { parseEncoding("bf16"); }).find("bf16"), std::string::npos);
}

TEST(ModelGuidanceCodec, Stamps)
{
  const GuidanceStamp s = GuidanceStamp::fromSec(12.9999999999);
  EXPECT_EQ(s.sec, 13u);
  EXPECT_EQ(s.nsec, 0u);
  const GuidanceStamp t = GuidanceStamp::fromSec(1626163200.1);
  EXPECT_EQ(t.sec, 1626163200u);
  EXPECT_NEAR(t.nsec, 100000000u, 1000);
  EXPECT_NE(errorOf([] { GuidanceStamp::fromSec(-1); }).find("stamp"), std::string::npos);
}
