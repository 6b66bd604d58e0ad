// Guidance codec: float32 / float16 / int8 payloads, HMAC-SHA256 tag, checked decoding, the
// replay window of the receiver.
#include "dh_vlm/model/guidance_codec.h"

#include <sys/stat.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include <c10/util/Half.h>
#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
void putU32(std::vector<uint8_t>& out, uint32_t v)
{
  for (int i = 0; i < 4; ++i)
    out.push_back(static_cast<uint8_t>(v >> (8 * i)));
}
uint32_t getU32(const uint8_t* p)
{
  return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24;
}
uint32_t floatBits(float f)
{
  uint32_t b;
  std::memcpy(&b, &f, 4);
  return b;
}
float bitsFloat(uint32_t b)
{
  float f;
  std::memcpy(&f, &b, 4);
  return f;
}

void putU16(std::vector<uint8_t>& out, uint16_t v)
{
  out.push_back(static_cast<uint8_t>(v));
  out.push_back(static_cast<uint8_t>(v >> 8));
}
void putBytes(std::vector<uint8_t>& out, const uint8_t* data, size_t size)
{
  putU32(out, static_cast<uint32_t>(size));
  out.insert(out.end(), data, data + size);
}
void putString(std::vector<uint8_t>& out, const std::string& s)
{
  putBytes(out, reinterpret_cast<const uint8_t*>(s.data()), s.size());
}

constexpr char kSigningContext[] = "DHVLM-GUIDANCE-1";  // 16 bytes, no terminator signed
constexpr size_t kMinKeyBytes = 16;
constexpr uint32_t kMaxWindow = 64;

std::string hexOf(const uint8_t* data, size_t size)
{
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < size; ++i)
  {
    out.push_back(digits[data[i] >> 4]);
    out.push_back(digits[data[i] & 15]);
  }
  return out;
}

int hexDigit(char c)
{
  if (c >= '0' && c <= '9')
    return c - '0';
  if (c >= 'a' && c <= 'f')
    return c - 'a' + 10;
  if (c >= 'A' && c <= 'F')
    return c - 'A' + 10;
  return -1;
}

std::string layersText(const std::vector<int64_t>& layers)
{
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < layers.size(); ++i)
    s << (i ? ", " : "") << layers[i];
  s << "]";
  return s.str();
}

GuidanceDecodeResult reject(GuidanceRejection r, const std::string& reason)
{
  GuidanceDecodeResult out;
  out.rejection = r;
  out.reason = reason;
  return out;
}
}  // namespace

const char* encodingName(GuidanceEncoding encoding)
{
  switch (encoding)
  {
    case GuidanceEncoding::Float32:
      return "float32";
    case GuidanceEncoding::Float16:
      return "float16";
    case GuidanceEncoding::Int8:
      return "int8";
  }
  return "unknown";
}

GuidanceEncoding parseEncoding(const std::string& name)
{
  if (name == "float32")
    return GuidanceEncoding::Float32;
  if (name == "float16")
    return GuidanceEncoding::Float16;
  if (name == "int8")
    return GuidanceEncoding::Int8;
  throw Error("", "encoding", "unknown guidance encoding '" + name + "' (float32, float16 or int8)");
}

const char* rejectionName(GuidanceRejection reason)
{
  switch (reason)
  {
    case GuidanceRejection::None:
      return "none";
    case GuidanceRejection::BadTag:
      return "bad_tag";
    case GuidanceRejection::UnknownEncoding:
      return "unknown_encoding";
    case GuidanceRejection::FingerprintMismatch:
      return "fingerprint_mismatch";
    case GuidanceRejection::LayerMismatch:
      return "layer_mismatch";
    case GuidanceRejection::WrongDim:
      return "wrong_dim";
    case GuidanceRejection::WrongPayloadSize:
      return "wrong_payload_size";
    case GuidanceRejection::BadScale:
      return "bad_scale";
    case GuidanceRejection::NonFinite:
      return "non_finite";
    case GuidanceRejection::Replayed:
      return "replayed";
    case GuidanceRejection::OutOfWindow:
      return "out_of_window";
    case GuidanceRejection::StaleSource:
      return "stale_source";
  }
  return "?";
}

GuidanceStamp GuidanceStamp::fromSec(double seconds)
{
  if (!(seconds >= 0) || !std::isfinite(seconds) || seconds >= 4294967296.0)
    throw Error("", "stamp", "time " + std::to_string(seconds) + " s is outside 0..2^32 s");
  GuidanceStamp s;
  double whole = std::floor(seconds);
  double nsec = std::round((seconds - whole) * 1e9);
  if (nsec >= 1e9)
  {
    whole += 1;
    nsec -= 1e9;
  }
  s.sec = static_cast<uint32_t>(whole);
  s.nsec = static_cast<uint32_t>(nsec);
  return s;
}

std::array<uint8_t, 32> hmacSha256(const uint8_t* key, size_t key_size, const uint8_t* data, size_t size)
{
  std::array<uint8_t, 32> out{};
  unsigned int len = 0;
  static const uint8_t empty = 0;
  if (!HMAC(EVP_sha256(), key_size ? key : &empty, static_cast<int>(key_size), size ? data : &empty, size, out.data(),
            &len) ||
      len != out.size())
    throw Error("", "auth_tag", "OpenSSL HMAC-SHA256 failed");
  return out;
}

std::vector<uint8_t> guidanceSigningBytes(const LatentGuidance& msg)
{
  std::vector<uint8_t> b(kSigningContext, kSigningContext + sizeof(kSigningContext) - 1);
  b.reserve(sizeof(kSigningContext) + 64 + msg.frame_id.size() + msg.model_fingerprint.size() +
            2 * msg.layer_indices.size() + msg.payload.size());
  putU32(b, msg.stamp.sec);
  putU32(b, msg.stamp.nsec);
  putString(b, msg.frame_id);
  putU32(b, msg.sequence);
  putU32(b, msg.source_stamp.sec);
  putU32(b, msg.source_stamp.nsec);
  putString(b, msg.model_fingerprint);
  putU32(b, static_cast<uint32_t>(msg.layer_indices.size()));
  for (uint16_t l : msg.layer_indices)
    putU16(b, l);
  putU32(b, msg.dim);
  b.push_back(msg.encoding);
  putU32(b, floatBits(msg.scale));
  putBytes(b, msg.payload.data(), msg.payload.size());
  return b;
}

std::array<uint8_t, 32> guidanceTag(const LatentGuidance& msg, const GuidanceKey& key)
{
  if (key.bytes.empty())
    throw Error("", "guidance key", "empty key");
  const std::vector<uint8_t> b = guidanceSigningBytes(msg);
  return hmacSha256(key.bytes.data(), key.bytes.size(), b.data(), b.size());
}

bool guidanceTagValid(const LatentGuidance& msg, const GuidanceKey& key)
{
  const std::array<uint8_t, 32> want = guidanceTag(msg, key);
  return CRYPTO_memcmp(want.data(), msg.auth_tag.data(), want.size()) == 0;
}

GuidanceKey makeGuidanceKey(std::vector<uint8_t> bytes)
{
  if (bytes.size() < kMinKeyBytes)
    throw Error("", "guidance key",
                std::to_string(bytes.size()) + " bytes; at least " + std::to_string(kMinKeyBytes) + " are required");
  GuidanceKey key;
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest, &len, EVP_sha256(), nullptr) != 1)
    throw Error("", "guidance key", "OpenSSL SHA-256 failed");
  key.id = "sha256:" + hexOf(digest, 8);
  key.bytes = std::move(bytes);
  return key;
}

GuidanceKey loadGuidanceKey(const std::string& path, bool* world_readable)
{
  std::ifstream in(path);
  if (!in)
    throw Error(path, "", "cannot open the guidance key file: " + std::string(std::strerror(errno)));
  std::vector<uint8_t> bytes;
  std::string line;
  int line_no = 0, pending = -1;
  while (std::getline(in, line))
  {
    ++line_no;
    const size_t first = line.find_first_not_of(" \t\r\f\v");
    if (first == std::string::npos || line[first] == '#')
      continue;
    for (size_t i = first; i < line.size(); ++i)
    {
      const char c = line[i];
      if (c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v')
        continue;
      const int d = hexDigit(c);
      if (d < 0)
        throw Error(path, "line " + std::to_string(line_no),
                    "character " + std::to_string(i + 1) + " is not a hex digit (the key file holds hex text)");
      if (pending < 0)
        pending = d;
      else
      {
        bytes.push_back(static_cast<uint8_t>(pending << 4 | d));
        pending = -1;
      }
    }
  }
  if (in.bad())
    throw Error(path, "", "read error");
  if (pending >= 0)
    throw Error(path, "", "odd number of hex digits (two per key byte)");
  if (bytes.size() < kMinKeyBytes)
    throw Error(path, "",
                "key of " + std::to_string(bytes.size()) + " bytes; at least " + std::to_string(kMinKeyBytes) + " (" +
                    std::to_string(2 * kMinKeyBytes) + " hex digits) are required");
  if (world_readable)
  {
    struct stat st;
    *world_readable = ::stat(path.c_str(), &st) == 0 && (st.st_mode & S_IROTH);
  }
  return makeGuidanceKey(std::move(bytes));
}

size_t guidancePayloadBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding)
{
  const size_t n = static_cast<size_t>(num_latents) * static_cast<size_t>(dim);
  switch (encoding)
  {
    case GuidanceEncoding::Float32:
      return 4 * n;
    case GuidanceEncoding::Float16:
      return 2 * n;
    case GuidanceEncoding::Int8:
      return n + (num_latents > 1 ? 4 * static_cast<size_t>(num_latents) : 0);
  }
  return 0;
}

size_t guidanceSerializedBytes(const LatentGuidance& msg)
{
  // header (seq u32, stamp 2 u32, frame_id u32 + chars), sequence, source_stamp, fingerprint,
  // layer_indices, dim, encoding, scale, payload, auth_tag (u32 length + 32 bytes).
  return 4 + 8 + 4 + msg.frame_id.size() + 4 + 8 + 4 + msg.model_fingerprint.size() + 4 + 2 * msg.layer_indices.size() +
         4 + 1 + 4 + 4 + msg.payload.size() + 4 + kGuidanceTagBytes;
}

size_t guidanceMessageBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding, size_t num_layers,
                            size_t fingerprint_chars, size_t frame_id_chars)
{
  return 85 + frame_id_chars + fingerprint_chars + 2 * num_layers + guidancePayloadBytes(num_latents, dim, encoding);
}

LatentGuidance encodeGuidance(const torch::Tensor& z_inf, GuidanceEncoding encoding, const GuidanceMeta& meta,
                              const GuidanceKey& key)
{
  if (key.bytes.empty())
    throw Error("", "guidance key", "empty key; cannot sign guidance");
  if (!z_inf.defined() || z_inf.dim() != 2 || z_inf.scalar_type() != torch::kFloat32 || z_inf.size(0) < 1 ||
      z_inf.size(1) < 1)
    throw Error("", "z_inf",
                "expected float32 [M, H] with M, H >= 1, got " +
                    std::string(z_inf.defined() ? c10::toString(z_inf.scalar_type()) : "undefined") + " " +
                    (z_inf.defined() ? c10::str(z_inf.sizes()) : std::string()));
  const torch::Tensor z = z_inf.detach().to(torch::kCPU).contiguous();
  const int64_t m = z.size(0), h = z.size(1);
  if (m * h > int64_t{0xFFFFFFFF})
    throw Error("", "z_inf", "too many values for the uint32 dim field");
  if (!torch::isfinite(z).all().item<bool>())
    throw Error("", "z_inf", "latent holds NaN or Inf; refusing to send it");
  LatentGuidance msg;
  msg.stamp = meta.stamp;
  msg.frame_id = meta.frame_id;
  msg.sequence = meta.sequence;
  msg.source_stamp = meta.source_stamp;
  msg.model_fingerprint = meta.model_fingerprint;
  for (int64_t l : meta.layer_indices)
  {
    if (l < 0 || l > 0xFFFF)
      throw Error("", "layer_indices", "layer " + std::to_string(l) + " does not fit uint16");
    msg.layer_indices.push_back(static_cast<uint16_t>(l));
  }
  msg.dim = static_cast<uint32_t>(m * h);
  msg.encoding = static_cast<uint8_t>(encoding);
  msg.scale = 1.0f;
  const float* p = z.data_ptr<float>();
  const size_t n = static_cast<size_t>(m * h);
  msg.payload.reserve(guidancePayloadBytes(m, h, encoding));
  switch (encoding)
  {
    case GuidanceEncoding::Float32:
      for (size_t i = 0; i < n; ++i)
        putU32(msg.payload, floatBits(p[i]));
      break;
    case GuidanceEncoding::Float16:
      for (size_t i = 0; i < n; ++i)
      {
        const c10::Half v(p[i]);  // round to nearest even
        if (std::isinf(static_cast<float>(v)))
          throw Error("", "z_inf",
                      "value " + std::to_string(p[i]) + " at index " + std::to_string(i) +
                          " is outside the float16 range (|z| <= 65504); use float32 or int8");
        msg.payload.push_back(static_cast<uint8_t>(v.x & 0xff));
        msg.payload.push_back(static_cast<uint8_t>(v.x >> 8));
      }
      break;
    case GuidanceEncoding::Int8:
    {
      std::vector<float> scales(static_cast<size_t>(m));
      for (int64_t r = 0; r < m; ++r)
      {
        float max_abs = 0.0f;
        for (int64_t i = 0; i < h; ++i)
          max_abs = std::max(max_abs, std::abs(p[r * h + i]));
        scales[static_cast<size_t>(r)] = max_abs / 127.0f;
      }
      if (m == 1)
        msg.scale = scales[0];
      else
      {
        msg.scale = 0.0f;
        for (float s : scales)
          putU32(msg.payload, floatBits(s));
      }
      for (int64_t r = 0; r < m; ++r)
      {
        const double s = scales[static_cast<size_t>(r)];
        for (int64_t i = 0; i < h; ++i)
        {
          const double q = s > 0 ? std::round(static_cast<double>(p[r * h + i]) / s) : 0.0;
          const int8_t qi = static_cast<int8_t>(std::max(-127.0, std::min(127.0, q)));
          msg.payload.push_back(static_cast<uint8_t>(qi));
        }
      }
      break;
    }
    default:
      throw Error("", "encoding", "unknown guidance encoding " + std::to_string(static_cast<int>(encoding)));
  }
  msg.auth_tag = guidanceTag(msg, key);
  return msg;
}

GuidanceDecodeResult decodeGuidance(const LatentGuidance& msg, const GuidanceExpectation& expected)
{
  if (expected.num_latents < 1 || expected.dim < 1)
    throw Error("", "guidance expectation", "num_latents and dim must be positive");
  if (msg.encoding > static_cast<uint8_t>(GuidanceEncoding::Int8))
    return reject(GuidanceRejection::UnknownEncoding,
                  "encoding: unknown value " + std::to_string(msg.encoding) + " (0 float32, 1 float16, 2 int8)");
  const auto encoding = static_cast<GuidanceEncoding>(msg.encoding);
  if (msg.model_fingerprint != expected.model_fingerprint)
    return reject(GuidanceRejection::FingerprintMismatch, "model_fingerprint: '" + msg.model_fingerprint +
                                                              "' is not the model this ego was trained with ('" +
                                                              expected.model_fingerprint + "')");
  if (!expected.layer_indices.empty())
  {
    std::vector<int64_t> got(msg.layer_indices.begin(), msg.layer_indices.end());
    if (got != expected.layer_indices)
      return reject(GuidanceRejection::LayerMismatch,
                    "layer_indices: " + layersText(got) + ", expected " + layersText(expected.layer_indices));
  }
  const int64_t m = expected.num_latents, h = expected.dim;
  if (static_cast<int64_t>(msg.dim) != m * h)
    return reject(GuidanceRejection::WrongDim, "dim: " + std::to_string(msg.dim) + " values, expected " +
                                                   std::to_string(m) + " x " + std::to_string(h) + " = " +
                                                   std::to_string(m * h));
  const size_t want = guidancePayloadBytes(m, h, encoding);
  if (msg.payload.size() != want)
    return reject(GuidanceRejection::WrongPayloadSize, "payload: " + std::to_string(msg.payload.size()) +
                                                           " bytes, expected " + std::to_string(want) + " for " +
                                                           encodingName(encoding));
  torch::Tensor z = torch::empty({m, h}, torch::kFloat32);
  float* out = z.data_ptr<float>();
  const uint8_t* p = msg.payload.data();
  const size_t n = static_cast<size_t>(m * h);
  switch (encoding)
  {
    case GuidanceEncoding::Float32:
      for (size_t i = 0; i < n; ++i)
        out[i] = bitsFloat(getU32(p + 4 * i));
      break;
    case GuidanceEncoding::Float16:
      for (size_t i = 0; i < n; ++i)
        out[i] = static_cast<float>(
            c10::Half(static_cast<uint16_t>(p[2 * i] | (p[2 * i + 1] << 8)), c10::Half::from_bits()));
      break;
    case GuidanceEncoding::Int8:
    {
      std::vector<float> scales;
      const uint8_t* q = p;
      if (m == 1)
      {
        if (!std::isfinite(msg.scale) || msg.scale < 0)
          return reject(GuidanceRejection::BadScale,
                        "scale: " + std::to_string(msg.scale) + " is not a finite non-negative int8 scale");
        scales.push_back(msg.scale);
      }
      else
      {
        if (msg.scale != 0.0f)
          return reject(GuidanceRejection::BadScale, "scale: " + std::to_string(msg.scale) +
                                                         ", must be 0 when M > 1 (per-vector scales in the payload)");
        for (int64_t r = 0; r < m; ++r)
        {
          const float s = bitsFloat(getU32(p + 4 * r));
          if (!std::isfinite(s) || s < 0)
            return reject(GuidanceRejection::BadScale, "payload: per-vector scale " + std::to_string(r) + " = " +
                                                           std::to_string(s) + " is not finite and non-negative");
          scales.push_back(s);
        }
        q = p + 4 * m;
      }
      for (int64_t r = 0; r < m; ++r)
        for (int64_t i = 0; i < h; ++i)
          out[r * h + i] = scales[static_cast<size_t>(r)] * static_cast<float>(static_cast<int8_t>(q[r * h + i]));
      break;
    }
  }
  for (size_t i = 0; i < n; ++i)
    if (!std::isfinite(out[i]))
      return reject(GuidanceRejection::NonFinite, "payload: value " + std::to_string(i) + " (vector " +
                                                      std::to_string(static_cast<int64_t>(i) / h) + ") is " +
                                                      std::to_string(out[i]));
  GuidanceDecodeResult ok;
  ok.z = z;
  return ok;
}

uint64_t GuidanceCounters::totalRejected() const
{
  uint64_t n = 0;
  for (uint64_t r : rejected)
    n += r;
  return n;
}

GuidanceVerifier::GuidanceVerifier(GuidanceKey key, GuidanceExpectation expected, ReplayWindowConfig cfg)
    : key_(std::move(key)), expected_(std::move(expected)), cfg_(cfg)
{
  if (key_.bytes.size() < kMinKeyBytes)
    throw Error("", "guidance key",
                std::to_string(key_.bytes.size()) + " bytes; at least " + std::to_string(kMinKeyBytes) + " required");
  if (cfg_.window < 1 || cfg_.window > kMaxWindow)
    throw Error("", "replay window", "window " + std::to_string(cfg_.window) + " outside 1..64");
  if (!(cfg_.source_horizon_s >= 0) || !std::isfinite(cfg_.source_horizon_s))
    throw Error("", "replay window", "source_horizon_s must be finite and >= 0");
  if (cfg_.max_streams < 1)
    throw Error("", "replay window", "max_streams must be >= 1");
  if (expected_.num_latents < 1 || expected_.dim < 1)
    throw Error("", "guidance expectation", "num_latents and dim must be positive");
}

GuidanceCounters GuidanceVerifier::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

void GuidanceVerifier::reset()
{
  std::lock_guard<std::mutex> lock(mutex_);
  streams_.clear();
}

GuidanceDecodeResult GuidanceVerifier::verify(const LatentGuidance& msg)
{
  // Tag and content checks need no state: outside the lock.
  GuidanceDecodeResult result;
  if (!guidanceTagValid(msg, key_))
    result = reject(GuidanceRejection::BadTag, "auth_tag: HMAC-SHA256 does not match the message under key " + key_.id +
                                                   " (forged, corrupted or another key)");
  else
    result = decodeGuidance(msg, expected_);

  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.received;
  if (!result.ok())
  {
    ++counters_.rejected[static_cast<size_t>(result.rejection)];
    return result;
  }
  const auto id = std::make_pair(msg.frame_id, msg.model_fingerprint);
  const double source = msg.source_stamp.toSec();
  const uint64_t use = counters_.accepted + 1;
  auto it = streams_.find(id);
  auto fail = [&](GuidanceRejection r, const std::string& reason)
  {
    ++counters_.rejected[static_cast<size_t>(r)];
    return reject(r, reason);
  };
  if (it == streams_.end())
  {
    if (streams_.size() >= cfg_.max_streams)
    {
      auto oldest =
          std::min_element(streams_.begin(), streams_.end(),
                           [](const auto& a, const auto& b) { return a.second.last_use < b.second.last_use; });
      streams_.erase(oldest);
    }
    streams_[id] = Stream{msg.sequence, 1, source, -1.0, use};
  }
  else
  {
    Stream& st = it->second;
    if (source < st.newest_source - cfg_.source_horizon_s)
      return fail(GuidanceRejection::StaleSource,
                  "source_stamp: " + std::to_string(source) + " s is " + std::to_string(st.newest_source - source) +
                      " s older than the newest accepted guidance of this stream (" + std::to_string(st.newest_source) +
                      " s); horizon " + std::to_string(cfg_.source_horizon_s) + " s");
    if (source <= st.restart_floor)
      return fail(GuidanceRejection::StaleSource, "source_stamp: " + std::to_string(source) +
                                                      " s is from before the producer restarted its sequence "
                                                      "numbers (its newest stamp then: " +
                                                      std::to_string(st.restart_floor) + " s)");
    if (msg.sequence > st.newest)
    {
      const uint64_t shift = msg.sequence - st.newest;
      st.seen = shift >= 64 ? 1 : (st.seen << shift) | 1;
      st.newest = msg.sequence;
    }
    else
    {
      const uint64_t behind = st.newest - msg.sequence;
      if (behind >= cfg_.window)
      {
        if (!(cfg_.accept_producer_restart && source > st.newest_source))
          return fail(GuidanceRejection::OutOfWindow, "sequence: " + std::to_string(msg.sequence) + " is " +
                                                          std::to_string(behind) + " behind the newest accepted (" +
                                                          std::to_string(st.newest) + "), outside the window of " +
                                                          std::to_string(cfg_.window));
        // A restarted producer (its newest source stamp): begin the window again.
        ++counters_.producer_restarts;
        st.restart_floor = st.newest_source;
        st.newest = msg.sequence;
        st.seen = 1;
      }
      else
      {
        const uint64_t bit = uint64_t{1} << behind;
        if (st.seen & bit)
          return fail(GuidanceRejection::Replayed,
                      "sequence: " + std::to_string(msg.sequence) + " was accepted before (replayed or duplicated)");
        st.seen |= bit;
      }
    }
    st.newest_source = std::max(st.newest_source, source);
    st.last_use = use;
  }
  ++counters_.accepted;
  return result;
}

}  // namespace model
}  // namespace dh_vlm
