// The ego model (paper §3.3): pass 1 over the ego prompt into a KV cache; IDLE on the pass-1
// states at the summary positions (PromptLayout::summary: last agent token, last lane token,
// last prompt token) with the infrastructure guidance z_inf; pass 2 appends the refined latent
// tokens and the learned planning query after the cached prefix and computes only those
// (prefix reuse; equal to a full recompute of prompt + appended tokens, tested). The planner
// reads the pass-1 state of the last prompt token (ego-only) or, cooperative, that state plus
// a learned projection of the planning query's pass-2 final-norm state; the same PlannerHead
// serves both. The activation head reads the pass-1 states at the summary positions
// (ego-only) or, cooperative, those plus a projection of the latent tokens' pass-2 states: P
// tokens either way.
//
// The two projections (coop_residual.plan.*, coop_residual.latent.*, [He, He] + [He]) start
// at zero, so a freshly added cooperative path plans exactly as ego-only and stage 3 can only
// add what the guidance tells (as zero-initialised adapters do). Without them the pass-2
// planning state is a different function of the scene, which the frozen planner had never
// seen: the cooperative path then started worse than ego-only, and 300 stage-3 steps left it
// behind (1.26 m against 1.18 m on validation for the tiny models).
#pragma once

#include <string>
#include <vector>

#include "dh_vlm/model/activation_head.h"
#include "dh_vlm/model/dhvlm_model.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/model/idle.h"
#include "dh_vlm/model/planner_head.h"

namespace dh_vlm
{
namespace model
{
struct EgoPass1
{
  ScenePrompt prompt;
  torch::Tensor hidden;   // pass-1 final-norm states [T, He]
  torch::Tensor summary;  // the states at layout.summary [P, He]
};

struct EgoOutput
{
  PlannerOutput plan;            // [1, N, 2]
  torch::Tensor activation;      // [1, cellsY, cellsX] occupancy logits
  torch::Tensor planning_state;  // [He]
  torch::Tensor latent;          // [P, He]: the states the activation head read
  bool cooperative = false;
};

// Training outputs of one batch (right-padded), all differentiable.
struct EgoTrainOutput
{
  PlannerOutput ego_only;        // planner on the pass-1 planning states [B, N, 2]
  torch::Tensor activation_ego;  // [B, cellsY, cellsX]
  // Cooperative (defined when z_inf was given): IDLE, pass 2 by full recompute.
  IdleOutput idle;
  PlannerOutput cooperative;
  torch::Tensor activation_coop;
};

class EgoModel : public DhVlmModel
{
public:
  EgoModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer);

  const Idle& idle() const
  {
    return idle_;
  }
  const PlannerHead& planner() const
  {
    return planner_;
  }
  const ActivationHead& activation() const
  {
    return activation_;
  }
  const torch::Tensor& planningQuery() const  // [1, He]
  {
    return plan_query_;
  }

  // The guidance this model accepts: the fingerprint and layers of the infrastructure model it
  // was trained with (config guidance_fingerprint / guidance_layers), M, H_inf.
  GuidanceExpectation guidanceExpectation() const;
  // Records the infrastructure model this ego model is trained with (saved with the model).
  void setGuidanceSource(const std::string& fingerprint, const std::vector<int64_t>& layers);
  // Stage 3 also records the latent kind of that model and the communication ratio N:1 it
  // trained at (config variant.guidance_latent, variant.ratio; evaluation follows the ratio).
  void setTrainedVariant(LatentKind guidance_latent, int ratio);
  // decodeGuidance against guidanceExpectation().
  GuidanceDecodeResult decode(const LatentGuidance& msg) const;

  // Inference on the plan (no grad). pass1 resets `state` and leaves the prompt in its cache.
  EgoPass1 pass1(const SceneInput& scene, nn::RunState& state) const;
  // IDLE on pass-1 summary states and z_inf [M, H_inf] -> refined [1, P, He].
  IdleOutput refine(const EgoPass1& p1, const torch::Tensor& z_inf) const;
  // Pass 2: truncates the cache to the prompt (so it may run again on one pass 1), appends
  // refined [P, He] and the planning query, returns their final-norm states [P + 1, He].
  torch::Tensor pass2(const EgoPass1& p1, const torch::Tensor& refined, nn::RunState& state) const;
  // Cooperative heads on pass2's states [P + 1, He] over the pass-1 states of the same prompt.
  EgoOutput headsCooperative(const EgoPass1& p1, const torch::Tensor& pass2_states) const;
  EgoOutput headsEgoOnly(const EgoPass1& p1) const;
  // All of it: cooperative with z_inf [M, H_inf], or ego-only.
  EgoOutput runCooperative(const SceneInput& scene, const torch::Tensor& z_inf, nn::RunState& state) const;
  EgoOutput runEgoOnly(const SceneInput& scene, nn::RunState& state) const;

  // Training over a batch: pass 1 on the differentiable backbone, the ego-only heads, and
  // with z_inf [B, M, H_inf] (guidance_valid [B, M], undefined: all valid) IDLE and pass 2 as
  // a full recompute of prompt + refined latent + planning query.
  EgoTrainOutput trainForward(const std::vector<ScenePrompt>& prompts, const torch::Tensor& z_inf = {},
                              const torch::Tensor& guidance_valid = {}) const;

private:
  // The cooperative states (header comment): base [.., He] + W pass2 [.., He] + b, one formula
  // for inference and training.
  torch::Tensor cooperativePlanState(const torch::Tensor& base, const torch::Tensor& pass2) const;
  torch::Tensor cooperativeLatent(const torch::Tensor& base, const torch::Tensor& pass2) const;

  Idle idle_;
  PlannerHead planner_;
  ActivationHead activation_;
  torch::Tensor plan_query_;  // [1, He]
  // Zero-initialised residual projections of the pass-2 states (header comment).
  torch::Tensor res_plan_w_, res_plan_b_;      // [He, He], [He]
  torch::Tensor res_latent_w_, res_latent_b_;  // [He, He], [He]
};

}  // namespace model
}  // namespace dh_vlm
