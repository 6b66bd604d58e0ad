// The infrastructure model (paper §3.2): the fused-scene prompt through the backbone with taps
// at the layer set S, HLA over the tapped states (eq. 2-3), the temporal aggregator G over the
// stream's last k HLA outputs (eq. 4, TemporalWindow), giving z_inf [M, H]; and the text advice
// T_inf, generated after the same prompt from its KV cache and parsed (infra_advice.h).
//
// Inference runs on the plan (buildPlan); training on the differentiable backbone
// (hlaBatch, lmBatch), both over the same prompt layout (scene_prompt.h).
#pragma once

#include <string>
#include <vector>

#include "dh_vlm/model/dhvlm_model.h"
#include "dh_vlm/model/hla.h"
#include "dh_vlm/model/infra_advice.h"
#include "dh_vlm/model/temporal_aggregator.h"
#include "dh_vlm/nn/generation.h"

namespace dh_vlm
{
namespace model
{
struct InfraStep
{
  ScenePrompt prompt;
  HlaOutput hla;              // z~_t [1, M, H], alpha, beta
  torch::Tensor z_inf;        // [M, H]: G over the window (the guidance to send)
  torch::Tensor last_logits;  // [vocab]: next-token logits after the prompt (advice starts here)
  bool new_sequence = false;  // the window was restarted by this frame
};

struct InfraAdviceOutput
{
  std::vector<int64_t> tokens;  // generated ids (stop token included when hit)
  std::string text;             // decoded, special tokens left out
  bool stopped = false;         // ended on a stop token
  AdviceParseResult parsed;
};

class InfraModel : public DhVlmModel
{
public:
  InfraModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer);

  const Hla& hla() const
  {
    return hla_;
  }
  const TemporalAggregator& temporal() const
  {
    return temporal_;
  }
  // fingerprint.h's modelFingerprint over this model's LLM config, HLA and G (weights included).
  std::string fingerprint() const;
  TemporalWindow newWindow() const
  {
    return TemporalWindow(config_.temporal);
  }

  // One frame: resets `state`, runs the prompt with taps S (the cache then holds the prompt),
  // HLA, pushes z~ into `window` under `frame` and returns G over the window. No grad.
  InfraStep step(const SceneInput& scene, int64_t frame, nn::RunState& state, TemporalWindow& window) const;
  // T_inf from the step's cache (truncated back to the prompt first, so that advice can be
  // drawn again from one step): decoding continues after the prompt (no recompute), sampling
  // restricted to the tokenizer's ids, stopping at <|im_end|> or <|endoftext|> or after
  // options.max_new_tokens (0: config advice_max_tokens); the text is parsed.
  InfraAdviceOutput advise(const InfraStep& step, nn::RunState& state, nn::GenerationOptions options = {}) const;

  // Training (differentiable): HLA over a padded batch of prompts, z~ [B, M, H].
  HlaOutput hlaBatch(const std::vector<ScenePrompt>& prompts) const;
  // Training (stage 1): logits of prompt + answer ids ([B, T, vocab], right-padded); `batch`
  // receives the layout (the answer of row b starts at its prompt length).
  nn::ForwardOutput lmBatch(const std::vector<ScenePrompt>& prompts, const std::vector<std::vector<int64_t>>& answers,
                            PromptBatch* batch = nullptr) const;

private:
  Hla hla_;
  TemporalAggregator temporal_;
};

}  // namespace model
}  // namespace dh_vlm
