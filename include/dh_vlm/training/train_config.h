// Hyper-parameters of one training stage (paper §4.1), read from our YAML
// (config/training/*.yaml): one file holds the three stages' blocks, each block fills a
// StageConfig over the defaults below.
//
//   stage1: {learning_rate: 1.0e-5, warmup_steps: 100, steps: 2000, batch_size: 8, ...}
//   stage2: {...}
//   stage3: {...}
//
// Keys of a block (all optional): learning_rate, min_lr_ratio (cosine floor as a fraction of
// learning_rate), weight_decay (AdamW, 0.03), beta1, beta2, eps, warmup_steps (linear from 0),
// steps (optimiser steps in all), batch_size, grad_clip (global L2 norm; 0: off), seed,
// checkpoint_every, log_every, validate_every (steps; validation also runs at the end of each
// epoch and of the run), val_samples (validation subset size), max_answer_tokens (stage 1:
// longer answers are cut), waypoint_weight, collision_weight, collision_margin_m,
// activation_weight, activation_pos_weight (BCE weight of occupied cells), ratio (stage 3:
// communication ratio of the guidance schedule), max_guidance_age_s (stage 3: older scheduled
// guidance trains the ego-only fallback instead), train_planner and ego_only_weight (stage 3,
// below), collision_ego_length_m, relevance_weight and relevance_radius_m (below).
//
// A recipe may also hold a top-level variant block (beside the stage blocks): which of the
// paper's ablations train_dhvlm makes (RecipeVariant below; absent: the full method).
//   variant: {latent: hla | mlp, layers: N | default | final, integration: idle | mlp,
//             qa_level: none | fundamental | fundamental+ego,
//             infra_model_config: PATH, ego_model_config: PATH}   # fresh models' YAML (relative)
// The communication ratio is stage3.ratio. A recipe may build on another, "base: tiny.yaml"
// (relative to it): the base's stage blocks and variant keys first, this file's keys over them.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "dh_vlm/model/dhvlm_config.h"

namespace dh_vlm
{
namespace training
{
struct StageConfig
{
  int stage = 1;
  double learning_rate = 1e-4;
  double min_lr_ratio = 0.1;
  double weight_decay = 0.03;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  int64_t warmup_steps = 100;
  int64_t steps = 1000;
  int64_t batch_size = 8;
  double grad_clip = 1.0;
  uint64_t seed = 0;
  int64_t checkpoint_every = 100;
  int64_t log_every = 10;
  int64_t validate_every = 0;  // 0: only at epoch ends and the end
  int64_t val_samples = 64;
  int64_t max_answer_tokens = 160;
  double waypoint_weight = 1.0;
  double collision_weight = 0.5;
  double collision_margin_m = 0.5;
  double activation_weight = 1.0;
  double activation_pos_weight = 10.0;
  // Stage 3: extra weight of the cells of roadside-only agents in the activation loss
  // (losses.h); 0 is the plain loss.
  double activation_roadside_weight = 0.0;
  // Stages 2, 3: the ego length (m) of the collision term's body (losses.h collisionLoss); 0:
  // the point ego about the waypoint. The evaluator's ego is 4.084 m long.
  double collision_ego_length_m = 0.0;
  // Stage 3: the cooperative path's waypoint and collision losses weigh samples where a
  // roadside-only agent is on the ego's road (losses.h roadsideOnPath at relevance_radius_m)
  // 1 + relevance_weight times: those few frames are what the guidance is for, and in an
  // unweighted batch the rest drown them. 0: every sample alike.
  double relevance_weight = 0.0;
  double relevance_radius_m = 3.0;
  int ratio = 5;
  double max_guidance_age_s = 0.5;
  // Stage 3 beyond the paper's parameter set: also fine-tune the planner head (shared by the
  // cooperative and the ego-only path), with the ego-only path's planning loss at
  // ego_only_weight beside the cooperative one so that the shared head keeps serving both.
  bool train_planner = false;
  double ego_only_weight = 0.0;
  // Stage 1: each QA pair of a listed type appears this many times per epoch (e.g.
  // {recommendation: 10}): the advice answers are rare (a few % of the set) and the longest,
  // and the advice parser needs all of their format.
  std::map<std::string, int64_t> qa_repeat;

  // Throws dh_vlm::Error(source, "stageN.<field>", ...) for a value out of range.
  void validate(const std::string& source) const;
};

// Reads block "stage<stage>" of `path` over the defaults (an absent block: the defaults).
// Unknown keys are an error naming them (a typo must not silently keep a default).
StageConfig loadStageConfig(const std::string& path, int stage);

struct RecipeVariant
{
  model::LatentKind latent = model::LatentKind::kHla;
  // |S|: 0 keeps the model config's own layer set ("default" in the recipe); 1 the final layer.
  int64_t layers = 0;
  model::IntegrationKind integration = model::IntegrationKind::kIdle;
  model::QaLevel qa_level = model::QaLevel::kFundamentalEgo;
  // Fresh stage-1 / stage-2 models' config (model YAML, resolved); "" the tiny one of the role.
  std::string infra_model_config, ego_model_config;
};

// The recipe's variant block (an absent block: the defaults). Unknown keys and values are
// errors naming the file and "variant.<key>".
RecipeVariant loadRecipeVariant(const std::string& path);
// A model config made that variant (its role's part of it: infrastructure latent, layers and
// qa_level; ego integration), finalized. Errors name `source` (a layer count the backbone
// cannot give, ...).
void applyRecipeVariant(const RecipeVariant& variant, model::DhVlmConfig& config, const std::string& source);
// Learning rate at optimiser step `step` (0-based): linear warm-up from lr / warmup to lr over
// warmup_steps, then cosine from lr down to lr * min_lr_ratio at `steps`.
double learningRateAt(const StageConfig& config, int64_t step);

}  // namespace training
}  // namespace dh_vlm
