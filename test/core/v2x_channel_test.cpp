// V2X link model: delivery times of hand-computed message trains (latency, bandwidth
// queueing, FIFO vs reorder under jitter), the queue bound, loss rates within binomial bounds,
// Gilbert-Elliott bursts, determinism per seed, run-time reconfiguration, and the byte-rate meter.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/v2x/channel.h"

using namespace dh_vlm::v2x;

namespace
{
std::string errorOf(const std::function<void()>& f)
{
  try
  {
    f();
  }
  catch (const dh_vlm::Error& e)
  {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(V2xChannel, LatencyOnlyDeliversAtSendPlusLatency)
{
  ChannelConfig c;
  c.latency_s = 0.05;
  ChannelModel link(c, 1);
  for (double t : {0.0, 0.1, 0.1, 0.35})
  {
    const Transmission tx = link.send(t, 1000);
    ASSERT_TRUE(tx.delivered());
    EXPECT_DOUBLE_EQ(tx.sent_s, t);
    EXPECT_DOUBLE_EQ(tx.delivery_s, t + 0.05);
  }
  EXPECT_EQ(link.counters().delivered, 4u);
  EXPECT_EQ(link.counters().bytes_delivered, 4000u);
}

TEST(V2xChannel, BandwidthSerialisesAMessageTrain)
{
  // 80 kbit/s = 10 000 bytes/s: a 1000-byte message takes 0.1 s on the air, 250 bytes 0.025 s.
  ChannelConfig c;
  c.latency_s = 0.02;
  c.bandwidth_bps = 80000;
  ChannelModel link(c, 1);
  struct Case
  {
    double t;
    size_t bytes;
    double sent, delivery;
  };
  // t=0 1000 B: air 0..0.1. t=0.05 1000 B: waits, air 0.1..0.2. t=0.05 250 B: air 0.2..0.225.
  // t=0.5 1000 B: link idle, air 0.5..0.6.
  const std::vector<Case> train = {
      {0.0, 1000, 0.1, 0.12}, {0.05, 1000, 0.2, 0.22}, {0.05, 250, 0.225, 0.245}, {0.5, 1000, 0.6, 0.62}};
  for (const Case& k : train)
  {
    const Transmission tx = link.send(k.t, k.bytes);
    ASSERT_TRUE(tx.delivered());
    EXPECT_NEAR(tx.sent_s, k.sent, 1e-12) << k.t;
    EXPECT_NEAR(tx.delivery_s, k.delivery, 1e-12) << k.t;
  }
  // Queue at 0.55: only the last message, still on the air.
  EXPECT_EQ(link.queuedBytes(0.55), 1000u);
  EXPECT_EQ(link.queuedBytes(0.6), 0u);
}

TEST(V2xChannel, QueueBoundDropsTheTail)
{
  ChannelConfig c;
  c.bandwidth_bps = 8000;  // 1000 bytes/s
  c.queue_limit_bytes = 2500;
  ChannelModel link(c, 1);
  // At t = 0 five 1000-byte messages: 1000, 2000 fit, 3000 > 2500 drops the 3rd..5th.
  std::vector<DropReason> got;
  for (int i = 0; i < 5; ++i)
    got.push_back(link.send(0.0, 1000).drop);
  EXPECT_EQ(got, (std::vector<DropReason>{DropReason::None, DropReason::None, DropReason::QueueFull,
                                          DropReason::QueueFull, DropReason::QueueFull}));
  // At t = 1.0 the first is through (air 0..1): 1000 queued, one more fits, then full again.
  EXPECT_EQ(link.send(1.0, 1000).drop, DropReason::None);
  EXPECT_EQ(link.send(1.0, 1000).drop, DropReason::QueueFull);
  const Transmission late = link.send(3.0, 500);  // link busy until 3.0 (2nd: 1..2, 6th: 2..3)
  EXPECT_TRUE(late.delivered());
  EXPECT_NEAR(late.sent_s, 3.5, 1e-12);
  EXPECT_EQ(link.counters().queue_dropped, 4u);
  EXPECT_EQ(link.counters().bytes_sent, 3500u);
  EXPECT_EQ(link.counters().bytes_offered, 7500u);
}

TEST(V2xChannel, LossRateWithinABinomialBound)
{
  for (double p : {0.0, 0.1, 0.5, 1.0})
  {
    ChannelConfig c;
    c.loss = p;
    ChannelModel link(c, 42);
    const int n = 20000;
    int lost = 0;
    for (int i = 0; i < n; ++i)
      lost += link.send(0.01 * i, 100).drop == DropReason::Loss;
    // 5 standard deviations of Binomial(n, p).
    const double sd = std::sqrt(n * p * (1 - p));
    EXPECT_NEAR(lost, n * p, 5 * sd + 1e-9) << p;
    EXPECT_EQ(link.counters().lost, static_cast<uint64_t>(lost));
    // Lost messages still used the link: sent bytes count them.
    EXPECT_EQ(link.counters().bytes_sent, 100u * n);
  }
}

TEST(V2xChannel, GilbertElliottBursts)
{
  // Good -> bad 0.1, bad -> good 0.5, no loss when good, all lost when bad: stationary loss
  // 0.1 / 0.6 = 1/6, mean burst 1 / 0.5 = 2 messages.
  ChannelConfig c;
  c.burst_enter = 0.1;
  c.burst_exit = 0.5;
  c.burst_loss = 1.0;
  ChannelModel link(c, 7);
  const int n = 60000;
  int lost = 0, bursts = 0;
  bool prev = false;
  for (int i = 0; i < n; ++i)
  {
    const bool l = link.send(i, 10).drop == DropReason::Loss;
    lost += l;
    bursts += l && !prev;
    prev = l;
  }
  // The chain's autocorrelation 1 - 0.1 - 0.5 = 0.4 inflates the variance by (1 + 0.4) / (1 - 0.4).
  const double p = 1.0 / 6, sd = std::sqrt(p * (1 - p) / n * 1.4 / 0.6);
  EXPECT_NEAR(static_cast<double>(lost) / n, p, 5 * sd);
  EXPECT_NEAR(static_cast<double>(lost) / bursts, 2.0, 0.1);
}

TEST(V2xChannel, DeterministicForASeed)
{
  ChannelConfig c;
  c.loss = 0.3;
  c.latency_s = 0.1;
  c.jitter_s = 0.05;
  c.reorder = true;
  auto run = [&](uint64_t seed)
  {
    ChannelModel link(c, seed);
    std::vector<double> out;
    for (int i = 0; i < 200; ++i)
    {
      const Transmission tx = link.send(0.02 * i, 300);
      out.push_back(tx.delivered() ? tx.delivery_s : -1.0);
    }
    return out;
  };
  EXPECT_EQ(run(5), run(5));
  EXPECT_NE(run(5), run(6));
}

TEST(V2xChannel, JitterBoundsAndOrder)
{
  ChannelConfig c;
  c.latency_s = 0.1;
  c.jitter_s = 0.05;
  c.reorder = true;
  ChannelModel reordering(c, 3);
  c.reorder = false;
  ChannelModel fifo(c, 3);
  double prev_fifo = -1, lo = 1, hi = 0, sum = 0;
  int inversions = 0;
  double prev_re = -1;
  const int n = 5000;
  for (int i = 0; i < n; ++i)
  {
    const double t = 0.01 * i;
    const Transmission r = reordering.send(t, 10), f = fifo.send(t, 10);
    const double d = r.delivery_s - t;
    lo = std::min(lo, d);
    hi = std::max(hi, d);
    sum += d;
    inversions += r.delivery_s < prev_re;
    prev_re = r.delivery_s;
    // FIFO: never before the previous, and never earlier than the reordering link's time.
    EXPECT_GE(f.delivery_s, prev_fifo);
    EXPECT_GE(f.delivery_s, r.delivery_s - 1e-12);
    prev_fifo = f.delivery_s;
  }
  EXPECT_GE(lo, 0.05);
  EXPECT_LE(hi, 0.15);
  EXPECT_LT(lo, 0.052);  // uniform over the whole interval
  EXPECT_GT(hi, 0.148);
  EXPECT_NEAR(sum / n, 0.1, 0.002);  // mean latency; sd of the mean 0.05/sqrt(3 n) = 0.0004
  EXPECT_GT(inversions, 0);          // 10 ms apart with +-50 ms jitter: reordered
}

TEST(V2xChannel, ReconfigureKeepsTheLinkState)
{
  ChannelConfig c;
  c.bandwidth_bps = 8000;
  ChannelModel link(c, 9);
  EXPECT_NEAR(link.send(0.0, 1000).sent_s, 1.0, 1e-12);
  c.loss = 1.0;
  c.latency_s = 0.5;
  link.setConfig(c);
  const Transmission lost = link.send(0.0, 1000);  // queued behind the first, then lost
  EXPECT_EQ(lost.drop, DropReason::Loss);
  EXPECT_NEAR(lost.sent_s, 2.0, 1e-12);
  c.loss = 0.0;
  link.setConfig(c);
  EXPECT_NEAR(link.send(0.0, 1000).delivery_s, 3.5, 1e-12);
  c.loss = 1.5;
  EXPECT_NE(errorOf([&] { link.setConfig(c); }).find("loss"), std::string::npos);
  EXPECT_EQ(link.config().loss, 0.0);  // the old settings hold
  ChannelConfig bad;
  bad.latency_s = -1;
  EXPECT_NE(errorOf([&] { ChannelModel(bad, 1); }).find("latency_s"), std::string::npos);
  bad = {};
  bad.burst_enter = 0.1;
  bad.burst_exit = 0;
  EXPECT_NE(errorOf([&] { ChannelModel(bad, 1); }).find("burst_exit"), std::string::npos);
  // Time going back is taken as the last time.
  ChannelModel plain({}, 1);
  plain.send(5.0, 1);
  EXPECT_DOUBLE_EQ(plain.send(4.0, 1).delivery_s, 5.0);
}

TEST(V2xChannel, ByteRateOverAWindowAndOverall)
{
  ByteRate rate(5.0);
  for (int i = 0; i < 10; ++i)
    rate.add(i, 100);  // 100 bytes at t = 0..9
  // (4.5, 9.5]: t = 5..9, 500 bytes over 5 s.
  EXPECT_DOUBLE_EQ(rate.bitsPerSecond(9.5), 800.0);
  EXPECT_DOUBLE_EQ(rate.overallBitsPerSecond(9.5), 8000.0 / 9.5);
  // (5, 10]: t = 6..9 (t = 5 leaves the window exactly at its edge).
  EXPECT_DOUBLE_EQ(rate.bitsPerSecond(10.0), 640.0);
  EXPECT_DOUBLE_EQ(rate.bitsPerSecond(100.0), 0.0);
  EXPECT_EQ(rate.totalBytes(), 1000u);
  EXPECT_DOUBLE_EQ(ByteRate(1.0).overallBitsPerSecond(3.0), 0.0);
  EXPECT_NE(errorOf([] { ByteRate(0.0); }).find("window_s"), std::string::npos);
}
