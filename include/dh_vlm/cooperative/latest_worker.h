// A worker thread that runs a function on the newest submitted input only: submitting while an
// input is still pending replaces it (the replaced one is dropped and counted), so a model that
// is slower than its input rate falls behind by at most one input instead of queueing up
// stale frames. Used by the InfraVlm and EgoVlm wrappers so that the models never run in the
// nodelet manager's callback queue.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>

namespace dh_vlm
{
namespace cooperative
{
template <class T>
class LatestWorker
{
public:
  // `work` runs on the worker thread, one input at a time; exceptions it throws are passed to
  // `on_error` (on the worker thread) and the worker goes on.
  LatestWorker(std::function<void(T&)> work, std::function<void(const std::exception&)> on_error)
      : work_(std::move(work)), on_error_(std::move(on_error)), thread_([this] { run(); })
  {
  }
  ~LatestWorker()
  {
    stop();
  }
  LatestWorker(const LatestWorker&) = delete;
  LatestWorker& operator=(const LatestWorker&) = delete;

  // Queues `input`; returns true when it replaced a pending (never processed) one.
  bool submit(T input)
  {
    bool replaced = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stopping_)
      {
        return false;
      }
      replaced = pending_.has_value();
      if (replaced)
      {
        ++dropped_;
      }
      pending_ = std::move(input);
      ++submitted_;
    }
    cv_.notify_one();
    return replaced;
  }

  // Stops after the input being processed (a pending one is discarded); idempotent.
  void stop()
  {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
      pending_.reset();
    }
    cv_.notify_one();
    if (thread_.joinable())
    {
      thread_.join();
    }
  }

  long dropped() const
  {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }
  long submitted() const
  {
    std::lock_guard<std::mutex> lock(mutex_);
    return submitted_;
  }
  long processed() const
  {
    std::lock_guard<std::mutex> lock(mutex_);
    return processed_;
  }
  // Whether nothing is pending or running.
  bool idle() const
  {
    std::lock_guard<std::mutex> lock(mutex_);
    return !pending_ && !busy_;
  }

private:
  void run()
  {
    for (;;)
    {
      T input;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait(lock, [this] { return stopping_ || pending_.has_value(); });
        if (stopping_)
        {
          return;
        }
        input = std::move(*pending_);
        pending_.reset();
        busy_ = true;
      }
      try
      {
        work_(input);
      }
      catch (const std::exception& e)
      {
        on_error_(e);
      }
      std::lock_guard<std::mutex> lock(mutex_);
      busy_ = false;
      ++processed_;
    }
  }

  std::function<void(T&)> work_;
  std::function<void(const std::exception&)> on_error_;
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::optional<T> pending_;
  bool stopping_ = false;
  bool busy_ = false;
  long dropped_ = 0;
  long submitted_ = 0;
  long processed_ = 0;
  std::thread thread_;  // last: starts after the state above exists
};

}  // namespace cooperative
}  // namespace dh_vlm
