// LatentGuidance without libtorch: the ROS-free mirror of msg/LatentGuidance.msg, field for
// field, so that the ROS conversions (dh_vlm_ros) can carry it without loading the model
// library. The codec that fills and checks it is model/guidance_codec.h.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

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

// ros::Time without ROS: whole seconds and nanoseconds.
struct GuidanceStamp
{
  uint32_t sec = 0;
  uint32_t nsec = 0;
  static GuidanceStamp fromSec(double seconds);  // seconds >= 0 (guidance_codec.cpp)
  double toSec() const
  {
    return static_cast<double>(sec) + 1e-9 * static_cast<double>(nsec);
  }
};
inline bool operator==(const GuidanceStamp& a, const GuidanceStamp& b)
{
  return a.sec == b.sec && a.nsec == b.nsec;
}
inline bool operator!=(const GuidanceStamp& a, const GuidanceStamp& b)
{
  return !(a == b);
}

// Length of the HMAC-SHA256 authentication tag (bytes).
constexpr size_t kGuidanceTagBytes = 32;

// Field for field msg/LatentGuidance.msg (header as stamp + frame_id; its seq is ROS's and is
// neither carried here nor authenticated).
struct LatentGuidance
{
  GuidanceStamp stamp;                                // publication time (s)
  std::string frame_id;                               // infrastructure_lidar
  uint32_t sequence = 0;                              // stream sequence number
  GuidanceStamp source_stamp;                         // sensor stamp of the described infrastructure frame
  std::string model_fingerprint;                      // producing model (fingerprint.h)
  std::vector<uint16_t> layer_indices;                // HLA layer set, 0-based
  uint32_t dim = 0;                                   // number of latent values, M H
  uint8_t encoding = 0;                               // GuidanceEncoding
  float scale = 1.0f;                                 // int8 with M = 1: dequantisation scale; guidance_codec.h
  std::vector<uint8_t> payload;                       // layout: guidance_codec.h
  std::array<uint8_t, kGuidanceTagBytes> auth_tag{};  // HMAC-SHA256, guidance_codec.h
};

}  // namespace model
}  // namespace dh_vlm
