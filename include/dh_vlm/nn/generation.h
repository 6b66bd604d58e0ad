// Autoregressive generation on a Qwen2Plan with a RunState's KV cache: greedy or seeded
// temperature / top-p sampling, stop tokens, a token budget and a per-token callback.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "dh_vlm/nn/qwen2_plan.h"

namespace dh_vlm
{
namespace nn
{
struct GenerationOptions
{
  int64_t max_new_tokens = 32;
  std::vector<int64_t> stop_tokens;  // generation ends after emitting one of these
  double temperature = 0.0;          // 0: greedy (argmax)
  double top_p = 1.0;                // nucleus mass kept when sampling
  uint64_t seed = 0;
};

// Called with each new token and its index; return false to stop early.
using TokenCallback = std::function<bool(int64_t token, int64_t index)>;

struct GenerationResult
{
  std::vector<int64_t> tokens;  // generated tokens (a stop token, if hit, is included)
  bool stopped = false;         // ended on a stop token or the callback
};

// Picks the next token from logits [vocab] (greedy when temperature == 0).
int64_t sampleToken(const torch::Tensor& logits, double temperature, double top_p, at::Generator& gen);

// Runs the prompt through the model (appending to state.cache, which may already hold a
// prefix) and then generates. Afterwards the cache holds the prompt and every generated token
// but the last (which has not been run through the model).
GenerationResult generate(const Qwen2Plan& model, const std::vector<Segment>& prompt, RunState& state,
                          const GenerationOptions& options, const TokenCallback& callback = nullptr);

}  // namespace nn
}  // namespace dh_vlm
