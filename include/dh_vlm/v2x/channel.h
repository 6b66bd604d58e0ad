// A seeded model of one direction of a V2X link, ROS-free: per message a loss draw (Bernoulli,
// or Gilbert-Elliott bursts), a bandwidth-limited transmitter with a bounded queue, and a
// latency with jitter; plus a byte-rate meter for the bits-per-second figure. The
// dh_vlm/V2xChannel nodelet (ros/v2x_channel_ros.h) runs one per direction on real messages.
//
// Timing of a message of b bytes offered at time t (s, the caller's monotonic clock):
//   queue:     if bandwidth_bps > 0 and queue_limit_bytes > 0 and the bytes of the messages not
//              fully transmitted at t (the one on the air included), plus b, exceed
//              queue_limit_bytes: dropped (QueueFull, tail drop; the draws are still consumed);
//   transmit:  start = max(t, end of the previous transmission), end = start + 8 b / bandwidth_bps
//              (bandwidth_bps = 0: unlimited, end = t);
//   loss:      after transmission (a lost message used the air time): dropped with probability
//              `loss`, or in the burst state of the Gilbert-Elliott chain with `burst_loss`;
//   delivery:  end + latency_s + j, j uniform in [-jitter_s, +jitter_s], clamped so that the
//              delay end -> delivery is >= 0 (jitter_s > latency_s then raises the mean);
//              unless `reorder`, a message is never delivered before one offered earlier
//              (delivery = max(that, the previous delivery)): a FIFO link.
// Gilbert-Elliott (burst_enter > 0): a two-state chain stepped once per message before its loss
// draw, good -> bad with burst_enter, bad -> good with burst_exit; mean burst length
// 1 / burst_exit messages, stationary bad share burst_enter / (burst_enter + burst_exit).
// Every message consumes the same three uniform draws (chain, loss, jitter) whatever happens to
// it, so that one seed gives one outcome sequence for a given message train, and a config
// change does not shift the random stream.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <random>
#include <utility>

namespace dh_vlm
{
namespace v2x
{
struct ChannelConfig
{
  double loss = 0.0;             // drop probability per message in the good state, 0..1
  double latency_s = 0.0;        // one-way delay after transmission (s), >= 0
  double jitter_s = 0.0;         // half-width of the uniform delay jitter (s), >= 0
  double bandwidth_bps = 0.0;    // link rate (bit/s); 0: unlimited
  size_t queue_limit_bytes = 0;  // bytes waiting for the transmitter; 0: unbounded
  bool reorder = false;          // let jitter reorder messages (false: FIFO)
  double burst_enter = 0.0;      // Gilbert-Elliott p(good -> bad) per message; 0: Bernoulli loss only
  double burst_exit = 1.0;       // p(bad -> good) per message, > 0 when burst_enter > 0
  double burst_loss = 1.0;       // drop probability in the bad state, 0..1
};
// Throws dh_vlm::Error naming the field ("loss", "latency_s", ...) for a value outside its range.
void validate(const ChannelConfig& config);

enum class DropReason
{
  None,
  Loss,       // lost on the air (Bernoulli or burst)
  QueueFull,  // the transmit queue was full
};
const char* dropReasonName(DropReason reason);

struct Transmission
{
  DropReason drop = DropReason::None;
  double offered_s = 0;   // t as given (after clamping to the previous call's t)
  double sent_s = 0;      // end of transmission (offered_s for a QueueFull drop)
  double delivery_s = 0;  // when the receiver gets it; meaningless when dropped
  bool delivered() const
  {
    return drop == DropReason::None;
  }
};

struct ChannelCounters
{
  uint64_t offered = 0, delivered = 0, lost = 0, queue_dropped = 0;
  uint64_t bytes_offered = 0, bytes_sent = 0, bytes_delivered = 0;  // sent: transmitted (lost ones too)
};

class ChannelModel
{
public:
  // Throws as validate().
  ChannelModel(const ChannelConfig& config, uint64_t seed);

  // A message of `bytes` offered at time_s. Times must not go back: an earlier time than the
  // previous call's is taken as that one.
  Transmission send(double time_s, size_t bytes);

  // New settings from now on (dynamic reconfigure): the random stream, the queue and the burst
  // state go on. Throws as validate() and keeps the old settings then.
  void setConfig(const ChannelConfig& config);
  const ChannelConfig& config() const
  {
    return config_;
  }
  const ChannelCounters& counters() const
  {
    return counters_;
  }
  // Bytes of the messages not fully transmitted at time_s (>= the last send's time).
  size_t queuedBytes(double time_s);

private:
  double uniform();  // [0, 1), 53 bits of the engine
  void drainQueue(double time_s);

  ChannelConfig config_;
  std::mt19937_64 rng_;
  bool bad_state_ = false;
  double last_time_ = -1e300;
  double link_free_s_ = -1e300;
  double last_delivery_s_ = -1e300;
  std::deque<std::pair<double, size_t>> in_transmission_;  // (end of transmission, bytes)
  size_t queued_bytes_ = 0;
  ChannelCounters counters_;
};

// Bits per second over a sliding window and since the first byte counted.
class ByteRate
{
public:
  explicit ByteRate(double window_s = 1.0);  // window_s > 0 (dh_vlm::Error naming "window_s")
  void add(double time_s, size_t bytes);
  // 8 * bytes counted in (time_s - window_s, time_s], / window_s (time_s not before the last add).
  double bitsPerSecond(double time_s);
  // 8 * all bytes / (time_s - time of the first add); 0 before a positive span.
  double overallBitsPerSecond(double time_s) const;
  uint64_t totalBytes() const
  {
    return total_bytes_;
  }
  double window() const
  {
    return window_s_;
  }

private:
  double window_s_;
  std::deque<std::pair<double, size_t>> recent_;
  uint64_t recent_bytes_ = 0;
  uint64_t total_bytes_ = 0;
  double first_s_ = 0;
  bool any_ = false;
};

}  // namespace v2x
}  // namespace dh_vlm
