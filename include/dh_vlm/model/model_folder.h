// Model folders, fresh models, and the parameter groups of the three training stages.
//
// A model folder is a Hugging Face Qwen2 folder plus ours:
//   config.json, model.safetensors (sharded as Qwen2Weights::save does)   the backbone
//   tokenizer.json                                                        a copy of the config's tokenizer
//   dhvlm.yaml     our config (dhvlm_config.h; backbone: ".", tokenizer: tokenizer.json)
//   heads.safetensors  every head tensor (HeadWeights), F32, metadata: dhvlm_role, dhvlm_name,
//                  dhvlm_fingerprint (infrastructure: its own; ego: the one it was trained with)
// Saving and loading round-trip exactly (f32 backbone: bit for bit).
//
// Training stages (paper §4.1): 1 = infrastructure backbone + its projectors; 2 = ego backbone
// + its projectors + planner + activation head; 3 = HLA + G + IDLE + the planning query, both
// backbones (and everything else) frozen.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "dh_vlm/model/ego_model.h"
#include "dh_vlm/model/infra_model.h"

namespace dh_vlm
{
namespace model
{
void saveModelFolder(const DhVlmModel& model, const std::string& folder);
// The shipped default model folder of a role: models/infra-tiny or models/ego-tiny, found by
// findPackagePath (common/package_paths.h, $DH_VLM_MODELS_DIR first). Every tool and nodelet
// defaults to these.
std::string defaultModelFolder(Role role);
// Role of a model folder (its dhvlm.yaml).
Role modelFolderRole(const std::string& folder);
// Loads a folder (backbone matrices in `storage`); the role must match.
std::unique_ptr<InfraModel> loadInfraModel(const std::string& folder, torch::ScalarType storage = torch::kFloat32);
std::unique_ptr<EgoModel> loadEgoModel(const std::string& folder, torch::ScalarType storage = torch::kFloat32);

// A fresh model of `config`: backbone from `llm_dir` (a Hugging Face Qwen2 folder, e.g.
// Qwen2.5-0.5B; its config replaces config.llm and its tokenizer.json, when present, the
// config's tokenizer) or, with llm_dir empty, random N(0, 0.02) in `storage`; heads random
// with `seed` (the backbone with seed + 1).
std::unique_ptr<InfraModel> newInfraModel(DhVlmConfig config, const std::string& llm_dir, uint64_t seed,
                                          torch::ScalarType storage = torch::kFloat32);
std::unique_ptr<EgoModel> newEgoModel(DhVlmConfig config, const std::string& llm_dir, uint64_t seed,
                                      torch::ScalarType storage = torch::kFloat32);

// The same backbone and tokenizer under another config of the same role and backbone (an
// ablation variant made at stage 3 from the stage-1 / stage-2 models): the heads are drawn
// fresh with `seed`, then every head tensor of `model` that `config` also declares with the
// same shape (projectors, planner, activation, temporal, ...) is copied over.
std::unique_ptr<InfraModel> reheadInfraModel(std::unique_ptr<InfraModel> model, DhVlmConfig config, uint64_t seed);
std::unique_ptr<EgoModel> reheadEgoModel(std::unique_ptr<EgoModel> model, DhVlmConfig config, uint64_t seed);

enum class TrainingStage
{
  kInfrastructure = 1,
  kEgo = 2,
  kLatent = 3,
};
// Sets requires_grad on both models for the stage (either may be null) and returns the
// stage's trainable tensors; everything else is frozen.
std::vector<torch::Tensor> applyTrainingStage(TrainingStage stage, InfraModel* infra, EgoModel* ego);

}  // namespace model
}  // namespace dh_vlm
