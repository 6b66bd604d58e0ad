// Guidance codec: z_inf [M, H] <-> LatentGuidance (the ROS-free mirror of
// msg/LatentGuidance.msg) in float32, float16 or int8, with the model fingerprint, the layer
// set and an HMAC-SHA256 authentication tag; the verifier checks the tag, everything the ego
// relies on and replays, and says why it rejects a message.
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
// Authentication tag: HMAC-SHA256 (RFC 2104 over FIPS 180-4, OpenSSL libcrypto) keyed with
// the shared V2X key (GuidanceKey), over the canonical byte string guidanceSigningBytes():
//   the 16 ASCII bytes "DHVLM-GUIDANCE-1" (domain separation: a tag from this key is valid for
//   nothing else), then, little-endian, in the order of the message (the ROS serialisation of
//   those fields):
//   stamp (u32 sec, u32 nsec), frame_id (u32 length + bytes), sequence (u32), source_stamp
//   (u32 sec, u32 nsec), model_fingerprint (u32 length + bytes), layer_indices (u32 count +
//   u16 each), dim (u32), encoding (u8), scale (f32 bits as u32), payload (u32 length + bytes).
// Every field but header.seq (ROS's own counter, rewritten by transports) and the tag itself
// is covered. The tag is 32 bytes (msg: uint8[] auth_tag, required length 32).
//
// Replay protection (GuidanceVerifier): per stream (frame_id + model_fingerprint), an
// IPsec-style anti-replay window (RFC 4303 §3.4.3) on `sequence` and a horizon on
// `source_stamp`; see ReplayWindowConfig.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/model/guidance_message.h"

namespace dh_vlm
{
namespace model
{
const char* encodingName(GuidanceEncoding encoding);
// "float32" | "float16" | "int8" -> encoding; anything else is an error naming the text.
GuidanceEncoding parseEncoding(const std::string& name);

// The shared V2X key. `id` identifies the key in logs without revealing it: "sha256:" and the
// first 16 hex digits of SHA-256 over the key bytes.
struct GuidanceKey
{
  std::vector<uint8_t> bytes;
  std::string id;
};
// A key from its bytes (at least 16); errors name "guidance key".
GuidanceKey makeGuidanceKey(std::vector<uint8_t> bytes);
// Reads a key file: hex text, two hex digits per byte (upper or lower case), at least 32
// digits (16 bytes); ASCII whitespace anywhere is ignored (line breaks are fine), lines whose
// first non-blank character is '#' are comments; anything else (an odd number of digits, a
// non-hex character) is an error naming the file and the line. A file that others may read is
// accepted (a shipped demo key is world-readable by nature); `world_readable` tells the
// caller, which should warn. A missing or unreadable file is an error naming it.
GuidanceKey loadGuidanceKey(const std::string& path, bool* world_readable = nullptr);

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

// z_inf [M, H] float32 (finite) -> message signed with `key`. Errors (dh_vlm::Error naming
// "z_inf" or the field): wrong rank or dtype, NaN/Inf, a value outside float16's range for
// float16, layer indices outside 0..65535, an empty key.
LatentGuidance encodeGuidance(const torch::Tensor& z_inf, GuidanceEncoding encoding, const GuidanceMeta& meta,
                              const GuidanceKey& key);

// HMAC-SHA256 of arbitrary bytes (RFC 2104; any key length).
std::array<uint8_t, 32> hmacSha256(const uint8_t* key, size_t key_size, const uint8_t* data, size_t size);
// The canonical bytes the tag covers (layout above).
std::vector<uint8_t> guidanceSigningBytes(const LatentGuidance& msg);
// The tag a message should carry.
std::array<uint8_t, 32> guidanceTag(const LatentGuidance& msg, const GuidanceKey& key);
// Whether msg.auth_tag is guidanceTag(msg, key), compared in constant time (CRYPTO_memcmp).
bool guidanceTagValid(const LatentGuidance& msg, const GuidanceKey& key);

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
  BadTag,               // HMAC mismatch: forged, corrupted or another key (checked first: nothing else is trusted)
  UnknownEncoding,      // encoding not 0, 1 or 2
  FingerprintMismatch,  // model_fingerprint differs from the expected one
  LayerMismatch,        // layer_indices differ from the expected ones
  WrongDim,             // dim != M H (M and H apart are covered by the fingerprint, which hashes HLA's config)
  WrongPayloadSize,     // payload bytes != guidancePayloadBytes(M, H, encoding)
  BadScale,             // int8: a scale (field or per-vector) not finite or negative, or the field not 0 for M > 1
  NonFinite,            // a decoded value is NaN or Inf
  // GuidanceVerifier only, after every check above:
  Replayed,     // this stream's sequence number was accepted before (within the window)
  OutOfWindow,  // sequence number further behind the newest accepted than the window reaches
  StaleSource,  // source_stamp older than the newest accepted by more than the horizon, or from before a restart
};
constexpr int kNumGuidanceRejections = static_cast<int>(GuidanceRejection::StaleSource) + 1;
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

// The content checks, UnknownEncoding to NonFinite in that order, and decoding; never throws on
// message content. It does NOT check the tag (it has no key): receivers use GuidanceVerifier,
// which checks the tag first and then calls this.
GuidanceDecodeResult decodeGuidance(const LatentGuidance& msg, const GuidanceExpectation& expected);

// Anti-replay parameters of GuidanceVerifier.
struct ReplayWindowConfig
{
  // Sequence numbers up to window - 1 behind the newest accepted one are accepted once each
  // (reordering on the link); further behind: OutOfWindow. 1..64.
  uint32_t window = 32;
  // A source_stamp older than the newest accepted source_stamp of the stream by more than this
  // is StaleSource (s, >= 0). The ego's own freshness limit (max_guidance_age) is separate.
  double source_horizon_s = 1.0;
  // A sequence number behind the window whose source_stamp is newer than every accepted one is
  // a restarted producer (its counter began again): the window restarts there. Safe as long as
  // a producer's source stamps grow with its sequence numbers; messages of the run before (a
  // source_stamp at or before the newest accepted then) are StaleSource from then on. Off, a
  // restarted producer is refused (OutOfWindow) until the receiver calls reset().
  bool accept_producer_restart = true;
  // Streams remembered (frame_id + fingerprint); the one accepted least recently is forgotten.
  size_t max_streams = 8;
};

// Messages seen by a verifier, by outcome.
struct GuidanceCounters
{
  uint64_t received = 0;
  uint64_t accepted = 0;
  uint64_t producer_restarts = 0;                           // accepted messages that restarted a stream's window
  std::array<uint64_t, kNumGuidanceRejections> rejected{};  // by GuidanceRejection (None unused)
  uint64_t operator[](GuidanceRejection r) const
  {
    return rejected[static_cast<size_t>(r)];
  }
  uint64_t totalRejected() const;
};

// The receiver's check of guidance: tag (constant time), content (decodeGuidance), replay, in
// that order; the replay state changes only when a message is accepted. Thread-safe (one mutex).
class GuidanceVerifier
{
public:
  // Errors name the field: an empty key, a window outside 1..64, a negative horizon,
  // max_streams 0, an expectation decodeGuidance would refuse.
  GuidanceVerifier(GuidanceKey key, GuidanceExpectation expected, ReplayWindowConfig cfg = {});

  GuidanceDecodeResult verify(const LatentGuidance& msg);
  GuidanceCounters counters() const;
  // Forgets every stream (not the counters): for a receiver whose clock jumped back (a bag
  // restarted), after which honest guidance would look stale.
  void reset();

  const GuidanceKey& key() const
  {
    return key_;
  }
  const GuidanceExpectation& expectation() const
  {
    return expected_;
  }
  const ReplayWindowConfig& config() const
  {
    return cfg_;
  }

private:
  struct Stream
  {
    uint32_t newest = 0;        // highest accepted sequence number
    uint64_t seen = 0;          // bit i: newest - i accepted
    double newest_source = 0;   // newest accepted source_stamp (s)
    double restart_floor = -1;  // newest source_stamp before the last producer restart (s)
    uint64_t last_use = 0;      // accept counter at the last acceptance (eviction order)
  };

  GuidanceKey key_;
  GuidanceExpectation expected_;
  ReplayWindowConfig cfg_;
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, std::string>, Stream> streams_;
  GuidanceCounters counters_;
};

// Payload bytes for M vectors of width H.
size_t guidancePayloadBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding);
// Bytes of the ROS serialisation of a message (header with its seq, stamp and frame_id
// included, the 32-byte tag with its u32 length): what a V2X link carries and what bits per second count.
size_t guidanceSerializedBytes(const LatentGuidance& msg);
// The same from the sizes alone (fingerprint of fingerprint_chars, frame_id of frame_id_chars).
size_t guidanceMessageBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding, size_t num_layers,
                            size_t fingerprint_chars = 64, size_t frame_id_chars = 20);

}  // namespace model
}  // namespace dh_vlm
