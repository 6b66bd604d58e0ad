// The panel scheduler's work split (panel_schedule.h): every panel exactly once, whatever the
// thread count and whether or not every planned thread shows up, each thread's own claims
// contiguous and in order, and stealing only from the back of the others' ranges.
#include <gtest/gtest.h>

#include <mutex>
#include <thread>
#include <vector>

#include "dh_vlm/nn/panel_schedule.h"

using dh_vlm::nn::PanelSchedule;

namespace
{
// Runs `running` of the `planned` threads on one schedule of `panels`; returns per thread the
// (p0, p1) claims it made, in order.
std::vector<std::vector<std::pair<int64_t, int64_t>>> runSchedule(int64_t panels, int planned, int running)
{
  PanelSchedule s;
  s.reset(panels, planned);
  std::vector<std::vector<std::pair<int64_t, int64_t>>> claims(static_cast<size_t>(running));
  std::vector<std::thread> threads;
  for (int id = 0; id < running; ++id)
    threads.emplace_back([&, id] { s.run(id, [&](int64_t p0, int64_t p1) { claims[id].emplace_back(p0, p1); }); });
  for (auto& t : threads)
    t.join();
  return claims;
}
}  // namespace

TEST(NnPanelSchedule, EveryPanelExactlyOnce)
{
  for (int64_t panels : {1, 2, 3, 7, 28, 152, 1000})
    for (int planned : {1, 2, 3, 8})
      for (int running = 1; running <= planned; ++running)
        for (int trial = 0; trial < 5; ++trial)
        {
          const auto claims = runSchedule(panels, planned, running);
          std::vector<int> count(static_cast<size_t>(panels), 0);
          for (const auto& list : claims)
            for (const auto& [p0, p1] : list)
            {
              ASSERT_LT(p0, p1);
              ASSERT_LE(p1, panels);
              for (int64_t p = p0; p < p1; ++p)
                ++count[static_cast<size_t>(p)];
            }
          for (int64_t p = 0; p < panels; ++p)
            ASSERT_EQ(count[static_cast<size_t>(p)], 1)
                << "panel " << p << " of " << panels << ", " << running << "/" << planned << " threads";
        }
}

TEST(NnPanelSchedule, OneThreadWalksItsRangeThenStealsFromTheBack)
{
  // One thread of two planned on 10 panels: its own range [0, 5) in claims of kClaim from the
  // front, then the other's [5, 10) one panel at a time from the back.
  const auto claims = runSchedule(10, 2, 1);
  const std::vector<std::pair<int64_t, int64_t>> expected = {{0, 2}, {2, 4}, {4, 5}, {9, 10},
                                                             {8, 9}, {7, 8}, {6, 7}, {5, 6}};
  EXPECT_EQ(claims[0], expected);
  // Thread 1 alone: its own [5, 10), then thread 0's from the back.
  PanelSchedule s;
  s.reset(10, 2);
  std::vector<std::pair<int64_t, int64_t>> got;
  s.run(1, [&](int64_t p0, int64_t p1) { got.emplace_back(p0, p1); });
  const std::vector<std::pair<int64_t, int64_t>> expected1 = {{5, 7}, {7, 9}, {9, 10}, {4, 5},
                                                              {3, 4}, {2, 3}, {1, 2},  {0, 1}};
  EXPECT_EQ(got, expected1);
}

TEST(NnPanelSchedule, OwnClaimsAreContiguousAndInOrder)
{
  // With every thread running, a thread's claims inside its own range follow each other.
  const int64_t panels = 152;
  const int threads = 4;
  for (int trial = 0; trial < 20; ++trial)
  {
    const auto claims = runSchedule(panels, threads, threads);
    for (int id = 0; id < threads; ++id)
    {
      const int64_t lo = panels * id / threads, hi = panels * (id + 1) / threads;
      int64_t next = lo;
      for (const auto& [p0, p1] : claims[id])
      {
        if (p0 < lo || p0 >= hi)
          continue;  // stolen from another range
        EXPECT_EQ(p0, next) << "thread " << id;
        next = p1;
      }
    }
  }
}
