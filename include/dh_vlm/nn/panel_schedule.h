// The one work split of the packed-panel GEMM over threads, used by packedLinear and by the
// one-team forward alike: the panels of a matrix are cut into one contiguous range per
// thread, each thread works through its own range from the front (a few panels per claim,
// so that its weight reads stay one linear stream for the hardware prefetcher), and a thread
// that finishes early takes single panels from the back of the others' ranges, so that a
// core slowed by another tenant of a shared host does not hold the rest at the barrier.
// Every panel runs exactly once; which thread runs it does not change its result.
// (Measurements behind the choice over a shared counter: docs/benchmarks.md.)
#pragma once

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstdint>

namespace dh_vlm
{
namespace nn
{
class PanelSchedule
{
public:
  static constexpr int kMaxThreads = 64;
  static constexpr int64_t kClaim = 2;  // panels a thread takes from its own range at once

  // Splits [0, panels) into `threads` contiguous ranges (call before any thread runs).
  void reset(int64_t panels, int threads)
  {
    threads_ = std::max(1, std::min(threads, kMaxThreads));
    for (int i = 0; i < threads_; ++i)
      range_[i].store(pack(panels * i / threads_, panels * (i + 1) / threads_));
  }
  // Thread `id` (< the count given to reset): body(p0, p1) over its own range, then over what
  // is left of the others' (so that fewer threads than planned still cover every panel).
  template <typename F>
  void run(int id, const F& body)
  {
    for (;;)  // own range, from the front
    {
      uint64_t cur = range_[id].load();
      const int64_t lo = front(cur), hi = back(cur);
      if (lo >= hi)
        break;
      const int64_t take = std::min<int64_t>(kClaim, hi - lo);
      if (range_[id].compare_exchange_weak(cur, pack(lo + take, hi)))
        body(lo, lo + take);
    }
    for (int step = 1; step < threads_; ++step)  // the others' ranges, from the back
    {
      std::atomic<uint64_t>& other = range_[(id + step) % threads_];
      for (;;)
      {
        uint64_t cur = other.load();
        const int64_t lo = front(cur), hi = back(cur);
        if (lo >= hi)
          break;
        if (other.compare_exchange_weak(cur, pack(lo, hi - 1)))
          body(hi - 1, hi);
      }
    }
  }

private:
  static uint64_t pack(int64_t lo, int64_t hi)
  {
    return static_cast<uint64_t>(lo) << 32 | static_cast<uint64_t>(hi);
  }
  static int64_t front(uint64_t v)
  {
    return static_cast<int64_t>(v >> 32);
  }
  static int64_t back(uint64_t v)
  {
    return static_cast<int64_t>(v & 0xFFFFFFFFu);
  }
  int threads_ = 1;
  std::atomic<uint64_t> range_[kMaxThreads];
};

// body(p0, p1) over [0, panels) on the intra-op threads (at::get_num_threads()), split by a
// PanelSchedule; inline on the calling thread inside a parallel region or with one thread.
template <typename F>
void forPanelsInParallel(int64_t panels, const F& body)
{
  const int threads = std::min(PanelSchedule::kMaxThreads, at::get_num_threads());
  if (threads <= 1 || panels < 2 || at::in_parallel_region())
  {
    body(0, panels);
    return;
  }
  PanelSchedule schedule;
  schedule.reset(panels, threads);
  // One index per thread (should the runtime give fewer threads, run() covers the rest).
  at::parallel_for(0, threads, 1, [&](int64_t b0, int64_t) { schedule.run(static_cast<int>(b0), body); });
}

}  // namespace nn
}  // namespace dh_vlm
