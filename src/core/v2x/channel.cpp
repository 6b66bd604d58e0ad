// V2X link model and byte-rate meter (see include/dh_vlm/v2x/channel.h).
#include "dh_vlm/v2x/channel.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace v2x
{
namespace
{
void requireRange(double v, double lo, double hi, const char* field)
{
  if (!(v >= lo && v <= hi))
    throw Error("", field, std::to_string(v) + " is outside " + std::to_string(lo) + ".." + std::to_string(hi));
}
}  // namespace

void validate(const ChannelConfig& c)
{
  requireRange(c.loss, 0, 1, "loss");
  requireRange(c.latency_s, 0, 1e6, "latency_s");
  requireRange(c.jitter_s, 0, 1e6, "jitter_s");
  requireRange(c.bandwidth_bps, 0, 1e15, "bandwidth_bps");
  requireRange(c.burst_enter, 0, 1, "burst_enter");
  requireRange(c.burst_exit, 0, 1, "burst_exit");
  requireRange(c.burst_loss, 0, 1, "burst_loss");
  if (c.burst_enter > 0 && c.burst_exit <= 0)
    throw Error("", "burst_exit", "must be > 0 when burst_enter > 0 (the burst would never end)");
}

const char* dropReasonName(DropReason reason)
{
  switch (reason)
  {
    case DropReason::None:
      return "none";
    case DropReason::Loss:
      return "loss";
    case DropReason::QueueFull:
      return "queue_full";
  }
  return "?";
}

ChannelModel::ChannelModel(const ChannelConfig& config, uint64_t seed) : config_(config), rng_(seed)
{
  validate(config_);
}

void ChannelModel::setConfig(const ChannelConfig& config)
{
  validate(config);
  config_ = config;
}

double ChannelModel::uniform()
{
  return static_cast<double>(rng_() >> 11) * 0x1.0p-53;
}

void ChannelModel::drainQueue(double time_s)
{
  while (!in_transmission_.empty() && in_transmission_.front().first <= time_s)
  {
    queued_bytes_ -= in_transmission_.front().second;
    in_transmission_.pop_front();
  }
}

size_t ChannelModel::queuedBytes(double time_s)
{
  drainQueue(std::max(time_s, last_time_));
  return queued_bytes_;
}

Transmission ChannelModel::send(double time_s, size_t bytes)
{
  const double t = std::max(time_s, last_time_);
  last_time_ = t;
  // The draws first, always three, so that the stream does not depend on the outcome.
  const double u_chain = uniform(), u_loss = uniform(), u_jitter = uniform();

  Transmission out;
  out.offered_s = t;
  ++counters_.offered;
  counters_.bytes_offered += bytes;

  if (config_.burst_enter > 0)
    bad_state_ = bad_state_ ? !(u_chain < config_.burst_exit) : u_chain < config_.burst_enter;
  else
    bad_state_ = false;

  drainQueue(t);
  const bool limited = config_.bandwidth_bps > 0;
  if (limited && config_.queue_limit_bytes > 0 && queued_bytes_ + bytes > config_.queue_limit_bytes)
  {
    out.drop = DropReason::QueueFull;
    out.sent_s = t;
    ++counters_.queue_dropped;
    return out;
  }
  const double start = std::max(t, link_free_s_);
  const double end = limited ? start + 8.0 * static_cast<double>(bytes) / config_.bandwidth_bps : t;
  if (limited)
  {
    link_free_s_ = end;
    if (end > t)
    {
      in_transmission_.emplace_back(end, bytes);
      queued_bytes_ += bytes;
    }
  }
  out.sent_s = end;
  counters_.bytes_sent += bytes;

  const double p_loss = bad_state_ ? config_.burst_loss : config_.loss;
  if (u_loss < p_loss)
  {
    out.drop = DropReason::Loss;
    ++counters_.lost;
    return out;
  }
  const double delay = std::max(0.0, config_.latency_s + (2.0 * u_jitter - 1.0) * config_.jitter_s);
  double delivery = end + delay;
  if (!config_.reorder)
    delivery = std::max(delivery, last_delivery_s_);
  last_delivery_s_ = std::max(last_delivery_s_, delivery);
  out.delivery_s = delivery;
  ++counters_.delivered;
  counters_.bytes_delivered += bytes;
  return out;
}

ByteRate::ByteRate(double window_s) : window_s_(window_s)
{
  if (!(window_s > 0) || !std::isfinite(window_s))
    throw Error("", "window_s", "byte-rate window must be a positive number of seconds");
}

void ByteRate::add(double time_s, size_t bytes)
{
  if (!any_)
  {
    first_s_ = time_s;
    any_ = true;
  }
  recent_.emplace_back(time_s, bytes);
  recent_bytes_ += bytes;
  total_bytes_ += bytes;
}

double ByteRate::bitsPerSecond(double time_s)
{
  while (!recent_.empty() && recent_.front().first <= time_s - window_s_)
  {
    recent_bytes_ -= recent_.front().second;
    recent_.pop_front();
  }
  return 8.0 * static_cast<double>(recent_bytes_) / window_s_;
}

double ByteRate::overallBitsPerSecond(double time_s) const
{
  const double span = time_s - first_s_;
  return any_ && span > 0 ? 8.0 * static_cast<double>(total_bytes_) / span : 0.0;
}

}  // namespace v2x
}  // namespace dh_vlm
