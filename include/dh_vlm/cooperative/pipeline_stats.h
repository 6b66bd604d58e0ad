// Rate and latency of one output stream over a sliding window of its last events, for the
// nodelets' diagnostic_updater status (rate, latency percentiles) and the pipeline summary.
#pragma once

#include <cstddef>
#include <deque>
#include <mutex>
#include <vector>

namespace dh_vlm
{
namespace cooperative
{
struct StreamSummary
{
  std::size_t events = 0;  // in the window
  long total = 0;          // since start
  double rate_hz = 0.0;    // (events - 1) / (last - first event time) over the window
  double latency_p50_s = 0.0;
  double latency_p90_s = 0.0;
  double latency_p99_s = 0.0;
  double latency_max_s = 0.0;
};

// Percentile p in [0, 100] of `values` by linear interpolation between the order statistics
// (numpy's default); 0 for an empty list.
double percentile(std::vector<double> values, double p);

class StreamStats
{
public:
  explicit StreamStats(std::size_t window = 200) : window_(window) {}
  // One output at time `now_s` (s, the clock the rate is measured on) with its latency (s).
  void add(double now_s, double latency_s);
  StreamSummary summary() const;
  void clear();

private:
  std::size_t window_;
  mutable std::mutex mutex_;
  std::deque<std::pair<double, double>> events_;  // (time, latency)
  long total_ = 0;
};

}  // namespace cooperative
}  // namespace dh_vlm
