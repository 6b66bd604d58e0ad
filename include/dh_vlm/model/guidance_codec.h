// Guidance codec: z_inf [M, H] <-> LatentGuidance (the ROS-free mirror of
// msg/LatentGuidance.msg) in float32, float16 or int8, with the model fingerprint, the layer
// set and a CRC-32 integrity tag; the decoder checks everything the ego relies on and says
// why it rejects a message.
//
// Wire layout of the payload (little-endian), for M vectors of width H (dim = M H):
//   float32: M H IEEE binary32 values, row-major (vector after vector);  scale = 1
//   float16: M H IEEE binary16 values (round to nearest even);            scale = 1
//   int8, M = 1: H int8 values q with z = scale q, scale = max|z| / 127 in the message field
//   int8, M > 1: M float32 scales s_m (one per vector) then M H int8 values, z_{m,i} = s_m q_{m,i};
//                the single `scale` field cannot hold M scales and is written (and required) 0.
// Error bounds of a round trip, per element: float32 exact; float16 |e| <= 2^-11 |z| for
// |z| >= 2^-14 and |e| <= 2^-25 below (values beyond 65504 are refused by the encoder, not
// turned into Inf); int8 |e| <= s_m / 2 = max_i |z_{m,i}| / 254.
//
// Integrity tag: CRC-32 (IEEE 802.3, the zlib one) over the ROS serialisation of sequence,
// source_stamp, model_fingerprint, layer_indices, dim, encoding, scale and payload, in that
// order (u32, u32 sec + u32 nsec, u32 length + bytes, u32 count + u16 each, u32, u8, f32,
// u32 length + bytes). It catches corruption, not forgery.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace dh_vlm
{
namespace model
{
enum class GuidanceEncoding : uint8_t
{
  Float32 = 0,
  Float16 = 1,
  Int8 = 2,
};
const char* encodingName(GuidanceEncoding encoding);
// "float32" | "float16" | "int8" -> encoding; anything else is an error naming the text.
GuidanceEncoding parseEncoding(const std::string& name);

// ros::Time without ROS: whole seconds and nanoseconds.
struct GuidanceStamp
{
  uint32_t sec = 0;
  uint32_t nsec = 0;
  static GuidanceStamp fromSec(double seconds);  // seconds >= 0
  double toSec() const;
};

// Field for field msg/LatentGuidance.msg (header as stamp + frame_id; its seq is ROS's).
struct LatentGuidance
{
  GuidanceStamp stamp;                  // publication time (s)
  std::string frame_id;                 // infrastructure_lidar
  uint32_t sequence = 0;                // stream sequence number
  GuidanceStamp source_stamp;           // sensor stamp of the described infrastructure frame
  std::string model_fingerprint;        // producing model (fingerprint.h)
  std::vector<uint16_t> layer_indices;  // HLA layer set, 0-based
  uint32_t dim = 0;                     // number of latent values, M H
  uint8_t encoding = 0;                 // GuidanceEncoding
  float scale = 1.0f;                   // int8 with M = 1: dequantisation scale; see above
  std::vector<uint8_t> payload;         // see the layout above
  uint32_t integrity_tag = 0;           // CRC-32, see above
};

// What the producer stamps on a message besides the latent.
struct GuidanceMeta
{
  GuidanceStamp stamp;
  std::string frame_id = "infrastructure_lidar";
  uint32_t sequence = 0;
  GuidanceStamp source_stamp;
  std::string model_fingerprint;
  std::vector<int64_t> layer_indices;
};

// z_inf [M, H] float32 (finite) -> message with its tag. Errors (dh_vlm::Error naming
// "z_inf" or the field): wrong rank or dtype, NaN/Inf, a value outside float16's range for
// float16, layer indices outside 0..65535.
LatentGuidance encodeGuidance(const torch::Tensor& z_inf, GuidanceEncoding encoding, const GuidanceMeta& meta);

// CRC-32 of arbitrary bytes (IEEE, reflected, init and final xor 0xFFFFFFFF).
uint32_t crc32(const uint8_t* data, size_t size, uint32_t crc = 0);
// The tag a message should carry (over the fields listed above).
uint32_t guidanceTag(const LatentGuidance& msg);

// What the ego knows about the guidance it accepts.
struct GuidanceExpectation
{
  std::string model_fingerprint;       // the one the ego was trained with
  std::vector<int64_t> layer_indices;  // empty: not checked (the fingerprint covers them)
  int64_t num_latents = 1;             // M
  int64_t dim = 0;                     // H
};

enum class GuidanceRejection
{
  None,
  BadTag,               // integrity tag mismatch (checked first: the other fields are untrusted)
  UnknownEncoding,      // encoding not 0, 1 or 2
  FingerprintMismatch,  // model_fingerprint differs from the expected one
  LayerMismatch,        // layer_indices differ from the expected ones
  WrongDim,             // dim != M H (M and H apart are covered by the fingerprint, which hashes HLA's config)
  WrongPayloadSize,     // payload bytes != guidancePayloadBytes(M, H, encoding)
  BadScale,             // int8: a scale (field or per-vector) not finite or negative, or the field not 0 for M > 1
  NonFinite,            // a decoded value is NaN or Inf
};
const char* rejectionName(GuidanceRejection reason);

struct GuidanceDecodeResult
{
  GuidanceRejection rejection = GuidanceRejection::None;
  std::string reason;  // human-readable, naming the field and the values; empty when accepted
  torch::Tensor z;     // z_inf [M, H] float32 when accepted
  bool ok() const
  {
    return rejection == GuidanceRejection::None;
  }
};

// Checks in the order of GuidanceRejection and decodes; never throws on message content.
GuidanceDecodeResult decodeGuidance(const LatentGuidance& msg, const GuidanceExpectation& expected);

// Payload bytes for M vectors of width H.
size_t guidancePayloadBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding);
// Bytes of the ROS serialisation of a message (header with its seq, stamp and frame_id
// included): what a V2X link carries and what bits per second count.
size_t guidanceSerializedBytes(const LatentGuidance& msg);
// The same from the sizes alone (fingerprint of fingerprint_chars, frame_id of frame_id_chars).
size_t guidanceMessageBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding, size_t num_layers,
                            size_t fingerprint_chars = 64, size_t frame_id_chars = 20);

}  // namespace model
}  // namespace dh_vlm
