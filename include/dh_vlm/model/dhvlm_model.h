// What the infrastructure and the ego model share: the config, the backbone (Qwen2Weights for
// training and saving, a Qwen2Plan for inference), the tokenizer and prompt builder, the head
// registry and the two query projectors (agent and lane queries -> LLM width, placed into the
// prompt as embedding segments, scene_prompt.h).
//
// Head tensor names of both roles (HeadWeights, one safetensors file): agent_projector.*,
// lane_projector.* (QueryProjector); infrastructure: hla.*, temporal.*; ego: idle.*,
// planner.*, activation.*, plan_query.embedding [1, He] (the learned planning-query token of
// pass 2), coop_residual.{plan,latent}.* (ego_model.h).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "dh_vlm/model/dhvlm_config.h"
#include "dh_vlm/model/head_weights.h"
#include "dh_vlm/model/query_projector.h"
#include "dh_vlm/model/scene_prompt.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/text/tokenizer.h"

namespace dh_vlm
{
namespace model
{
class DhVlmModel
{
public:
  // The backbone must have config.llm's shapes (error naming the field otherwise); the heads
  // are declared with their initial values (seed 0; initRandomHeads to re-draw).
  DhVlmModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer);
  virtual ~DhVlmModel() = default;
  DhVlmModel(const DhVlmModel&) = delete;
  DhVlmModel& operator=(const DhVlmModel&) = delete;

  const DhVlmConfig& config() const
  {
    return config_;
  }
  HeadWeights& heads()
  {
    return heads_;
  }
  const HeadWeights& heads() const
  {
    return heads_;
  }
  void initRandomHeads(uint64_t seed)
  {
    heads_.initRandom(seed);
  }
  // The trainable backbone; an error once buildPlan(..., keep_weights = false) took it.
  bool hasWeights() const
  {
    return weights_ != nullptr;
  }
  nn::Qwen2Weights& weights();
  const nn::Qwen2Weights& weights() const;
  // The compute options the config asks for: storage from inference_storage (f32 when absent),
  // everything else the defaults. Nodelets and tools build their plans with these unless told
  // otherwise.
  nn::ComputeOptions inferenceOptions() const;
  // Builds the inference plan from the backbone. keep_weights = false moves the backbone into
  // the plan (its memory once, not twice: the 7B case); training and saving are then over.
  void buildPlan(const nn::ComputeOptions& options, bool keep_weights = true);
  bool hasPlan() const
  {
    return plan_ != nullptr;
  }
  const nn::Qwen2Plan& plan() const;

  const text::Tokenizer& tokenizer() const
  {
    return tokenizer_;
  }
  const PromptBuilder& promptBuilder() const
  {
    return prompts_;
  }
  ScenePrompt buildPrompt(const SceneInput& scene) const
  {
    return prompts_.build(scene);
  }
  const QueryProjector& agentProjector() const
  {
    return agent_proj_;
  }
  const QueryProjector& laneProjector() const
  {
    return lane_proj_;
  }
  // The prompt's segments with the projected agent and lane tokens.
  std::vector<nn::Segment> segments(const ScenePrompt& prompt) const;
  // A right-padded training batch (assembleBatch) with the projected tokens; appended[b]
  // [n_b, H] follows prompt b when given.
  PromptBatch batch(const std::vector<ScenePrompt>& prompts, const std::vector<torch::Tensor>& appended = {}) const;

  // Parameter counts: backbone (config), and the heads matching a regex.
  int64_t backboneParameters() const
  {
    return config_.llm.parameterCount();
  }

protected:
  DhVlmConfig config_;
  std::unique_ptr<nn::Qwen2Weights> weights_;
  std::shared_ptr<const nn::Qwen2Plan> plan_;
  text::Tokenizer tokenizer_;
  PromptBuilder prompts_;
  HeadWeights heads_;
  QueryProjector agent_proj_, lane_proj_;
};

// Checks that a backbone's shapes are those of the config (names the differing field).
void checkBackboneShapes(const nn::ModelConfig& expected, const nn::ModelConfig& got, const std::string& source);

}  // namespace model
}  // namespace dh_vlm
