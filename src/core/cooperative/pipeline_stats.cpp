// Sliding-window rate and latency percentiles (see include/dh_vlm/cooperative/pipeline_stats.h).
#include "dh_vlm/cooperative/pipeline_stats.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace cooperative
{
double percentile(std::vector<double> values, double p)
{
  if (values.empty())
  {
    return 0.0;
  }
  std::sort(values.begin(), values.end());
  const double pos = std::clamp(p, 0.0, 100.0) / 100.0 * static_cast<double>(values.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, values.size() - 1);
  const double f = pos - static_cast<double>(lo);
  return values[lo] + f * (values[hi] - values[lo]);
}

void StreamStats::add(double now_s, double latency_s)
{
  std::lock_guard<std::mutex> lock(mutex_);
  // Time going backwards (a bag loop on sim time) starts the window again.
  if (!events_.empty() && now_s < events_.back().first)
  {
    events_.clear();
  }
  events_.emplace_back(now_s, latency_s);
  while (events_.size() > window_)
  {
    events_.pop_front();
  }
  ++total_;
}

StreamSummary StreamStats::summary() const
{
  std::lock_guard<std::mutex> lock(mutex_);
  StreamSummary s;
  s.events = events_.size();
  s.total = total_;
  if (events_.size() >= 2)
  {
    const double span = events_.back().first - events_.front().first;
    if (span > 0.0)
    {
      s.rate_hz = static_cast<double>(events_.size() - 1) / span;
    }
  }
  std::vector<double> lat;
  lat.reserve(events_.size());
  for (const auto& e : events_)
  {
    lat.push_back(e.second);
  }
  s.latency_p50_s = percentile(lat, 50);
  s.latency_p90_s = percentile(lat, 90);
  s.latency_p99_s = percentile(lat, 99);
  s.latency_max_s = lat.empty() ? 0.0 : *std::max_element(lat.begin(), lat.end());
  return s;
}

void StreamStats::clear()
{
  std::lock_guard<std::mutex> lock(mutex_);
  events_.clear();
}

}  // namespace cooperative
}  // namespace dh_vlm
