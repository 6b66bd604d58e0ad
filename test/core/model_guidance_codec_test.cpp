// Guidance codec: HMAC-SHA256 known answers (RFC 4231), the signed byte layout, round trips
// per encoding within their stated bounds, the wire layout and size, every rejection of the
// decoder and of the verifier (tag, content, replay window), and key files.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <fstream>

#include "dh_vlm/model/guidance_codec.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
const std::string kPrint(64, 'a');

const GuidanceKey& key()
{
  static const GuidanceKey k = makeGuidanceKey(std::vector<uint8_t>(32, 0x5a));
  return k;
}

std::vector<uint8_t> unhex(const std::string& h)
{
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < h.size(); i += 2)
    out.push_back(static_cast<uint8_t>(std::stoi(h.substr(i, 2), nullptr, 16)));
  return out;
}

std::vector<uint8_t> bytesOf(const std::string& s)
{
  return std::vector<uint8_t>(s.begin(), s.end());
}

LatentGuidance encode(const torch::Tensor& z, GuidanceEncoding e, const GuidanceMeta& m)
{
  return encodeGuidance(z, e, m, key());
}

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

// A message edited after encoding, re-signed so that only the intended check fires.
LatentGuidance retagged(LatentGuidance msg)
{
  msg.auth_tag = guidanceTag(msg, key());
  return msg;
}
}  // namespace

TEST(ModelGuidanceCodec, HmacSha256Rfc4231KnownAnswers)
{
  auto hmac = [](const std::vector<uint8_t>& k, const std::vector<uint8_t>& d)
  {
    const auto t = hmacSha256(k.data(), k.size(), d.data(), d.size());
    return std::vector<uint8_t>(t.begin(), t.end());
  };
  // Test case 1: 20 bytes 0x0b, "Hi There".
  EXPECT_EQ(hmac(std::vector<uint8_t>(20, 0x0b), bytesOf("Hi There")),
            unhex("b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"));
  // Test case 2: key "Jefe" (shorter than the block).
  EXPECT_EQ(hmac(bytesOf("Jefe"), bytesOf("what do ya want for nothing?")),
            unhex("5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"));
  // Test case 6: a 131-byte key (longer than the block: hashed first).
  EXPECT_EQ(hmac(std::vector<uint8_t>(131, 0xaa), bytesOf("Test Using Larger Than Block-Size Key - Hash Key First")),
            unhex("60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"));
}

TEST(ModelGuidanceCodec, SignedBytesFollowTheDocumentedLayout)
{
  LatentGuidance m;
  m.stamp = {0x01020304, 0x05060708};
  m.frame_id = "ab";
  m.sequence = 0x11223344;
  m.source_stamp = {0x0a0b0c0d, 0x0e0f1011};
  m.model_fingerprint = "fp";
  m.layer_indices = {0x0102, 0x0304};
  m.dim = 2;
  m.encoding = 2;
  m.scale = 1.0f;  // 0x3f800000
  m.payload = {0xfe, 0x7f};
  m.auth_tag.fill(0xee);  // not signed
  std::vector<uint8_t> want = bytesOf("DHVLM-GUIDANCE-1");
  const std::vector<uint8_t> rest = {0x04, 0x03, 0x02, 0x01, 0x08, 0x07, 0x06, 0x05,  // stamp
                                     2,    0,    0,    0,    'a',  'b',               // frame_id
                                     0x44, 0x33, 0x22, 0x11,                          // sequence
                                     0x0d, 0x0c, 0x0b, 0x0a, 0x11, 0x10, 0x0f, 0x0e,  // source_stamp
                                     2,    0,    0,    0,    'f',  'p',               // model_fingerprint
                                     2,    0,    0,    0,    0x02, 0x01, 0x04, 0x03,  // layer_indices
                                     2,    0,    0,    0,                             // dim
                                     2,                                               // encoding
                                     0x00, 0x00, 0x80, 0x3f,                          // scale
                                     2,    0,    0,    0,    0xfe, 0x7f};             // payload
  want.insert(want.end(), rest.begin(), rest.end());
  EXPECT_EQ(guidanceSigningBytes(m), want);
  const auto tag = guidanceTag(m, key());
  EXPECT_EQ(tag, hmacSha256(key().bytes.data(), key().bytes.size(), want.data(), want.size()));
  EXPECT_FALSE(guidanceTagValid(m, key()));
  m.auth_tag = tag;
  EXPECT_TRUE(guidanceTagValid(m, key()));
}

TEST(ModelGuidanceCodec, Float32IsExactAndLittleEndian)
{
  const torch::Tensor z = model_test::randn({2, 5}, 1, 100.0);
  const LatentGuidance msg = encode(z, GuidanceEncoding::Float32, meta());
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
  const LatentGuidance msg = encode(z, GuidanceEncoding::Float16, meta());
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
  EXPECT_NE(errorOf([&] { encode(z, GuidanceEncoding::Float16, meta()); }).find("float16 range"), std::string::npos);
}

TEST(ModelGuidanceCodec, Int8SingleVectorUsesTheScaleField)
{
  const torch::Tensor z = model_test::randn({1, 300}, 3, 7.0);
  const LatentGuidance msg = encode(z, GuidanceEncoding::Int8, meta());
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
  const LatentGuidance msg = encode(z, GuidanceEncoding::Int8, meta());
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
  const LatentGuidance msg = encode(model_test::randn({1, 896}, 5), GuidanceEncoding::Float16, meta());
  // 85 fixed bytes + frame_id + fingerprint + 2 per layer + payload. Fixed: header seq 4,
  // stamp 8, frame_id length 4; sequence 4, source_stamp 8, fingerprint length 4, layer count
  // 4, dim 4, encoding 1, scale 4, payload length 4, tag length 4 + 32.
  EXPECT_EQ(guidanceSerializedBytes(msg), 85u + 20 + 64 + 6 + 1792);
  EXPECT_EQ(guidanceMessageBytes(1, 896, GuidanceEncoding::Float16, 3), guidanceSerializedBytes(msg));
  EXPECT_EQ(guidanceMessageBytes(1, 3584, GuidanceEncoding::Float32, 8), 85u + 20 + 64 + 16 + 14336);
  EXPECT_EQ(guidanceMessageBytes(2, 100, GuidanceEncoding::Int8, 8), 85u + 20 + 64 + 16 + 8 + 200);
}

TEST(ModelGuidanceCodec, EveryRejectionHasItsReason)
{
  const LatentGuidance good = encode(model_test::randn({1, 8}, 6), GuidanceEncoding::Float32, meta());
  ASSERT_TRUE(decodeGuidance(good, expect(1, 8)).ok());
  auto check = [](const GuidanceDecodeResult& r, GuidanceRejection want, const std::string& text)
  {
    EXPECT_EQ(r.rejection, want) << rejectionName(r.rejection) << ": " << r.reason;
    EXPECT_FALSE(r.ok());
    EXPECT_FALSE(r.z.defined());
    EXPECT_NE(r.reason.find(text), std::string::npos) << r.reason;
  };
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
    LatentGuidance m = encode(model_test::randn({1, 8}, 6), GuidanceEncoding::Float16, meta());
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
    LatentGuidance m = encode(model_test::randn({1, 8}, 6), GuidanceEncoding::Float16, meta());
    m.payload[0] = 0x00;
    m.payload[1] = 0x7c;  // +Inf in binary16
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::NonFinite, "value 0");
  }
  const LatentGuidance q1 = encode(model_test::randn({1, 8}, 6), GuidanceEncoding::Int8, meta());
  for (float bad : {-1.0f, std::numeric_limits<float>::infinity(), std::numeric_limits<float>::quiet_NaN()})
  {
    LatentGuidance m = q1;
    m.scale = bad;
    check(decodeGuidance(retagged(m), expect(1, 8)), GuidanceRejection::BadScale, "scale");
  }
  const LatentGuidance q2 = encode(model_test::randn({2, 8}, 6), GuidanceEncoding::Int8, meta());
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
  EXPECT_NE(errorOf([&] { encode(z, GuidanceEncoding::Float32, meta()); }).find("NaN"), std::string::npos);
  EXPECT_NE(errorOf([&] { encode(torch::zeros({4}), GuidanceEncoding::Float32, meta()); }).find("z_inf"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encode(torch::zeros({1, 4}, torch::kDouble), GuidanceEncoding::Int8, meta());
                })
                .find("z_inf"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encode(torch::zeros({1, 4}), GuidanceEncoding::Int8, meta({70000}));
                })
                .find("layer_indices"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encode(torch::zeros({1, 4}), static_cast<GuidanceEncoding>(9), meta());
                })
                .find("encoding"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  encodeGuidance(torch::zeros({1, 4}), GuidanceEncoding::Int8, meta(), GuidanceKey{});
                })
                .find("guidance key"),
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

namespace
{
GuidanceMeta metaAt(uint32_t seq, double source)
{
  GuidanceMeta m = meta();
  m.sequence = seq;
  m.source_stamp = GuidanceStamp::fromSec(source);
  m.stamp = GuidanceStamp::fromSec(source + 0.05);
  return m;
}
LatentGuidance sample(uint32_t seq, double source)
{
  return encode(torch::linspace(-1, 1, 8).reshape({1, 8}), GuidanceEncoding::Float16, metaAt(seq, source));
}
}  // namespace

TEST(ModelGuidanceCodec, VerifierRejectsAnyChangeToAnySignedField)
{
  GuidanceVerifier v(key(), expect(1, 8));
  const LatentGuidance good = sample(7, 100.0);
  std::vector<std::pair<std::string, std::function<void(LatentGuidance&)>>> edits = {
      {"stamp.sec", [](LatentGuidance& m) { m.stamp.sec ^= 1; }},
      {"stamp.nsec", [](LatentGuidance& m) { m.stamp.nsec ^= 1; }},
      {"frame_id", [](LatentGuidance& m) { m.frame_id[0] ^= 1; }},
      {"frame_id longer", [](LatentGuidance& m) { m.frame_id += "x"; }},
      {"sequence", [](LatentGuidance& m) { m.sequence ^= 1u << 31; }},
      {"source_stamp.sec", [](LatentGuidance& m) { m.source_stamp.sec ^= 1; }},
      {"source_stamp.nsec", [](LatentGuidance& m) { m.source_stamp.nsec ^= 1; }},
      {"model_fingerprint", [](LatentGuidance& m) { m.model_fingerprint[63] ^= 1; }},
      {"layer_indices", [](LatentGuidance& m) { m.layer_indices[1] ^= 0x100; }},
      {"layer_indices count", [](LatentGuidance& m) { m.layer_indices.push_back(0); }},
      {"dim", [](LatentGuidance& m) { m.dim ^= 1; }},
      {"encoding", [](LatentGuidance& m) { m.encoding ^= 1; }},
      {"scale", [](LatentGuidance& m) { m.scale = std::nextafter(m.scale, 2.0f); }},
  };
  for (size_t i = 0; i < good.payload.size(); ++i)
    edits.push_back({"payload[" + std::to_string(i) + "]", [i](LatentGuidance& m) { m.payload[i] ^= 0x80; }});
  edits.push_back({"payload longer", [](LatentGuidance& m) { m.payload.push_back(0); }});
  for (size_t i = 0; i < kGuidanceTagBytes; ++i)
    edits.push_back({"auth_tag[" + std::to_string(i) + "]", [i](LatentGuidance& m) { m.auth_tag[i] ^= 0x01; }});
  for (const auto& [name, edit] : edits)
  {
    LatentGuidance m = good;
    edit(m);
    const GuidanceDecodeResult r = v.verify(m);
    EXPECT_EQ(r.rejection, GuidanceRejection::BadTag) << name << ": " << rejectionName(r.rejection);
    EXPECT_NE(r.reason.find("auth_tag"), std::string::npos) << r.reason;
    EXPECT_FALSE(r.z.defined());
  }
  EXPECT_EQ(v.counters()[GuidanceRejection::BadTag], edits.size());
  EXPECT_EQ(v.counters().accepted, 0u);
  // The untouched message still passes: forgeries left no replay state behind.
  ASSERT_TRUE(v.verify(good).ok());

  // Another key (one differing bit, or the tag of a real key under a wrong one) fails.
  std::vector<uint8_t> other = key().bytes;
  other[0] ^= 1;
  GuidanceVerifier w(makeGuidanceKey(other), expect(1, 8));
  EXPECT_EQ(w.verify(sample(8, 100.1)).rejection, GuidanceRejection::BadTag);
  EXPECT_EQ(w.counters()[GuidanceRejection::BadTag], 1u);
  EXPECT_NE(makeGuidanceKey(other).id, key().id);
}

TEST(ModelGuidanceCodec, VerifierRejectsSignedButMalformedGuidance)
{
  GuidanceVerifier v(key(), expect(1, 8));
  auto expectRejected = [&](const LatentGuidance& m, GuidanceRejection want, const std::string& field)
  {
    const GuidanceDecodeResult r = v.verify(m);
    EXPECT_EQ(r.rejection, want) << rejectionName(r.rejection) << ": " << r.reason;
    EXPECT_NE(r.reason.find(field), std::string::npos) << r.reason;
  };
  {  // a foreign model, correctly signed
    GuidanceMeta m = metaAt(1, 10.0);
    m.model_fingerprint = std::string(64, 'f');
    expectRejected(encode(torch::zeros({1, 8}), GuidanceEncoding::Float32, m), GuidanceRejection::FingerprintMismatch,
                   "model_fingerprint");
  }
  expectRejected(encode(torch::zeros({1, 9}), GuidanceEncoding::Float32, metaAt(2, 10.0)), GuidanceRejection::WrongDim,
                 "dim");
  {
    LatentGuidance m = sample(3, 10.0);
    m.payload.resize(m.payload.size() + 2);
    expectRejected(retagged(m), GuidanceRejection::WrongPayloadSize, "payload");
  }
  {
    LatentGuidance m = encode(torch::zeros({1, 8}), GuidanceEncoding::Float32, metaAt(4, 10.0));
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(m.payload.data() + 4 * 5, &nan, 4);
    expectRejected(retagged(m), GuidanceRejection::NonFinite, "value 5");
  }
  const GuidanceCounters c = v.counters();
  EXPECT_EQ(c.received, 4u);
  EXPECT_EQ(c.accepted, 0u);
  EXPECT_EQ(c[GuidanceRejection::FingerprintMismatch], 1u);
  EXPECT_EQ(c[GuidanceRejection::WrongDim], 1u);
  EXPECT_EQ(c[GuidanceRejection::WrongPayloadSize], 1u);
  EXPECT_EQ(c[GuidanceRejection::NonFinite], 1u);
  EXPECT_EQ(c.totalRejected(), 4u);
  // None of them advanced the window: sequence 1 is still new.
  EXPECT_TRUE(v.verify(sample(1, 10.0)).ok());
}

TEST(ModelGuidanceCodec, ReplayWindowAcceptsEachSequenceOnce)
{
  ReplayWindowConfig cfg;
  cfg.window = 4;
  cfg.source_horizon_s = 1.0;
  GuidanceVerifier v(key(), expect(1, 8), cfg);
  auto outcome = [&](uint32_t seq, double source) { return v.verify(sample(seq, source)).rejection; };
  const GuidanceRejection ok = GuidanceRejection::None;
  EXPECT_EQ(outcome(10, 100.0), ok);
  EXPECT_EQ(outcome(10, 100.0), GuidanceRejection::Replayed);  // the same message again
  EXPECT_EQ(outcome(13, 100.3), ok);                           // newer: 11 and 12 not seen yet
  EXPECT_EQ(outcome(11, 100.1), ok);                           // late, within the window: once
  EXPECT_EQ(outcome(11, 100.1), GuidanceRejection::Replayed);
  EXPECT_EQ(outcome(10, 100.0), GuidanceRejection::Replayed);  // 3 behind 13: still remembered
  EXPECT_EQ(outcome(12, 100.2), ok);
  EXPECT_EQ(outcome(9, 99.9), GuidanceRejection::OutOfWindow);  // 4 behind, window 4
  // A source stamp more than the horizon older than the newest accepted (100.3): stale, even
  // with a fresh sequence number.
  EXPECT_EQ(outcome(14, 99.2), GuidanceRejection::StaleSource);
  EXPECT_EQ(outcome(14, 99.4), ok);  // 0.9 s older: within the horizon
  // A jump far ahead clears the bitmap; an old sequence number is then out of the window.
  EXPECT_EQ(outcome(1000, 100.5), ok);
  EXPECT_EQ(outcome(999, 100.45), ok);
  EXPECT_EQ(outcome(14, 100.5), GuidanceRejection::OutOfWindow);
  const GuidanceCounters c = v.counters();
  EXPECT_EQ(c.accepted, 7u);
  EXPECT_EQ(c[GuidanceRejection::Replayed], 3u);
  EXPECT_EQ(c[GuidanceRejection::OutOfWindow], 2u);
  EXPECT_EQ(c[GuidanceRejection::StaleSource], 1u);
  EXPECT_EQ(c.received, 13u);
  EXPECT_EQ(c.producer_restarts, 0u);
}

TEST(ModelGuidanceCodec, ReplayWindowOfSixtyFourAndStreams)
{
  ReplayWindowConfig cfg;
  cfg.window = 64;
  GuidanceVerifier v(key(), expect(1, 8), cfg);
  // Sequence 0..63 in reverse after 63: every one accepted once; 63 behind is the last slot.
  ASSERT_TRUE(v.verify(sample(63, 50.0)).ok());
  for (int s = 62; s >= 0; --s)
    ASSERT_TRUE(v.verify(sample(static_cast<uint32_t>(s), 50.0)).ok()) << s;
  for (int s = 0; s <= 63; ++s)
    EXPECT_EQ(v.verify(sample(static_cast<uint32_t>(s), 50.0)).rejection, GuidanceRejection::Replayed) << s;
  // Another producer frame is another stream with its own window.
  GuidanceMeta m = metaAt(5, 50.0);
  m.frame_id = "infrastructure_lidar_2";
  EXPECT_TRUE(v.verify(encode(torch::zeros({1, 8}), GuidanceEncoding::Float16, m)).ok());
  EXPECT_EQ(v.verify(encode(torch::zeros({1, 8}), GuidanceEncoding::Float16, m)).rejection,
            GuidanceRejection::Replayed);
  // reset() forgets the streams (for a receiver clock that jumped back).
  v.reset();
  EXPECT_TRUE(v.verify(sample(3, 50.0)).ok());
}

TEST(ModelGuidanceCodec, ProducerRestartNeedsANewerSourceStamp)
{
  ReplayWindowConfig cfg;
  cfg.window = 8;
  GuidanceVerifier v(key(), expect(1, 8), cfg);
  ASSERT_TRUE(v.verify(sample(500, 200.0)).ok());
  // The counter began again, the stamps go on: a restart.
  EXPECT_TRUE(v.verify(sample(0, 200.5)).ok());
  EXPECT_EQ(v.counters().producer_restarts, 1u);
  EXPECT_TRUE(v.verify(sample(1, 200.6)).ok());
  // Messages of the first run have higher sequence numbers but stamps from before the restart:
  // never accepted again, though within the horizon.
  EXPECT_EQ(v.verify(sample(490, 199.9)).rejection, GuidanceRejection::StaleSource);
  EXPECT_EQ(v.verify(sample(500, 200.0)).rejection, GuidanceRejection::StaleSource);
  EXPECT_TRUE(v.verify(sample(2, 200.7)).ok());

  cfg.accept_producer_restart = false;
  GuidanceVerifier strict(key(), expect(1, 8), cfg);
  ASSERT_TRUE(strict.verify(sample(500, 200.0)).ok());
  EXPECT_EQ(strict.verify(sample(0, 200.5)).rejection, GuidanceRejection::OutOfWindow);
}

TEST(ModelGuidanceCodec, VerifierRefusesBadSettings)
{
  ReplayWindowConfig cfg;
  cfg.window = 65;
  EXPECT_NE(errorOf([&] { GuidanceVerifier(key(), expect(1, 8), cfg); }).find("window"), std::string::npos);
  cfg.window = 0;
  EXPECT_NE(errorOf([&] { GuidanceVerifier(key(), expect(1, 8), cfg); }).find("window"), std::string::npos);
  cfg = {};
  cfg.source_horizon_s = -1;
  EXPECT_NE(errorOf([&] { GuidanceVerifier(key(), expect(1, 8), cfg); }).find("source_horizon_s"), std::string::npos);
  EXPECT_NE(errorOf([&] { GuidanceVerifier(GuidanceKey{}, expect(1, 8)); }).find("guidance key"), std::string::npos);
  EXPECT_NE(errorOf([] { makeGuidanceKey(std::vector<uint8_t>(15, 1)); }).find("at least 16"), std::string::npos);
}

TEST(ModelGuidanceCodec, KeyFiles)
{
  const auto dir = model_test::tempDir("guidance_key");
  auto write = [&](const std::string& name, const std::string& text)
  {
    const std::string path = (dir / name).string();
    std::ofstream(path) << text;
    return path;
  };
  const std::string hex = "000102030405060708090a0b0c0d0e0f";
  const std::string good = write("good.key", "# a comment\n  00010203 04050607\n08090A0B0C0D0E0F \r\n\n");
  ::chmod(good.c_str(), 0600);
  bool readable = true;
  const GuidanceKey k = loadGuidanceKey(good, &readable);
  EXPECT_EQ(k.bytes, unhex(hex));
  EXPECT_FALSE(readable);
  // The id is the SHA-256 prefix of the key (sha256 of 00..0f = be45cb26...), never the key.
  EXPECT_EQ(k.id, "sha256:be45cb2605bf36be");
  EXPECT_EQ(k.id.find(hex.substr(0, 8)), std::string::npos);
  ::chmod(good.c_str(), 0644);
  loadGuidanceKey(good, &readable);
  EXPECT_TRUE(readable);

  EXPECT_NE(errorOf([&] { loadGuidanceKey(write("odd.key", hex + "1")); }).find("odd number"), std::string::npos);
  const std::string bad = errorOf([&] { loadGuidanceKey(write("bad.key", "# ok\n" + hex + "\n00zz\n")); });
  EXPECT_NE(bad.find("bad.key"), std::string::npos) << bad;
  EXPECT_NE(bad.find("line 3"), std::string::npos) << bad;
  EXPECT_NE(errorOf([&] { loadGuidanceKey(write("short.key", hex.substr(2))); }).find("at least 16"),
            std::string::npos);
  const std::string missing = errorOf([&] { loadGuidanceKey((dir / "none.key").string()); });
  EXPECT_NE(missing.find("none.key"), std::string::npos) << missing;

  // The shipped demo key loads (32 bytes).
  const GuidanceKey demo = loadGuidanceKey(std::string(DH_VLM_TEST_DATA_DIR) + "/../../config/v2x_demo.key");
  EXPECT_EQ(demo.bytes.size(), 32u);
  std::filesystem::remove_all(dir);
}
