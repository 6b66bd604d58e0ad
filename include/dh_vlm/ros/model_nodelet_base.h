// What the cooperative model wrappers (InfraVlmRos, EgoVlmRos, PlannerRos) share, in one place:
//   - process-wide engine settings, applied once per process (configureModelProcess);
//   - model loading under the load-phase heap thresholds, one load at a time (loadModel);
//   - ModelNodeletBase: the node handles, the private parameters' checks (the model folder with
//     its default, positive counts, non-negative durations), the ~command input, the
//     LatestWorker with its error count and log, lazy inputs, the 1 Hz diagnostics and the
//     warning period.
//
// Process-wide settings. The nodelets of one manager share one process: torch's intra-op
// thread count (OpenMP) and glibc's heap thresholds (mallopt) hold for every nodelet in it,
// Perception and QueryFusion included, so they are not a nodelet's to set on its own. The first
// model nodelet loaded into a manager applies them (its `threads` parameter); a later one asking
// for another thread count gets a warning and the first value stays. OPENBLAS_NUM_THREADS=1
// must come from the launch environment (nn/runtime.h says why; a warning says when it did
// not). Loading a model switches the heap to the load thresholds and trims it afterwards
// (nn::LoadHeapScope); the thresholds are process-wide, so loads are serialised: two
// overlapping scopes would restore the inference thresholds while the other still loads.
//
// Lazy inputs: a wrapper lists the outputs whose subscribers it works for (advertiseLazy) and
// the inputs that drive its work (setLazyInputs: connect / disconnect); the inputs are
// subscribed while at least one of those outputs has a subscriber, as V2xChannel's typed
// uplink does. Which wrapper is lazy, and why InfraVlm is not: each wrapper's header comment.
#pragma once

#include "dh_vlm/cooperative/ego_state.h"
#include "dh_vlm/cooperative/latest_worker.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"

#include <dh_vlm/DrivingCommand.h>
#include <diagnostic_updater/diagnostic_updater.h>
#include <ros/ros.h>

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace rosglue
{
// Applies the process-wide engine settings once per process: torch intra-op threads and the
// inference heap thresholds (nn::setComputeThreads, nn::useInferenceHeap), and warns (once)
// when OPENBLAS_NUM_THREADS is not 1. `who` names the caller in the log. Returns the thread
// count in effect (the first caller's).
int configureModelProcess(const std::string& who, int threads);

// The process's lock for model loading (see loadModel).
std::mutex& modelLoadMutex();

// Runs load() (reading weights, building the plan) under the load-phase heap thresholds, one
// load at a time in the process; the heap is trimmed afterwards.
template <class Load>
auto loadModel(Load&& load) -> decltype(load())
{
  std::lock_guard<std::mutex> lock(modelLoadMutex());
  nn::LoadHeapScope load_heap;
  return load();
}

class ModelNodeletBase
{
public:
  // Throttle period of every repeated warning (s).
  static constexpr double kWarnPeriod = 5.0;

  virtual ~ModelNodeletBase();
  ModelNodeletBase(const ModelNodeletBase&) = delete;
  ModelNodeletBase& operator=(const ModelNodeletBase&) = delete;

  // Frames whose work threw (counted by the worker's error handler).
  long modelErrors() const
  {
    return model_errors_;
  }
  // Whether the lazy inputs are subscribed now (always true for a wrapper without lazy inputs).
  bool inputsConnected() const;

protected:
  // name: the diagnostics entry ("EgoVlm"); hardware_id: the diagnostics hardware id.
  ModelNodeletBase(ros::NodeHandle nh, ros::NodeHandle pnh, std::string name, std::string hardware_id);

  // Parameters (private namespace; a missing or bad one is a dh_vlm::Error naming it).
  // `model`: a model folder, "" = the shipped default of the role.
  std::string modelFolderParam(model::Role role) const;
  int positiveIntParam(const std::string& name) const;     // >= 1
  double nonNegativeParam(const std::string& name) const;  // >= 0 (durations)

  // ~command (dh_vlm/DrivingCommand) into a CommandHistory of command_max_age (parameter).
  // Subscribed at once and kept (cheap): the first frame after a lazy connect has its command.
  void subscribeCommand();
  // The command that applied at `stamp`; STRAIGHT when none within command_max_age (then
  // *missing is set).
  data::DrivingCommand commandAt(const ros::Time& stamp, bool* missing) const;

  // A LatestWorker over run; a throw from run is counted (modelErrors) and logged, throttled.
  template <class Job>
  std::unique_ptr<cooperative::LatestWorker<Job>> makeWorker(std::function<void(Job&)> run)
  {
    return std::make_unique<cooperative::LatestWorker<Job>>(std::move(run),
                                                            [this](const std::exception& e) { onWorkError(e); });
  }

  // An output of the lazy inputs: advertised on the private handle; its subscriber count
  // decides whether the inputs are connected.
  template <class M>
  ros::Publisher advertiseLazy(const std::string& topic, int queue)
  {
    const ros::SubscriberStatusCallback changed = [this](const ros::SingleSubscriberPublisher&) { updateLazyInputs(); };
    ros::Publisher p = pnh_.advertise<M>(topic, static_cast<uint32_t>(queue), changed, changed);
    {
      std::lock_guard<std::mutex> lock(lazy_mutex_);
      lazy_outputs_.push_back(p);
    }
    return p;
  }
  // Starts the lazy inputs: connect() now if an output already has a subscriber, later when the
  // first one subscribes; disconnect() when the last one leaves. Both run under one lock.
  void setLazyInputs(std::function<void()> connect, std::function<void()> disconnect);
  // Disconnects the lazy inputs for good (destruction: before the worker stops).
  void stopLazyInputs();

  // Starts the 1 Hz diagnostics (call last in the wrapper's constructor: diagnose is virtual).
  void startDiagnostics();
  virtual void diagnose(diagnostic_updater::DiagnosticStatusWrapper& status) = 0;
  // The summary of a wrapper whose lazy inputs are idle (nobody subscribed): OK, says so.
  // Returns true when it set it.
  bool diagnoseIdle(diagnostic_updater::DiagnosticStatusWrapper& status) const;

  ros::NodeHandle nh_, pnh_;

private:
  void onWorkError(const std::exception& e);
  void onCommand(const dh_vlm::DrivingCommand::ConstPtr& msg);
  void updateLazyInputs();

  std::string name_;
  diagnostic_updater::Updater updater_;
  ros::Timer diag_timer_;
  std::atomic<long> model_errors_{0};

  std::optional<cooperative::CommandHistory> commands_;
  ros::Subscriber command_sub_;

  mutable std::mutex lazy_mutex_;
  std::vector<ros::Publisher> lazy_outputs_;
  std::function<void()> connect_, disconnect_;
  bool lazy_ = false;
  bool stopped_ = false;
  bool connected_ = false;
};

}  // namespace rosglue
}  // namespace dh_vlm
