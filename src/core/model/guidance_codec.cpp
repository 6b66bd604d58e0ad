// Guidance codec: float32 / float16 / int8 payloads, CRC-32 tag, checked decoding.
#include "dh_vlm/model/guidance_codec.h"

#include <array>
#include <cmath>
#include <cstring>
#include <sstream>

#include <c10/util/Half.h>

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

const std::array<uint32_t, 256>& crcTable()
{
  static const std::array<uint32_t, 256> table = []
  {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i)
    {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k)
        c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  return table;
}

uint32_t crcU32(uint32_t crc, uint32_t v)
{
  uint8_t b[4] = {uint8_t(v), uint8_t(v >> 8), uint8_t(v >> 16), uint8_t(v >> 24)};
  return crc32(b, 4, crc);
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

double GuidanceStamp::toSec() const
{
  return static_cast<double>(sec) + 1e-9 * static_cast<double>(nsec);
}

uint32_t crc32(const uint8_t* data, size_t size, uint32_t crc)
{
  const auto& table = crcTable();
  uint32_t c = crc ^ 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i)
    c = table[(c ^ data[i]) & 0xff] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

uint32_t guidanceTag(const LatentGuidance& msg)
{
  uint32_t c = 0;
  c = crcU32(c, msg.sequence);
  c = crcU32(c, msg.source_stamp.sec);
  c = crcU32(c, msg.source_stamp.nsec);
  c = crcU32(c, static_cast<uint32_t>(msg.model_fingerprint.size()));
  c = crc32(reinterpret_cast<const uint8_t*>(msg.model_fingerprint.data()), msg.model_fingerprint.size(), c);
  c = crcU32(c, static_cast<uint32_t>(msg.layer_indices.size()));
  for (uint16_t l : msg.layer_indices)
  {
    uint8_t b[2] = {uint8_t(l), uint8_t(l >> 8)};
    c = crc32(b, 2, c);
  }
  c = crcU32(c, msg.dim);
  c = crc32(&msg.encoding, 1, c);
  c = crcU32(c, floatBits(msg.scale));
  c = crcU32(c, static_cast<uint32_t>(msg.payload.size()));
  return crc32(msg.payload.data(), msg.payload.size(), c);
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
  // layer_indices, dim, encoding, scale, payload, integrity_tag.
  return 4 + 8 + 4 + msg.frame_id.size() + 4 + 8 + 4 + msg.model_fingerprint.size() + 4 + 2 * msg.layer_indices.size() +
         4 + 1 + 4 + 4 + msg.payload.size() + 4;
}

size_t guidanceMessageBytes(int64_t num_latents, int64_t dim, GuidanceEncoding encoding, size_t num_layers,
                            size_t fingerprint_chars, size_t frame_id_chars)
{
  return 53 + frame_id_chars + fingerprint_chars + 2 * num_layers + guidancePayloadBytes(num_latents, dim, encoding);
}

LatentGuidance encodeGuidance(const torch::Tensor& z_inf, GuidanceEncoding encoding, const GuidanceMeta& meta)
{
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
  msg.integrity_tag = guidanceTag(msg);
  return msg;
}

GuidanceDecodeResult decodeGuidance(const LatentGuidance& msg, const GuidanceExpectation& expected)
{
  if (expected.num_latents < 1 || expected.dim < 1)
    throw Error("", "guidance expectation", "num_latents and dim must be positive");
  const uint32_t tag = guidanceTag(msg);
  if (tag != msg.integrity_tag)
  {
    std::ostringstream s;
    s << "integrity_tag: CRC-32 0x" << std::hex << msg.integrity_tag << " in the message, 0x" << tag
      << " computed over its fields";
    return reject(GuidanceRejection::BadTag, s.str());
  }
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

}  // namespace model
}  // namespace dh_vlm
