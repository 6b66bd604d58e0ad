// Guidance acceptance and freshness (see include/dh_vlm/cooperative/guidance_gate.h).
#include "dh_vlm/cooperative/guidance_gate.h"

#include "dh_vlm/common/error.h"

#include <cmath>
#include <cstdio>

namespace dh_vlm
{
namespace cooperative
{
const char* fallbackReasonName(FallbackReason reason)
{
  switch (reason)
  {
    case FallbackReason::None:
      return "none";
    case FallbackReason::NoGuidance:
      return "no_guidance";
    case FallbackReason::Stale:
      return "stale";
    case FallbackReason::OnlyNewer:
      return "only_newer";
  }
  return "unknown";
}

GuidanceGate::GuidanceGate(model::GuidanceKey key, model::GuidanceExpectation expected, GuidanceGateConfig config,
                           model::ReplayWindowConfig replay)
    : verifier_(std::move(key), std::move(expected), replay), config_(config)
{
  if (!(config_.max_age_s >= 0.0) || !std::isfinite(config_.max_age_s))
  {
    throw Error("", "max_guidance_age", "must be a finite number >= 0 s");
  }
  if (config_.history < 1)
  {
    throw Error("", "guidance_history", "must be >= 1");
  }
}

model::GuidanceDecodeResult GuidanceGate::offer(const model::LatentGuidance& msg)
{
  model::GuidanceDecodeResult r = verifier_.verify(msg);
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.received;
  if (!r.ok())
  {
    ++counters_.rejected[model::rejectionName(r.rejection)];
    return r;
  }
  ++counters_.accepted;
  const double t = msg.source_stamp.toSec();
  if (!history_.empty() && t < history_.back().source_stamp - config_.restart_gap_s)
  {
    history_.clear();
    ++counters_.restarts;
  }
  // Keep the history sorted by source stamp (a reordering link may deliver out of order).
  auto it = history_.end();
  while (it != history_.begin() && std::prev(it)->source_stamp > t)
  {
    --it;
  }
  history_.insert(it, Entry{t, msg.sequence, r.z});
  while (history_.size() > config_.history)
  {
    history_.pop_front();
  }
  return r;
}

GuidanceSelection GuidanceGate::select(double frame_stamp)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.frames;
  if (last_frame_ >= 0.0 && frame_stamp < last_frame_ - config_.restart_gap_s)
  {
    history_.clear();
    verifier_.reset();
    ++counters_.restarts;
  }
  last_frame_ = frame_stamp;
  GuidanceSelection s;
  const Entry* best = nullptr;
  for (auto it = history_.rbegin(); it != history_.rend(); ++it)
  {
    if (it->source_stamp <= frame_stamp)
    {
      best = &*it;
      break;
    }
  }
  char buf[160];
  if (best == nullptr)
  {
    s.reason = history_.empty() ? FallbackReason::NoGuidance : FallbackReason::OnlyNewer;
    if (!history_.empty())
    {
      std::snprintf(buf, sizeof(buf), "the oldest accepted guidance (source %.3f s) is newer than the frame (%.3f s)",
                    history_.front().source_stamp, frame_stamp);
      s.detail = buf;
    }
    else
    {
      s.detail = "no guidance accepted yet";
    }
  }
  else
  {
    const double age = frame_stamp - best->source_stamp;
    if (age > config_.max_age_s)
    {
      s.reason = FallbackReason::Stale;
      std::snprintf(buf, sizeof(buf), "freshest usable guidance (sequence %u) is %.3f s old > %.3f s",
                    static_cast<unsigned>(best->sequence), age, config_.max_age_s);
      s.detail = buf;
    }
    else
    {
      s.reason = FallbackReason::None;
      s.choice = GuidanceChoice{best->z, best->sequence, best->source_stamp, age};
    }
  }
  if (s.choice)
  {
    ++counters_.frames_cooperative;
  }
  else
  {
    ++counters_.frames_ego_only[fallbackReasonName(s.reason)];
  }
  return s;
}

void GuidanceGate::countMalformed(const std::string& reason)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ++counters_.received;
  ++counters_.rejected[reason];
}

GuidanceGateCounters GuidanceGate::counters() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  return counters_;
}

}  // namespace cooperative
}  // namespace dh_vlm
