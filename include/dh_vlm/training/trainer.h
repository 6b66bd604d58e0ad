// The optimiser loop every stage shares: AdamW (decoupled weight decay) at the warm-up +
// cosine schedule of train_config.h, gradient clipping on the global norm, a seeded batch
// order, checkpoints and resume, a progress bar, a CSV log and a loss-curve PNG.
//
// Output folder (OUT):
//   OUT/checkpoint/   params.pt (the trainable tensors by name), optimizer.pt (AdamW state),
//                     state.json (step, names and shapes, the stage config); written to a
//                     temporary folder and renamed, so an interrupted write leaves the old one
//   OUT/log.csv       step,items,lr,loss,<parts...>,grad_norm,tokens_per_s,elapsed_s (items:
//                     training items seen before the step; loss: mean over the log interval)
//   OUT/val.csv       step,items,<validation metrics...>
//   OUT/loss.png      training loss (and validation loss when present) over steps
// Resume continues bit-identically: the batch order is a function of (seed, step), the
// optimiser state and the trainable tensors round-trip exactly, and nothing else carries
// state (no dropout).
#pragma once

#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>
#include <torch/optim.h>

#include "dh_vlm/training/train_config.h"

namespace dh_vlm
{
namespace training
{
struct NamedTensor
{
  std::string name;
  torch::Tensor tensor;
};

class Trainer
{
public:
  // params: the stage's trainable tensors (requires_grad set), names unique.
  Trainer(std::vector<NamedTensor> params, StageConfig config, std::string out_dir);
  ~Trainer();

  // Loads OUT/checkpoint (error naming the file when absent or when its tensors are not these
  // names and shapes) and truncates the logs to its step.
  void resume();
  int64_t step() const
  {
    return step_;
  }
  bool finished() const
  {
    return step_ >= config_.steps || (stop_at_ > 0 && step_ >= stop_at_);
  }
  // Ends this run at step `step` (< config.steps) with a checkpoint, to be resumed later (a
  // run split over sessions); the schedule stays that of config.steps.
  void stopAt(int64_t step)
  {
    stop_at_ = step;
  }
  bool complete() const
  {
    return step_ >= config_.steps;
  }
  const StageConfig& config() const
  {
    return config_;
  }
  double learningRate() const
  {
    return learningRateAt(config_, step_);
  }
  // Positions (into a data set of n items) of the batch at `step`: epoch e is a permutation of
  // 0..n-1 drawn from (seed, e); batches run through the epochs back to back.
  std::vector<size_t> batchIndices(int64_t step, size_t n) const;
  int64_t epochOf(int64_t step, size_t n) const;
  // Whether validation is due after the step just taken (epoch end, validate_every, last step).
  bool validationDue(size_t n) const;

  // One optimiser step on `loss` (backward, clip, AdamW at the scheduled rate); parts are
  // logged beside it, tokens counts toward tokens/s. Checkpoints every checkpoint_every steps
  // and at the end. Throws dh_vlm::Error when the loss is not finite (naming the step).
  void update(const torch::Tensor& loss, const std::map<std::string, double>& parts, int64_t tokens);
  void logValidation(const std::map<std::string, double>& metrics);
  void saveCheckpoint() const;
  // Redraws OUT/loss.png from the logs.
  void writeLossCurve() const;
  // Last logged training loss (smoothed over the log interval).
  double recentLoss() const;

private:
  void progress(double loss, double tokens_per_s) const;

  std::vector<NamedTensor> params_;
  StageConfig config_;
  std::string out_;
  std::unique_ptr<torch::optim::AdamW> optimizer_;
  int64_t step_ = 0;
  int64_t start_step_ = 0;
  int64_t stop_at_ = 0;
  std::chrono::steady_clock::time_point start_;
  double elapsed_before_ = 0.0;
  // Log rows since the start (or resume) for the curve; std::vector of (step, loss).
  std::vector<std::pair<int64_t, double>> train_curve_, val_curve_;
  double window_loss_ = 0.0;
  int64_t window_steps_ = 0, window_tokens_ = 0;
  std::chrono::steady_clock::time_point window_start_;
  std::vector<std::string> part_names_, val_names_;
  bool tty_ = false;
};

// Writes a line plot of (x, y) series as a PNG (OpenCV): y on a log scale when every value is
// positive. Series names label the legend.
void writeCurvePng(const std::string& path, const std::string& title,
                   const std::vector<std::pair<std::string, std::vector<std::pair<int64_t, double>>>>& series);

}  // namespace training
}  // namespace dh_vlm
