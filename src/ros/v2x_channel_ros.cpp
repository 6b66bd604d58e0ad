// ROS wrapper of the V2X link model (see include/dh_vlm/ros/v2x_channel_ros.h).
#include "dh_vlm/ros/v2x_channel_ros.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/params.h"

#include <dh_vlm/LatentGuidance.h>
#include <dh_vlm/PerceptionQueries.h>
#include <dh_vlm/V2xChannelStats.h>
#include <std_msgs/String.h>

#include <boost/make_shared.hpp>

#include <algorithm>
#include <sstream>

namespace dh_vlm
{
namespace rosglue
{
namespace
{
constexpr int kUplink = 0;
constexpr int kDownlink = 1;

// A start-up value outside what rqt_reconfigure offers would be clamped silently by the
// dynamic_reconfigure server: refuse it instead.
void requireWithin(const ros::NodeHandle& pnh, const char* name, double v, double lo, double hi)
{
  if (!(v >= lo && v <= hi))
  {
    std::ostringstream s;
    s << v << " is outside " << lo << ".." << hi << " (cfg/V2xChannel.cfg)";
    throw Error("", pnh.resolveName(name), s.str());
  }
}

struct KnownType
{
  std::string md5, datatype, definition;
};
template <class M>
KnownType knownTypeOf()
{
  namespace mt = ros::message_traits;
  return KnownType{mt::MD5Sum<M>::value(), mt::DataType<M>::value(), mt::Definition<M>::value()};
}
// The types a direction can be declared with (and so be lazy); "" is generic.
bool knownType(const std::string& name, KnownType& out)
{
  if (name == "dh_vlm/PerceptionQueries")
    out = knownTypeOf<dh_vlm::PerceptionQueries>();
  else if (name == "dh_vlm/LatentGuidance")
    out = knownTypeOf<dh_vlm::LatentGuidance>();
  else if (name == "std_msgs/String")
    out = knownTypeOf<std_msgs::String>();
  else
    return false;
  return true;
}

v2x::ChannelConfig fromReconfigure(const dh_vlm::V2xChannelConfig& c)
{
  v2x::ChannelConfig out;
  out.loss = c.loss;
  out.latency_s = c.latency;
  out.jitter_s = c.jitter;
  out.bandwidth_bps = c.bandwidth_bps;
  out.queue_limit_bytes = static_cast<size_t>(std::max(0, c.queue_limit_bytes));
  out.reorder = c.reorder;
  out.burst_enter = c.burst_enter;
  out.burst_exit = c.burst_exit;
  out.burst_loss = c.burst_loss;
  return out;
}
}  // namespace

V2xChannelRos::V2xChannelRos(ros::NodeHandle nh, ros::NodeHandle pnh)
    : nh_(nh), pnh_(pnh), start_(Clock::now()), updater_(nh, pnh, pnh.getNamespace())
{
  // Every setting is required (config/v2x_channel.yaml), the burst model's excepted.
  dh_vlm::V2xChannelConfig initial = dh_vlm::V2xChannelConfig::__getDefault__();
  initial.loss = requireParam<double>(pnh_, "loss");
  initial.latency = requireParam<double>(pnh_, "latency");
  initial.jitter = requireParam<double>(pnh_, "jitter");
  initial.bandwidth_bps = requireParam<double>(pnh_, "bandwidth_bps");
  initial.queue_limit_bytes = requireParam<int>(pnh_, "queue_limit_bytes");
  initial.reorder = requireParam<bool>(pnh_, "reorder");
  optionalParam(pnh_, "burst_enter", initial.burst_enter);
  optionalParam(pnh_, "burst_exit", initial.burst_exit);
  optionalParam(pnh_, "burst_loss", initial.burst_loss);
  const int seed = requireParam<int>(pnh_, "seed");
  queue_size_ = requireParam<int>(pnh_, "queue_size");
  stats_window_s_ = requireParam<double>(pnh_, "stats_window");
  const double stats_period = requireParam<double>(pnh_, "stats_period");

  const auto& lo = dh_vlm::V2xChannelConfig::__getMin__();
  const auto& hi = dh_vlm::V2xChannelConfig::__getMax__();
  requireWithin(pnh_, "loss", initial.loss, lo.loss, hi.loss);
  requireWithin(pnh_, "latency", initial.latency, lo.latency, hi.latency);
  requireWithin(pnh_, "jitter", initial.jitter, lo.jitter, hi.jitter);
  requireWithin(pnh_, "bandwidth_bps", initial.bandwidth_bps, lo.bandwidth_bps, hi.bandwidth_bps);
  requireWithin(pnh_, "queue_limit_bytes", initial.queue_limit_bytes, lo.queue_limit_bytes, hi.queue_limit_bytes);
  requireWithin(pnh_, "burst_enter", initial.burst_enter, lo.burst_enter, hi.burst_enter);
  requireWithin(pnh_, "burst_exit", initial.burst_exit, lo.burst_exit, hi.burst_exit);
  requireWithin(pnh_, "burst_loss", initial.burst_loss, lo.burst_loss, hi.burst_loss);
  if (queue_size_ < 1)
  {
    throw Error("", pnh_.resolveName("queue_size"), "must be >= 1, got " + std::to_string(queue_size_));
  }
  if (!(stats_window_s_ > 0))
  {
    throw Error("", pnh_.resolveName("stats_window"), "must be > 0 s");
  }
  if (!(stats_period > 0))
  {
    throw Error("", pnh_.resolveName("stats_period"), "must be > 0 s");
  }
  settings_ = fromReconfigure(initial);
  try
  {
    v2x::validate(settings_);
  }
  catch (const Error& e)
  {
    // Re-thrown naming the parameter instead of the core's field.
    std::string message = e.what();
    const std::string prefix = e.field() + ": ";
    if (message.rfind(prefix, 0) == 0)
    {
      message = message.substr(prefix.size());
    }
    throw Error("", pnh_.resolveName(e.field()), message);
  }

  const char* names[2] = {"uplink", "downlink"};
  std::string types[2];
  for (int i = 0; i < 2; ++i)
  {
    types[i] = requireParam<std::string>(pnh_, std::string(names[i]) + "_type");
  }
  for (int i = 0; i < 2; ++i)
  {
    auto link = std::make_unique<Link>(stats_window_s_);
    link->name = names[i];
    KnownType known;
    if (!types[i].empty())
    {
      if (!knownType(types[i], known))
      {
        throw Error("", pnh_.resolveName(link->name + "_type"),
                    "'" + types[i] +
                        "' is not a type this nodelet knows (dh_vlm/PerceptionQueries, dh_vlm/LatentGuidance, "
                        "std_msgs/String); leave it empty to carry any type");
      }
      link->lazy = true;
      link->md5 = known.md5;
      link->datatype = known.datatype;
    }
    link->model = std::make_unique<v2x::ChannelModel>(settings_, static_cast<uint64_t>(seed) + i);
    link->input_topic = pnh_.resolveName(link->name + "_in");
    link->output_topic = pnh_.resolveName(link->name + "_out");
    links_.push_back(std::move(link));
  }

  stats_pub_ = pnh_.advertise<dh_vlm::V2xChannelStats>("stats", 10);
  updater_.setHardwareID("v2x_channel");
  updater_.add("link", this, &V2xChannelRos::diagnose);

  // The server loads the (already checked) private parameters and calls onReconfigure once.
  reconfigure_ = std::make_unique<dynamic_reconfigure::Server<dh_vlm::V2xChannelConfig>>(reconfigure_mutex_, pnh_);
  reconfigure_->updateConfig(initial);
  reconfigure_->setCallback([this](dh_vlm::V2xChannelConfig& c, uint32_t level) { onReconfigure(c, level); });

  {
    // The lock keeps a connect callback from running before the publisher is stored.
    std::lock_guard<std::mutex> connect_lock(connect_mutex_);
    for (int i = 0; i < 2; ++i)
    {
      Link& link = *links_[i];
      if (!link.lazy)
      {
        subscribeInput(link, i);
        continue;
      }
      KnownType known;
      knownType(types[i], known);
      const ros::SubscriberStatusCallback changed = [this, i](const ros::SingleSubscriberPublisher&)
      { connectionChanged(i); };
      ros::AdvertiseOptions opts(link.name + "_out", static_cast<uint32_t>(queue_size_), known.md5, known.datatype,
                                 known.definition, changed, changed);
      std::lock_guard<std::mutex> lock(mutex_);
      link.pub = pnh_.advertise(opts);
      link.advertised = true;
    }
  }
  timer_ = nh_.createSteadyTimer(ros::WallDuration(stats_period), &V2xChannelRos::onTimer, this);
  // Last, so that nothing can throw with the thread running (messages received before it
  // starts wait in the queue, which it looks at first).
  delivery_ = std::thread([this] { deliveryLoop(); });
}

V2xChannelRos::~V2xChannelRos()
{
  timer_.stop();
  {
    std::lock_guard<std::mutex> connect_lock(connect_mutex_);
    closing_ = true;
    for (auto& link : links_)
    {
      link->sub.shutdown();
      link->subscribed = false;
    }
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (delivery_.joinable())
  {
    delivery_.join();
  }
}

void V2xChannelRos::subscribeInput(Link& link, int index)
{
  link.sub = pnh_.subscribe<topic_tools::ShapeShifter>(link.name + "_in", static_cast<uint32_t>(queue_size_),
                                                       [this, index](const topic_tools::ShapeShifter::ConstPtr& msg)
                                                       { onMessage(index, msg); });
}

void V2xChannelRos::connectionChanged(int index)
{
  std::lock_guard<std::mutex> connect_lock(connect_mutex_);
  if (closing_)
  {
    return;
  }
  Link& link = *links_[index];
  const bool wanted = link.pub.getNumSubscribers() > 0;
  if (wanted && !link.subscribed)
  {
    subscribeInput(link, index);
    link.subscribed = true;
  }
  else if (!wanted && link.subscribed)
  {
    link.sub.shutdown();
    link.subscribed = false;
  }
}

double V2xChannelRos::now() const
{
  return std::chrono::duration<double>(Clock::now() - start_).count();
}

void V2xChannelRos::onReconfigure(dh_vlm::V2xChannelConfig& config, uint32_t /*level*/)
{
  const v2x::ChannelConfig next = fromReconfigure(config);
  std::lock_guard<std::mutex> lock(mutex_);
  try
  {
    for (auto& link : links_)
    {
      link->model->setConfig(next);
    }
    settings_ = next;
    ROS_INFO_STREAM(pnh_.getNamespace() << ": link settings: loss " << next.loss << ", latency " << next.latency_s
                                        << " s, jitter " << next.jitter_s << " s, bandwidth " << next.bandwidth_bps
                                        << " bit/s, queue " << next.queue_limit_bytes << " bytes");
  }
  catch (const Error& e)
  {
    // Only burst_exit = 0 with burst_enter > 0 gets here (the ranges are the cfg's).
    ROS_WARN_STREAM(pnh_.getNamespace() << ": link settings refused, the old ones hold: " << e.what());
    for (auto& link : links_)
    {
      link->model->setConfig(settings_);
    }
  }
}

void V2xChannelRos::onMessage(int index, const topic_tools::ShapeShifter::ConstPtr& msg)
{
  std::unique_lock<std::mutex> lock(mutex_);
  Link& link = *links_[index];
  const double t = now();
  const size_t bytes = msg->size();
  link.in_rate.add(t, bytes);
  if (!link.advertised)
  {
    link.pub = msg->advertise(pnh_, link.name + "_out", static_cast<uint32_t>(queue_size_));
    link.md5 = msg->getMD5Sum();
    link.datatype = msg->getDataType();
    link.advertised = true;
  }
  else if (msg->getMD5Sum() != link.md5)
  {
    // The output has the type of the first message: another type cannot go out on it.
    ++link.type_mismatch;
    ROS_WARN_STREAM_THROTTLE(5.0, pnh_.getNamespace() << ": " << link.input_topic << ": a " << msg->getDataType()
                                                      << " dropped, the output carries " << link.datatype << "; "
                                                      << link.type_mismatch << " so far");
    return;
  }
  const v2x::Transmission tx = link.model->send(t, bytes);
  if (!tx.delivered())
  {
    return;
  }
  queue_.push(Pending{tx.delivery_s, order_++, index, t, msg});
  ++link.pending;
  lock.unlock();
  wake_.notify_one();
}

void V2xChannelRos::deliveryLoop()
{
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stopping_)
  {
    if (queue_.empty())
    {
      wake_.wait(lock);
      continue;
    }
    const double due = queue_.top().due_s;
    const double t = now();
    if (due > t)
    {
      wake_.wait_until(lock, start_ + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(due)));
      continue;
    }
    Pending p = queue_.top();
    queue_.pop();
    Link& link = *links_[p.link];
    --link.pending;
    ++link.messages_out;
    link.bytes_out += p.msg->size();
    link.out_rate.add(t, p.msg->size());
    link.recent_latency.emplace_back(t, t - p.received_s);
    ros::Publisher pub = link.pub;
    lock.unlock();
    pub.publish(p.msg);
    lock.lock();
  }
}

dh_vlm::V2xLinkStats V2xChannelRos::statsLocked(Link& link, double t)
{
  while (!link.recent_latency.empty() && link.recent_latency.front().first <= t - stats_window_s_)
  {
    link.recent_latency.pop_front();
  }
  const v2x::ChannelCounters& c = link.model->counters();
  dh_vlm::V2xLinkStats s;
  s.input_topic = link.input_topic;
  s.output_topic = link.output_topic;
  s.messages_in = c.offered;
  s.messages_out = link.messages_out;
  s.messages_lost = c.lost;
  s.messages_queue_dropped = c.queue_dropped;
  s.messages_pending = link.pending;
  s.bytes_in = c.bytes_offered;
  s.bytes_out = link.bytes_out;
  s.bits_per_second_in = link.in_rate.bitsPerSecond(t);
  s.bits_per_second_in_overall = link.in_rate.overallBitsPerSecond(t);
  s.bits_per_second_out = link.out_rate.bitsPerSecond(t);
  s.bits_per_second_out_overall = link.out_rate.overallBitsPerSecond(t);
  double sum = 0, max = 0;
  for (const auto& [when, delay] : link.recent_latency)
  {
    sum += delay;
    max = std::max(max, delay);
  }
  s.latency_mean = link.recent_latency.empty() ? 0.0 : sum / static_cast<double>(link.recent_latency.size());
  s.latency_max = max;
  return s;
}

dh_vlm::V2xLinkStats V2xChannelRos::linkStats(int direction)
{
  std::lock_guard<std::mutex> lock(mutex_);
  return statsLocked(*links_.at(static_cast<size_t>(direction)), now());
}

void V2xChannelRos::onTimer(const ros::SteadyTimerEvent&)
{
  auto stats = boost::make_shared<dh_vlm::V2xChannelStats>();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const double t = now();
    stats->header.stamp = ros::Time::now();
    stats->window_s = stats_window_s_;
    stats->loss = settings_.loss;
    stats->latency = settings_.latency_s;
    stats->jitter = settings_.jitter_s;
    stats->bandwidth_bps = settings_.bandwidth_bps;
    stats->uplink = statsLocked(*links_[kUplink], t);
    stats->downlink = statsLocked(*links_[kDownlink], t);
  }
  stats_pub_.publish(stats);
  updater_.update();
}

void V2xChannelRos::diagnose(diagnostic_updater::DiagnosticStatusWrapper& status)
{
  std::lock_guard<std::mutex> lock(mutex_);
  const double t = now();
  bool dropping = false;
  for (auto& link : links_)
  {
    const dh_vlm::V2xLinkStats s = statsLocked(*link, t);
    const std::string& n = link->name;
    status.add(n + " topics", s.input_topic + " -> " + s.output_topic);
    status.add(n + " messages in", s.messages_in);
    status.add(n + " messages out", s.messages_out);
    status.add(n + " lost", s.messages_lost);
    status.add(n + " queue dropped", s.messages_queue_dropped);
    status.add(n + " pending", s.messages_pending);
    status.add(n + " wrong type dropped", link->type_mismatch);
    status.add(n + " bit/s in", s.bits_per_second_in);
    status.add(n + " bit/s out", s.bits_per_second_out);
    status.add(n + " bit/s in overall", s.bits_per_second_in_overall);
    status.add(n + " latency mean (s)", s.latency_mean);
    status.add(n + " latency max (s)", s.latency_max);
    dropping = dropping || s.messages_queue_dropped > 0;
  }
  status.add("loss", settings_.loss);
  status.add("latency (s)", settings_.latency_s);
  status.add("jitter (s)", settings_.jitter_s);
  status.add("bandwidth (bit/s)", settings_.bandwidth_bps);
  if (settings_.loss >= 1.0)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "link down (loss 1)");
  }
  else if (dropping)
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::WARN, "transmit queue overflowed (bandwidth too low)");
  }
  else
  {
    status.summary(diagnostic_msgs::DiagnosticStatus::OK, "carrying");
  }
}

}  // namespace rosglue
}  // namespace dh_vlm
