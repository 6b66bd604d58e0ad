// rostest node (test/ros/v2x_channel.test): messages through a running dh_vlm/V2xChannel.
// Measured on the steady clock: the configured latency (0.2 s) on both directions within a
// loaded host's tolerance, every message delivered once and in order at loss 0, nothing
// delivered after dynamic_reconfigure sets loss 1, a latency change taking effect, and the
// ~stats topic counting serialised bytes; and the nodelet refusing to load without a required
// parameter or with one out of range; the lazy (typed) uplink subscribing its input only while
// its output has a subscriber. Every wait is on a condition (arrivals, the channel's own counts
// on ~stats) with a deadline, and a wait that times out fails the test; the only fixed hold is
// the one that checks for an absence (the lazy uplink not subscribing).
#include "dh_vlm/ros/guidance_params.h"
#include "dh_vlm/ros/names.h"

#include <dh_vlm/V2xChannelStats.h>
#include <dynamic_reconfigure/Reconfigure.h>
#include <gtest/gtest.h>
#include <nodelet/loader.h>
#include <ros/ros.h>
#include <std_msgs/String.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

namespace
{
using Clock = std::chrono::steady_clock;

double seconds(Clock::time_point a, Clock::time_point b)
{
  return std::chrono::duration<double>(b - a).count();
}

// Publishes numbered strings on `in`, records when each arrives on `out`.
class Probe
{
public:
  Probe(ros::NodeHandle& nh, const std::string& in, const std::string& out)
  {
    pub_ = nh.advertise<std_msgs::String>(in, 100);
    sub_ = nh.subscribe<std_msgs::String>(out, 100,
                                          [this](const std_msgs::String::ConstPtr& m)
                                          {
                                            std::lock_guard<std::mutex> lock(mutex_);
                                            arrived_.emplace_back(m->data, Clock::now());
                                          });
  }
  bool connected() const
  {
    return pub_.getNumSubscribers() > 0 && sub_.getNumPublishers() > 0;
  }
  void send(const std::string& text)
  {
    std_msgs::String m;
    m.data = text;
    sent_[text] = Clock::now();
    pub_.publish(m);
  }
  // Delays of the arrivals so far, in arrival order, and the texts.
  std::vector<std::pair<std::string, double>> arrivals()
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::pair<std::string, double>> out;
    for (const auto& [text, when] : arrived_)
      out.emplace_back(text, seconds(sent_.at(text), when));
    return out;
  }
  void clear()
  {
    std::lock_guard<std::mutex> lock(mutex_);
    arrived_.clear();
  }

private:
  ros::Publisher pub_;
  ros::Subscriber sub_;
  std::mutex mutex_;
  std::map<std::string, Clock::time_point> sent_;
  std::vector<std::pair<std::string, Clock::time_point>> arrived_;
};

// Spacing between sends (pacing, not waiting for a result).
void pace(double s)
{
  std::this_thread::sleep_for(std::chrono::duration<double>(s));
}

// Polls condition until it holds or `seconds` pass; returns whether it held.
bool waitUntil(const std::function<bool()>& condition, double seconds)
{
  const auto until = Clock::now() + std::chrono::duration<double>(seconds);
  while (Clock::now() < until)
  {
    if (condition())
      return true;
    pace(0.02);
  }
  return condition();
}

bool setDoubles(const std::map<std::string, double>& values)
{
  dynamic_reconfigure::Reconfigure srv;
  for (const auto& [name, v] : values)
  {
    dynamic_reconfigure::DoubleParameter p;
    p.name = name;
    p.value = v;
    srv.request.config.doubles.push_back(p);
  }
  return ros::service::call("/v2x_channel/set_parameters", srv);
}

double median(std::vector<double> v)
{
  std::sort(v.begin(), v.end());
  return v.empty() ? -1 : v[v.size() / 2];
}
}  // namespace

TEST(V2xChannel, LatencyLossAndReconfigure)
{
  ros::NodeHandle nh;
  using namespace dh_vlm::rosglue;
  // The uplink is declared std_msgs/String (lazy): with nobody on its output, it does not
  // subscribe its input; the generic downlink does from the start.
  {
    ros::Publisher up_in = nh.advertise<std_msgs::String>(kVehicleQueriesTopic, 1);
    ros::Publisher down_in = nh.advertise<std_msgs::String>(kGuidanceTopic, 1);
    ASSERT_TRUE(waitUntil([&]() { return down_in.getNumSubscribers() > 0; }, 10.0)) << "the downlink never subscribed";
    ASSERT_EQ(down_in.getNumSubscribers(), 1u);
    // An absence has no event to wait for: hold a while (the downlink, subscribed eagerly by the
    // same nodelet, shows the channel is up) and check the uplink did not subscribe.
    pace(0.5);
    EXPECT_EQ(up_in.getNumSubscribers(), 0u);
  }
  Probe up(nh, kVehicleQueriesTopic, kVehicleQueriesOverV2xTopic);
  Probe down(nh, kGuidanceTopic, kVehicleGuidanceTopic);
  dh_vlm::V2xChannelStats::ConstPtr last_stats;
  std::mutex stats_mutex;
  ros::Subscriber stats_sub = nh.subscribe<dh_vlm::V2xChannelStats>(dh_vlm::rosglue::kV2xStatsTopic, 10,
                                                                    [&](const dh_vlm::V2xChannelStats::ConstPtr& s)
                                                                    {
                                                                      std::lock_guard<std::mutex> lock(stats_mutex);
                                                                      last_stats = s;
                                                                    });
  // The latest stats report, once one satisfies `condition` (within `seconds`).
  const auto statsWhen = [&](const std::function<bool(const dh_vlm::V2xChannelStats&)>& condition, double seconds)
  {
    dh_vlm::V2xChannelStats::ConstPtr found;
    waitUntil(
        [&]()
        {
          std::lock_guard<std::mutex> lock(stats_mutex);
          if (last_stats && condition(*last_stats))
            found = last_stats;
          return static_cast<bool>(found);
        },
        seconds);
    return found;
  };
  ASSERT_TRUE(ros::service::waitForService("/v2x_channel/set_parameters", ros::Duration(20.0)));
  // The outputs are advertised on the first message: prime each direction once.
  const auto deadline = Clock::now() + std::chrono::seconds(20);
  int primes = 0;
  while (!(up.connected() && down.connected()) && Clock::now() < deadline)
  {
    up.send("prime" + std::to_string(primes));
    down.send("prime" + std::to_string(primes));
    ++primes;
    pace(0.3);
  }
  ASSERT_TRUE(up.connected() && down.connected());
  // Nothing left in flight before the measured part: a last message per direction comes out
  // after every earlier one (FIFO), and then a stats report shows nothing pending.
  up.send("sync");
  down.send("sync");
  const auto has = [](Probe& p, const std::string& text)
  {
    for (const auto& a : p.arrivals())
      if (a.first == text)
        return true;
    return false;
  };
  ASSERT_TRUE(waitUntil([&]() { return has(up, "sync") && has(down, "sync"); }, 10.0)) << "the sync messages were lost";
  const dh_vlm::V2xChannelStats::ConstPtr primed = statsWhen(
      [](const dh_vlm::V2xChannelStats& s)
      {
        return s.uplink.messages_in > 0 && s.downlink.messages_in > 0 && s.uplink.messages_pending == 0 &&
               s.downlink.messages_pending == 0 && s.uplink.messages_out == s.uplink.messages_in &&
               s.downlink.messages_out == s.downlink.messages_in;
      },
      10.0);
  ASSERT_TRUE(primed) << "no stats report with the primes delivered";
  const dh_vlm::V2xChannelStats before = *primed;
  up.clear();
  down.clear();

  // 1. Loss 0, latency 0.2 s (config of the .test): 20 messages per direction, 50 ms apart.
  for (int i = 0; i < 20; ++i)
  {
    up.send("u" + std::to_string(i));
    down.send("d" + std::to_string(i));
    pace(0.05);
  }
  ASSERT_TRUE(waitUntil([&]() { return up.arrivals().size() >= 20 && down.arrivals().size() >= 20; }, 10.0))
      << up.arrivals().size() << " up, " << down.arrivals().size() << " down of 20 arrived";
  for (Probe* p : {&up, &down})
  {
    const auto got = p->arrivals();
    ASSERT_EQ(got.size(), 20u);
    std::vector<double> delays;
    for (size_t i = 0; i < got.size(); ++i)
    {
      EXPECT_EQ(got[i].first.substr(1), std::to_string(i));  // FIFO, each once
      EXPECT_GE(got[i].second, 0.2 - 0.002);                 // never early
      delays.push_back(got[i].second);
    }
    EXPECT_NEAR(median(delays), 0.2, 0.05);  // loaded host: scheduling adds a few ms
    std::printf("[ v2x_channel ] latency 0.2 s configured: median %.4f s, max %.4f s over %zu messages\n",
                median(delays), *std::max_element(delays.begin(), delays.end()), delays.size());
  }
  {
    // Stats: 20 more strings per direction, each 4 (length) + text bytes on the wire.
    const dh_vlm::V2xChannelStats::ConstPtr s = statsWhen(
        [&](const dh_vlm::V2xChannelStats& s)
        {
          return s.uplink.messages_out - before.uplink.messages_out >= 20 &&
                 s.downlink.messages_out - before.downlink.messages_out >= 20;
        },
        10.0);
    ASSERT_TRUE(s) << "no stats report counted the 20 messages";
    EXPECT_EQ(s->uplink.messages_in - before.uplink.messages_in, 20u);
    EXPECT_EQ(s->uplink.messages_out - before.uplink.messages_out, 20u);
    EXPECT_EQ(s->downlink.messages_out - before.downlink.messages_out, 20u);
    EXPECT_EQ(s->downlink.messages_lost, 0u);
    uint64_t bytes = 0;
    for (int i = 0; i < 20; ++i)
      bytes += 4 + ("u" + std::to_string(i)).size();
    EXPECT_EQ(s->uplink.bytes_in - before.uplink.bytes_in, bytes);
    EXPECT_EQ(s->uplink.bytes_out - before.uplink.bytes_out, bytes);
    EXPECT_NEAR(s->latency, 0.2, 1e-9);
  }

  // 2. Loss 1 through dynamic_reconfigure: nothing comes out. The channel counts each message
  // it drops; once all 20 per direction are counted lost, none can still arrive.
  ASSERT_TRUE(setDoubles({{"loss", 1.0}}));
  up.clear();
  down.clear();
  for (int i = 0; i < 20; ++i)
  {
    up.send("x" + std::to_string(i));
    down.send("y" + std::to_string(i));
    pace(0.02);
  }
  ASSERT_TRUE(statsWhen([](const dh_vlm::V2xChannelStats& s)
                        { return s.uplink.messages_lost >= 20 && s.downlink.messages_lost >= 20; },
                        10.0))
      << "the channel did not count the 20 messages per direction lost";
  EXPECT_EQ(up.arrivals().size(), 0u);
  EXPECT_EQ(down.arrivals().size(), 0u);

  // 3. Back to loss 0 with latency 0.05 s: delivered again, at the new latency.
  ASSERT_TRUE(setDoubles({{"loss", 0.0}, {"latency", 0.05}}));
  for (int i = 0; i < 10; ++i)
  {
    down.send("z" + std::to_string(i));
    pace(0.05);
  }
  ASSERT_TRUE(waitUntil([&]() { return down.arrivals().size() >= 10; }, 10.0))
      << down.arrivals().size() << " of 10 arrived";
  const auto got = down.arrivals();
  ASSERT_EQ(got.size(), 10u);
  std::vector<double> delays;
  for (const auto& g : got)
  {
    EXPECT_GE(g.second, 0.05 - 0.002);
    delays.push_back(g.second);
  }
  EXPECT_NEAR(median(delays), 0.05, 0.04);
  std::printf("[ v2x_channel ] latency 0.05 s after reconfigure: median %.4f s, max %.4f s\n", median(delays),
              *std::max_element(delays.begin(), delays.end()));
  {
    const dh_vlm::V2xChannelStats::ConstPtr s = statsWhen(
        [&](const dh_vlm::V2xChannelStats& s)
        { return s.downlink.messages_out - before.downlink.messages_out >= 30 && std::abs(s.latency - 0.05) < 1e-9; },
        10.0);
    ASSERT_TRUE(s) << "no stats report after the reconfigure counted the 10 messages";
    EXPECT_EQ(s->downlink.messages_lost, 20u);
    EXPECT_EQ(s->uplink.messages_lost, 20u);
    EXPECT_NEAR(s->latency, 0.05, 1e-9);
  }
}

TEST(V2xChannel, MissingOrInvalidParameterRefusesToLoad)
{
  auto copy = [](const std::string& to)
  {
    XmlRpc::XmlRpcValue value;
    ASSERT_TRUE(ros::param::get("/v2x_channel", value));
    ros::param::set(to, value);
  };
  nodelet::Loader loader(false);
  const nodelet::M_string remappings;
  const nodelet::V_string argv;
  EXPECT_FALSE(loader.load("/empty_channel", "dh_vlm/V2xChannel", remappings, argv));
  copy("/good_channel");
  EXPECT_TRUE(loader.load("/good_channel", "dh_vlm/V2xChannel", remappings, argv));
  copy("/no_loss_channel");
  ros::param::del("/no_loss_channel/loss");
  EXPECT_FALSE(loader.load("/no_loss_channel", "dh_vlm/V2xChannel", remappings, argv));
  copy("/bad_loss_channel");
  ros::param::set("/bad_loss_channel/loss", 1.5);
  EXPECT_FALSE(loader.load("/bad_loss_channel", "dh_vlm/V2xChannel", remappings, argv));
  copy("/bad_type_channel");
  ros::param::set("/bad_type_channel/uplink_type", std::string("sensor_msgs/Imu"));
  EXPECT_FALSE(loader.load("/bad_type_channel", "dh_vlm/V2xChannel", remappings, argv));
  copy("/bad_burst_channel");
  ros::param::set("/bad_burst_channel/burst_enter", 0.2);
  ros::param::set("/bad_burst_channel/burst_exit", 0.0);
  EXPECT_FALSE(loader.load("/bad_burst_channel", "dh_vlm/V2xChannel", remappings, argv));
  const auto loaded = loader.listLoadedNodelets();
  EXPECT_EQ(std::set<std::string>(loaded.begin(), loaded.end()), (std::set<std::string>{"/good_channel"}));
}

// The guidance-security parameters the VLM nodelets read (ros/guidance_params.h).
TEST(GuidanceParams, KeyFileAndReplayWindow)
{
  using namespace dh_vlm;
  ros::NodeHandle pnh("/guidance_params_test");
  for (const char* name : {"guidance_key_file", "replay_window", "replay_source_horizon", "accept_producer_restart"})
    pnh.deleteParam(name);                                  // a master reused from an earlier run
  EXPECT_THROW(rosglue::loadGuidanceKeyParam(pnh), Error);  // not set
  pnh.setParam("guidance_key_file", std::string("config/v2x_demo.key"));
  const model::GuidanceKey key = rosglue::loadGuidanceKeyParam(pnh);  // relative to the package
  EXPECT_EQ(key.bytes.size(), 32u);
  EXPECT_EQ(key.id.rfind("sha256:", 0), 0u);
  pnh.setParam("guidance_key_file", std::string("/nonexistent/v2x.key"));
  try
  {
    rosglue::loadGuidanceKeyParam(pnh);
    ADD_FAILURE() << "a missing key file was accepted";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/v2x.key"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("guidance_key_file"), std::string::npos) << e.what();
  }
  EXPECT_EQ(rosglue::readReplayWindowParams(pnh).window, 32u);  // defaults
  pnh.setParam("replay_window", 8);
  pnh.setParam("replay_source_horizon", 0.5);
  pnh.setParam("accept_producer_restart", false);
  const model::ReplayWindowConfig cfg = rosglue::readReplayWindowParams(pnh);
  EXPECT_EQ(cfg.window, 8u);
  EXPECT_DOUBLE_EQ(cfg.source_horizon_s, 0.5);
  EXPECT_FALSE(cfg.accept_producer_restart);
  pnh.setParam("replay_window", 65);
  EXPECT_THROW(rosglue::readReplayWindowParams(pnh), Error);
}

int main(int argc, char** argv)
{
  testing::InitGoogleTest(&argc, argv);
  ros::init(argc, argv, "v2x_channel_test");
  ros::AsyncSpinner spinner(2);
  spinner.start();
  const int r = RUN_ALL_TESTS();
  spinner.stop();
  ros::shutdown();
  return r;
}
