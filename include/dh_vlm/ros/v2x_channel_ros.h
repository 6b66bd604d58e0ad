// ROS wrapper of the V2X link model (v2x::ChannelModel), behind the dh_vlm/V2xChannel nodelet.
// Built from (nh, private nh); parameters are read once here (config/v2x_channel.yaml,
// namespace v2x_channel), the link settings can then change at run time through
// dynamic_reconfigure (cfg/V2xChannel.cfg).
//
// Two directions, each its own link model (same settings, seeds `seed` and `seed + 1`):
//   uplink   ~uplink_in   -> ~uplink_out    vehicle -> infrastructure (perception queries)
//   downlink ~downlink_in -> ~downlink_out  infrastructure -> vehicle (latent guidance)
// (launch/v2x_channel.launch remaps them to /vehicle/perception/queries ->
// /infrastructure/vehicle_queries and /v2x/guidance -> /vehicle/v2x/guidance). Messages are
// carried as topic_tools::ShapeShifter, so any type passes unchanged. A message's size is its
// ROS serialisation length, what the bits-per-second figures count.
//
// Laziness: with ~uplink_type / ~downlink_type naming a type the nodelet knows
// (dh_vlm/PerceptionQueries, dh_vlm/LatentGuidance, std_msgs/String; config/v2x_channel.yaml
// names the first two), the output is advertised at start-up with that type and the input is
// subscribed only while the output has a subscriber, so that the perception upstream stays
// idle as long as nobody downstream listens. With an empty type the direction is generic: the
// input is subscribed from the start and the output advertised with the type of its first
// message. Either way a message of another type than the output's is dropped and counted.
//
// Timing: the link model runs on the steady (wall) clock from the moment a message is
// received: latency and jitter are wall seconds whatever /use_sim_time says (with rosbag play
// at rate r, a latency L is L r of bag time). A delivery thread sleeps until the next message
// is due and publishes it (no callback ever sleeps).
//
// Outputs besides the relayed topics: ~stats (dh_vlm/V2xChannelStats, every stats_period) and
// a diagnostic_updater status on /diagnostics (messages in/out/lost/queue-dropped, bits per
// second per direction, measured latency, the settings in force).
#pragma once

#include "dh_vlm/v2x/channel.h"

#include <dh_vlm/V2xChannelConfig.h>
#include <dh_vlm/V2xLinkStats.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <dynamic_reconfigure/server.h>
#include <ros/ros.h>
#include <topic_tools/shape_shifter.h>

#include <boost/thread/recursive_mutex.hpp>

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <queue>
#include <string>
#include <thread>
#include <vector>

namespace dh_vlm
{
namespace rosglue
{
class V2xChannelRos
{
public:
  // Throws dh_vlm::Error naming the parameter when a required one is missing or invalid.
  V2xChannelRos(ros::NodeHandle nh, ros::NodeHandle pnh);
  ~V2xChannelRos();

  V2xChannelRos(const V2xChannelRos&) = delete;
  V2xChannelRos& operator=(const V2xChannelRos&) = delete;

  // Current statistics of a direction (0 uplink, 1 downlink).
  dh_vlm::V2xLinkStats linkStats(int direction);

private:
  using Clock = std::chrono::steady_clock;
  struct Link
  {
    std::string name;
    std::string input_topic, output_topic;
    ros::Subscriber sub;
    ros::Publisher pub;
    bool advertised = false;
    bool lazy = false;          // a known type: the input follows the output's subscribers
    bool subscribed = false;    // lazy links only
    std::string md5, datatype;  // the output's type (known, or of the first message)
    uint64_t type_mismatch = 0;
    std::unique_ptr<v2x::ChannelModel> model;
    v2x::ByteRate in_rate, out_rate;
    std::deque<std::pair<double, double>> recent_latency;  // (delivery time, measured delay) in the window
    uint64_t messages_out = 0, bytes_out = 0;
    uint32_t pending = 0;
    explicit Link(double window) : in_rate(window), out_rate(window) {}
  };
  struct Pending
  {
    double due_s;
    uint64_t order;  // ties in arrival order
    int link;
    double received_s;
    topic_tools::ShapeShifter::ConstPtr msg;
    bool operator>(const Pending& o) const
    {
      return due_s > o.due_s || (due_s == o.due_s && order > o.order);
    }
  };

  double now() const;  // steady seconds since construction
  void onMessage(int link, const topic_tools::ShapeShifter::ConstPtr& msg);
  void subscribeInput(Link& link, int index);
  void connectionChanged(int index);
  void deliveryLoop();
  void onReconfigure(dh_vlm::V2xChannelConfig& config, uint32_t level);
  void onTimer(const ros::SteadyTimerEvent&);
  void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status);
  dh_vlm::V2xLinkStats statsLocked(Link& link, double t);

  ros::NodeHandle nh_;
  ros::NodeHandle pnh_;
  int queue_size_ = 10;
  double stats_window_s_ = 1.0;
  Clock::time_point start_;

  std::mutex connect_mutex_;  // the lazy links' subscriptions, closing_
  bool closing_ = false;
  std::mutex mutex_;  // links_, queue_, settings_
  std::condition_variable wake_;
  bool stopping_ = false;
  v2x::ChannelConfig settings_;
  std::vector<std::unique_ptr<Link>> links_;
  std::priority_queue<Pending, std::vector<Pending>, std::greater<Pending>> queue_;
  uint64_t order_ = 0;
  std::thread delivery_;

  boost::recursive_mutex reconfigure_mutex_;
  std::unique_ptr<dynamic_reconfigure::Server<dh_vlm::V2xChannelConfig>> reconfigure_;
  diagnostic_updater::Updater updater_;
  ros::Publisher stats_pub_;
  ros::SteadyTimer timer_;
};

}  // namespace rosglue
}  // namespace dh_vlm
