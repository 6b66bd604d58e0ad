// Configuration of one DH-VLM model (infrastructure or ego): the backbone's shapes, the
// tokenizer, the prompt caps and every head's shape, read from and written to our YAML
// (config/models/dhvlm-*.yaml, and dhvlm.yaml inside a model folder, model_folder.h).
//
// YAML keys (paths relative to the YAML file; [] marks a role-specific block):
//   name: dhvlm-ego-tiny
//   role: infrastructure | ego
//   backbone: dhvlm-ego-tiny-llm.yaml   # nn config: our YAML or a Hugging Face folder / config.json
//   tokenizer: dhvlm_tokenizer/tokenizer.json
//   prompt: {max_agents: 32, max_lanes: 16}        # feature widths follow the role
//   projector_hidden: 0                            # agent/lane projector width after fc1 (0: LLM width)
//   variant: {...}       # which ablation of the paper this model is (below); absent: the full method
//   [infrastructure] hla: {layers: default | final | N | [tap, ...], latents: M, mlp_hidden: 0}
//                    temporal: {window: k, max_age: frames}
//                    advice_max_tokens: 160
//   [ego] idle: {heads: 4, mlp_hidden: 0, guidance_dim: H_inf, guidance_tokens: M}
//         planner: {mlp_hidden: 0, waypoints: 10, step_s: 0.5}
//         activation: {x_min_m, y_min_m, size_x_m, size_y_m, resolution_m, channels, upsample_stages}
//         guidance_fingerprint: ""               # of the infrastructure model trained with ("" none yet)
//         guidance_layers: []                    # its layer set, as carried by the guidance
//   inference_storage: int8    # optional: f32 | bf16 | int8, the storage the inference plan
//                              # keeps the backbone's matrices in where the caller names none
//                              # (absent: f32; int8: quantized per row at load, docs/model.md)
// Layer indices are 0-based taps (nn::ForwardOptions::taps): paper layer l in 1..L-1 is tap
// l-1. "default" picks 8 taps evenly from the paper's 1..L-1 (all of them when L-1 < 8);
// "final" is tap L-1 alone (the ablation "final layer only"); an integer N picks N taps the same
// way as "default" (|S| = N; 1 is the final layer alone).
//
// variant keys (all optional; an unknown key or value is an error naming the file and key):
//   [infrastructure] latent: hla | mlp               # mlp: "w/o HLA", S = the final layer
//                    qa_level: none | fundamental | fundamental+ego   # stage-1 QA it was trained on
//   [ego]            integration: idle | mlp         # mlp: "w/o IDLE"
//                    guidance_latent: hla | mlp      # the latent kind of the roadside model it was trained with
//                    ratio: N                        # the communication ratio N:1 of its stage-3 training
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dh_vlm/model/activation_head.h"
#include "dh_vlm/model/hla.h"
#include "dh_vlm/model/idle.h"
#include "dh_vlm/model/planner_head.h"
#include "dh_vlm/model/scene_prompt.h"
#include "dh_vlm/model/temporal_aggregator.h"
#include "dh_vlm/nn/model_config.h"

namespace dh_vlm
{
namespace model
{
constexpr int kDefaultLayerCount = 8;  // |S|

// The stage-1 QA levels of the paper's Table 3 (dataset/qa.h's two groups of question types).
enum class QaLevel
{
  kNone,            // no stage-1 QA
  kFundamental,     // scene_description, traffic_rules, presence, counting
  kFundamentalEgo,  // all types (the full method)
};
const char* qaLevelName(QaLevel level);  // "none", "fundamental", "fundamental+ego"
// Throws dh_vlm::Error("", "qa_level", ...) for another name.
QaLevel parseQaLevel(const std::string& name);
// Whether a QA type (dataset::qaTypes()) belongs to a level.
bool qaTypeInLevel(const std::string& type, QaLevel level);

// What a model folder is among the paper's ablations (Tables 3, 5, 6); the defaults are the
// full method, which is what a folder without the variant block is.
struct VariantConfig
{
  LatentKind latent = LatentKind::kHla;                  // infrastructure
  QaLevel qa_level = QaLevel::kFundamentalEgo;           // infrastructure
  IntegrationKind integration = IntegrationKind::kIdle;  // ego
  LatentKind guidance_latent = LatentKind::kHla;         // ego
  int ratio = 5;                                         // ego
};

struct DhVlmConfig
{
  std::string name = "dhvlm";
  Role role = Role::kEgo;
  nn::ModelConfig llm;    // backbone shapes
  std::string backbone;   // where llm came from (resolved; informational)
  std::string tokenizer;  // tokenizer.json (resolved path)
  PromptConfig prompt;    // feature widths set from the role
  int64_t projector_hidden = 0;
  VariantConfig variant;  // finalize copies latent into hla.kind and integration into idle.kind
  // Infrastructure.
  HlaConfig hla;
  TemporalConfig temporal;
  int64_t advice_max_tokens = 160;
  // Ego.
  IdleConfig idle;
  int64_t guidance_tokens = 1;  // M of the z_inf it takes
  PlannerConfig planner;
  ActivationConfig activation;
  std::string guidance_fingerprint;
  std::vector<int64_t> guidance_layers;
  std::string inference_storage;  // "" (f32) | f32 | bf16 | int8

  // Fills the widths that follow from llm and role (hidden sizes, feature widths) and checks
  // every block; throws dh_vlm::Error(source, field, ...).
  void finalize(const std::string& source);
};

// `count` taps spread evenly over the paper's layers 1..L-1 (taps 0..L-2), increasing.
std::vector<int64_t> defaultLayerSet(int64_t num_layers, int64_t count = kDefaultLayerCount);

// Defaults for a role on a backbone (what `--llm DIR` and the benchmark's Qwen2.5 shapes use).
DhVlmConfig defaultDhVlmConfig(Role role, const nn::ModelConfig& llm, const std::string& tokenizer);

// One line naming the variant, e.g. "infrastructure latent=hla layers=8 qa_level=fundamental+ego"
// or "ego integration=idle guidance_latent=hla guidance_layers=8 ratio=5".
std::string variantSummary(const DhVlmConfig& config);

// Reads our YAML (see above); the backbone config is read from the file it names.
DhVlmConfig loadDhVlmConfig(const std::string& path);
// Writes our YAML with `backbone` and `tokenizer` as given (relative to the written file).
void saveDhVlmConfig(const DhVlmConfig& config, const std::string& path, const std::string& backbone,
                     const std::string& tokenizer);

}  // namespace model
}  // namespace dh_vlm
