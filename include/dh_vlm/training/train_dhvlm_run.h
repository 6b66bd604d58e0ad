// The train_dhvlm tool as a function (the tool parses its flags into TrainDhvlmOptions): one
// training stage (stages.h) over a build_dataset sample set and make_qa's QA set, with
// checkpoints, resume and a stop after N steps; or the tokenizer corpus of the sample set.
// Outputs: OUT/model (stages 1, 2) or OUT/infra + OUT/ego (stage 3), model folders
// (model_folder.h); OUT/checkpoint, OUT/log.csv, OUT/val.csv, OUT/loss.png (trainer.h).
// Errors name "stage, config and output folder", "QA set", "stage 3 models", "tokenizer".
#pragma once

#include <cstddef>
#include <cstdint>
#include <ostream>
#include <string>

namespace dh_vlm
{
namespace training
{
struct TrainDhvlmOptions
{
  int stage = 0;       // 1, 2 or 3 (needed unless corpus is given)
  std::string config;  // training config (config/training/*.yaml)
  std::string data;    // training sample set
  std::string val_data, qa, val_qa;
  std::string out;                 // output folder
  std::string model_config;        // stages 1, 2: a fresh model's YAML ("": the tiny one of the role)
  std::string init;                // stages 1, 2: start from this model folder instead
  std::string llm;                 // stages 1, 2: Hugging Face Qwen2 folder as the fresh model's backbone
  std::string tokenizer;           // tokenizer.json replacing the model config's ("" keep)
  std::string infra_dir, ego_dir;  // stage 3: the stage 1 and stage 2 models
  uint64_t seed = 0;               // of a fresh model's weights
  int64_t steps = 0;               // > 0: overrides the config's step count
  bool resume = false;             // continue from OUT/checkpoint
  int64_t stop_after = 0;          // > 0: end this run after N more steps with a checkpoint
  // Non-empty: write the tokenizer corpus (the prompts' text of every sample in both roles and
  // the QA questions and answers of `qa`) to this file instead of training.
  std::string corpus;
};

struct TrainDhvlmResult
{
  // corpus: the lines written.
  std::size_t corpus_prompts = 0, corpus_qa = 0;
  // training: trainable parameters, the step trained from and to, the config's step count.
  int64_t trainable_parameters = 0;
  int64_t first_step = 0, last_step = 0, total_steps = 0;
  bool complete = false;  // reached total_steps: the model folders are written
  double recent_loss = 0.0;
  double seconds = 0.0;
};

// Progress and the closing line go to `out` ("train_dhvlm: ..." lines), the opening line to `log`.
TrainDhvlmResult runTrainDhvlm(const TrainDhvlmOptions& options, std::ostream& out, std::ostream& log);

}  // namespace training
}  // namespace dh_vlm
