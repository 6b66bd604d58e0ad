// The ego's one place of guidance acceptance (issue 14): every LatentGuidance the vehicle
// receives is verified and decoded on arrival by model::GuidanceVerifier (HMAC-SHA256 tag with
// the shared key, fingerprint, layers, size, encoding, values, replay window), the
// accepted ones are kept with their source stamps, and each vehicle frame asks for the
// freshest one that describes a moment at or before it:
//   usable(frame) = accepted, source_stamp <= frame stamp, frame stamp - source_stamp <= max_age_s.
// A guidance newer than the frame (source_stamp > frame stamp: it arrived before the frame was
// processed but describes a later instant) is never used for that frame. Every outcome is
// counted: rejections by reason, frames cooperative / without guidance / with only stale or only
// newer guidance.
// When the frames' clock jumps back by more than restart_gap_s (a bag loop), the history and
// the verifier's replay state are reset, so that the replayed sequence's guidance is accepted.
//
// Thread-safe: offer() runs in the subscriber callback, select() on the model's worker thread.
#pragma once

#include "dh_vlm/model/guidance_codec.h"

#include <torch/types.h>
#include <torch/utils.h>

#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>

namespace dh_vlm
{
namespace cooperative
{
struct GuidanceGateConfig
{
  double max_age_s = 0.5;   // s: older guidance is stale for a frame
  std::size_t history = 8;  // accepted guidance messages kept (newest)
  // A source stamp this far before the newest accepted one (s) means the stream restarted (a
  // bag loop): the history is cleared.
  double restart_gap_s = 2.0;
};

// Why a frame plans ego-only (or None when it is cooperative).
enum class FallbackReason
{
  None,
  NoGuidance,  // nothing accepted yet (or the history was cleared)
  Stale,       // the freshest usable one is older than max_age_s
  OnlyNewer,   // every accepted guidance describes a later instant than the frame
};
const char* fallbackReasonName(FallbackReason reason);  // "none", "no_guidance", "stale", "only_newer"

struct GuidanceChoice
{
  torch::Tensor z;          // z_inf [M, H] float32
  uint32_t sequence = 0;    // LatentGuidance.sequence
  double source_stamp = 0;  // s
  double age_s = 0;         // frame stamp - source_stamp, in [0, max_age_s]
};

struct GuidanceSelection
{
  std::optional<GuidanceChoice> choice;  // empty: ego-only
  FallbackReason reason = FallbackReason::NoGuidance;
  std::string detail;  // e.g. "freshest usable guidance 0.62 s old > 0.50 s"
};

struct GuidanceGateCounters
{
  long received = 0;
  long accepted = 0;
  std::map<std::string, long> rejected;  // by rejection name (guidance_codec.h)
  long frames = 0;
  long frames_cooperative = 0;
  std::map<std::string, long> frames_ego_only;  // by fallbackReasonName
  long restarts = 0;
};

class GuidanceGate
{
public:
  GuidanceGate(model::GuidanceKey key, model::GuidanceExpectation expected, GuidanceGateConfig config,
               model::ReplayWindowConfig replay = {});

  // Verifies and decodes one received message; an accepted one joins the history. Never
  // throws on message content.
  model::GuidanceDecodeResult offer(const model::LatentGuidance& msg);
  // The guidance for the vehicle frame at frame_stamp (s).
  GuidanceSelection select(double frame_stamp);

  GuidanceGateCounters counters() const;
  model::GuidanceCounters verifierCounters() const
  {
    return verifier_.counters();
  }
  // A message that could not even be converted (e.g. a tag of the wrong length): counted
  // under `reason`.
  void countMalformed(const std::string& reason);
  const GuidanceGateConfig& config() const
  {
    return config_;
  }

private:
  struct Entry
  {
    double source_stamp;
    uint32_t sequence;
    torch::Tensor z;
  };
  model::GuidanceVerifier verifier_;
  GuidanceGateConfig config_;
  double last_frame_ = -1.0;
  mutable std::mutex mutex_;
  std::deque<Entry> history_;  // ascending source_stamp
  GuidanceGateCounters counters_;
};

}  // namespace cooperative
}  // namespace dh_vlm
