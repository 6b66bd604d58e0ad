// What the cooperative model wrappers share (see include/dh_vlm/ros/model_nodelet_base.h).
#include "dh_vlm/ros/model_nodelet_base.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/cooperative_guidance.h"
#include "dh_vlm/ros/params.h"

namespace dh_vlm
{
namespace rosglue
{
namespace
{
struct ProcessSettings
{
  std::mutex mutex;
  std::optional<int> threads;  // set by the first caller
  std::string first;           // who that was
};

ProcessSettings& processSettings()
{
  static ProcessSettings s;
  return s;
}
}  // namespace

int configureModelProcess(const std::string& who, int threads)
{
  ProcessSettings& s = processSettings();
  std::lock_guard<std::mutex> lock(s.mutex);
  if (s.threads)
  {
    if (*s.threads != threads)
    {
      ROS_WARN_STREAM(who << ": threads " << threads << " ignored: this process runs " << *s.threads
                          << " compute threads, as " << s.first
                          << " set them first (the setting is process-wide; give the nodelets of one manager the "
                             "same threads)");
    }
    return *s.threads;
  }
  if (const std::string w = nn::openblasThreadsWarning(); !w.empty())
  {
    ROS_WARN_STREAM(who << ": " << w);
  }
  nn::setComputeThreads(threads);
  nn::useInferenceHeap();
  s.threads = threads;
  s.first = who;
  ROS_INFO_STREAM(who << ": process settings applied: " << threads << " compute threads, inference heap thresholds");
  return threads;
}

std::mutex& modelLoadMutex()
{
  static std::mutex m;
  return m;
}

ModelNodeletBase::ModelNodeletBase(ros::NodeHandle nh, ros::NodeHandle pnh, std::string name, std::string hardware_id)
    : nh_(nh), pnh_(pnh), name_(std::move(name)), updater_(nh, pnh)
{
  updater_.setHardwareID(hardware_id);
}

ModelNodeletBase::~ModelNodeletBase()
{
  stopLazyInputs();
}

bool ModelNodeletBase::inputsConnected() const
{
  std::lock_guard<std::mutex> lock(lazy_mutex_);
  return !lazy_ || connected_;
}

std::string ModelNodeletBase::modelFolderParam(model::Role role) const
{
  const std::string folder = requireParam<std::string>(pnh_, "model");
  return folder.empty() ? model::defaultModelFolder(role) : folder;
}

int ModelNodeletBase::positiveIntParam(const std::string& name) const
{
  const int v = requireParam<int>(pnh_, name);
  if (v < 1)
  {
    throw Error("", pnh_.resolveName(name), "must be >= 1, got " + std::to_string(v));
  }
  return v;
}

double ModelNodeletBase::nonNegativeParam(const std::string& name) const
{
  const double v = requireParam<double>(pnh_, name);
  if (!(v >= 0.0))
  {
    throw Error("", pnh_.resolveName(name), "must be >= 0 s, got " + std::to_string(v));
  }
  return v;
}

void ModelNodeletBase::subscribeCommand()
{
  commands_.emplace(nonNegativeParam("command_max_age"));
  command_sub_ = pnh_.subscribe("command", 10, &ModelNodeletBase::onCommand, this);
}

data::DrivingCommand ModelNodeletBase::commandAt(const ros::Time& stamp, bool* missing) const
{
  if (commands_)
  {
    if (const auto cmd = commands_->at(stamp.toSec()))
    {
      *missing = false;
      return *cmd;
    }
  }
  *missing = true;
  return data::DrivingCommand::kStraight;
}

void ModelNodeletBase::onCommand(const dh_vlm::DrivingCommand::ConstPtr& msg)
{
  try
  {
    commands_->add(msg->header.stamp.toSec(), fromDrivingCommandMsg(*msg));
  }
  catch (const Error& e)
  {
    ROS_WARN_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": command dropped: " << e.what());
  }
}

void ModelNodeletBase::onWorkError(const std::exception& e)
{
  ++model_errors_;
  ROS_ERROR_STREAM_THROTTLE(kWarnPeriod, pnh_.getNamespace() << ": frame failed: " << e.what());
}

void ModelNodeletBase::setLazyInputs(std::function<void()> connect, std::function<void()> disconnect)
{
  {
    std::lock_guard<std::mutex> lock(lazy_mutex_);
    connect_ = std::move(connect);
    disconnect_ = std::move(disconnect);
    lazy_ = true;
  }
  updateLazyInputs();  // a subscriber that came before this call
}

void ModelNodeletBase::stopLazyInputs()
{
  std::lock_guard<std::mutex> lock(lazy_mutex_);
  if (connected_ && disconnect_)
  {
    disconnect_();
  }
  connected_ = false;
  stopped_ = true;
}

void ModelNodeletBase::updateLazyInputs()
{
  std::lock_guard<std::mutex> lock(lazy_mutex_);
  if (!lazy_ || stopped_)
  {
    return;
  }
  bool wanted = false;
  for (const ros::Publisher& p : lazy_outputs_)
  {
    wanted = wanted || p.getNumSubscribers() > 0;
  }
  if (wanted && !connected_)
  {
    connect_();
    connected_ = true;
    ROS_DEBUG_STREAM(pnh_.getNamespace() << ": outputs subscribed: inputs connected");
  }
  else if (!wanted && connected_)
  {
    disconnect_();
    connected_ = false;
    ROS_DEBUG_STREAM(pnh_.getNamespace() << ": no subscriber left: inputs disconnected");
  }
}

void ModelNodeletBase::startDiagnostics()
{
  updater_.add(name_, this, &ModelNodeletBase::diagnose);
  diag_timer_ = nh_.createTimer(ros::Duration(1.0), [this](const ros::TimerEvent&) { updater_.force_update(); });
}

bool ModelNodeletBase::diagnoseIdle(diagnostic_updater::DiagnosticStatusWrapper& status) const
{
  if (inputsConnected())
  {
    return false;
  }
  status.summary(diagnostic_msgs::DiagnosticStatus::OK, "idle: no subscriber to the outputs, inputs not subscribed");
  return true;
}

}  // namespace rosglue
}  // namespace dh_vlm
