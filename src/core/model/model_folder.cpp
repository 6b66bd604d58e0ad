// Model folders (save/load), fresh models, training-stage parameter groups.
#include "dh_vlm/model/model_folder.h"

#include <filesystem>

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"

namespace fs = std::filesystem;

namespace dh_vlm
{
namespace model
{
namespace
{
const char kConfigFile[] = "dhvlm.yaml";
const char kHeadsFile[] = "heads.safetensors";
const char kTokenizerFile[] = "tokenizer.json";

std::string modelFingerprintOf(const DhVlmModel& m)
{
  if (const auto* infra = dynamic_cast<const InfraModel*>(&m))
    return infra->fingerprint();
  return m.config().guidance_fingerprint;
}

template <typename Model>
std::unique_ptr<Model> loadFolder(const std::string& folder, torch::ScalarType storage, Role role)
{
  const std::string cfg_path = (fs::path(folder) / kConfigFile).string();
  if (!fs::exists(cfg_path))
    throw Error(cfg_path, "", "missing: not a DH-VLM model folder");
  DhVlmConfig c = loadDhVlmConfig(cfg_path);
  if (c.role != role)
    throw Error(cfg_path, "role", std::string("is ") + roleName(c.role) + ", expected " + roleName(role));
  nn::Qwen2Weights w = nn::Qwen2Weights::fromPretrained(folder, storage);
  text::Tokenizer tok = text::Tokenizer::fromFile(c.tokenizer);
  auto m = std::make_unique<Model>(std::move(c), std::move(w), std::move(tok));
  const std::string heads_path = (fs::path(folder) / kHeadsFile).string();
  const auto meta = m->heads().load(heads_path);
  const auto r = meta.find("dhvlm_role");
  if (r == meta.end() || r->second != roleName(role))
    throw Error(heads_path, "dhvlm_role", std::string("metadata missing or not ") + roleName(role));
  return m;
}

template <typename Model>
std::unique_ptr<Model> fresh(DhVlmConfig c, const std::string& llm_dir, uint64_t seed, torch::ScalarType storage)
{
  std::unique_ptr<nn::Qwen2Weights> w;
  if (!llm_dir.empty())
  {
    c.llm = nn::loadModelConfig(llm_dir);
    c.backbone = llm_dir;
    const fs::path tok = fs::path(llm_dir) / kTokenizerFile;
    if (fs::exists(tok))
      c.tokenizer = tok.string();
    // Keep the layer set's size on a backbone of another depth.
    if (c.role == Role::kInfrastructure && (c.hla.layers.empty() || c.hla.layers.back() >= c.llm.num_hidden_layers))
      c.hla.layers = defaultLayerSet(c.llm.num_hidden_layers);
    c.finalize(llm_dir);
    w = std::make_unique<nn::Qwen2Weights>(nn::Qwen2Weights::fromPretrained(llm_dir, storage));
  }
  else
  {
    w = std::make_unique<nn::Qwen2Weights>(c.llm, storage);
    w->initRandom(seed + 1);
  }
  text::Tokenizer tok = text::Tokenizer::fromFile(c.tokenizer);
  auto m = std::make_unique<Model>(std::move(c), std::move(*w), std::move(tok));
  m->initRandomHeads(seed);
  return m;
}

template <typename Model>
std::unique_ptr<Model> rehead(std::unique_ptr<Model> old, DhVlmConfig c, uint64_t seed)
{
  if (c.role != old->config().role)
    throw Error(c.name, "role", "a re-headed model keeps its role");
  if (!old->hasWeights())
    throw Error(c.name, "backbone", "already moved into an inference plan");
  c.finalize(c.name);
  text::Tokenizer tok = text::Tokenizer::fromFile(c.tokenizer);
  auto m = std::make_unique<Model>(std::move(c), std::move(old->weights()), std::move(tok));
  m->initRandomHeads(seed);
  torch::NoGradGuard no_grad;
  const auto& from = old->heads().tensors();
  for (const auto& [name, t] : m->heads().tensors())
  {
    const auto it = from.find(name);
    if (it != from.end() && it->second.sizes() == t.sizes())
      t.copy_(it->second);  // the registry's own tensor: the model's members see it
  }
  return m;
}

int64_t setHeads(HeadWeights& h, const std::string& regex, bool on)
{
  return h.setTrainable(regex, on);
}

}  // namespace

std::string defaultModelFolder(Role role)
{
  return findPackagePath(role == Role::kInfrastructure ? "models/infra-tiny" : "models/ego-tiny", "DH_VLM_MODELS_DIR");
}

void saveModelFolder(const DhVlmModel& m, const std::string& folder)
{
  fs::create_directories(folder);
  m.weights().save(folder);
  const fs::path tok = fs::path(folder) / kTokenizerFile;
  std::error_code ec;
  if (!fs::exists(tok) || !fs::equivalent(m.config().tokenizer, tok, ec))
    fs::copy_file(m.config().tokenizer, tok, fs::copy_options::overwrite_existing);
  saveDhVlmConfig(m.config(), (fs::path(folder) / kConfigFile).string(), ".", kTokenizerFile);
  m.heads().save((fs::path(folder) / kHeadsFile).string(), {{"dhvlm_role", roleName(m.config().role)},
                                                            {"dhvlm_name", m.config().name},
                                                            {"dhvlm_fingerprint", modelFingerprintOf(m)}});
}

Role modelFolderRole(const std::string& folder)
{
  return loadDhVlmConfig((fs::path(folder) / kConfigFile).string()).role;
}

std::unique_ptr<InfraModel> loadInfraModel(const std::string& folder, torch::ScalarType storage)
{
  return loadFolder<InfraModel>(folder, storage, Role::kInfrastructure);
}

std::unique_ptr<EgoModel> loadEgoModel(const std::string& folder, torch::ScalarType storage)
{
  return loadFolder<EgoModel>(folder, storage, Role::kEgo);
}

std::unique_ptr<InfraModel> newInfraModel(DhVlmConfig config, const std::string& llm_dir, uint64_t seed,
                                          torch::ScalarType storage)
{
  return fresh<InfraModel>(std::move(config), llm_dir, seed, storage);
}

std::unique_ptr<EgoModel> newEgoModel(DhVlmConfig config, const std::string& llm_dir, uint64_t seed,
                                      torch::ScalarType storage)
{
  return fresh<EgoModel>(std::move(config), llm_dir, seed, storage);
}

std::unique_ptr<InfraModel> reheadInfraModel(std::unique_ptr<InfraModel> model, DhVlmConfig config, uint64_t seed)
{
  return rehead<InfraModel>(std::move(model), std::move(config), seed);
}

std::unique_ptr<EgoModel> reheadEgoModel(std::unique_ptr<EgoModel> model, DhVlmConfig config, uint64_t seed)
{
  return rehead<EgoModel>(std::move(model), std::move(config), seed);
}

std::vector<torch::Tensor> applyTrainingStage(TrainingStage stage, InfraModel* infra, EgoModel* ego)
{
  std::vector<torch::Tensor> params;
  auto collect = [&](const std::vector<torch::Tensor>& p) { params.insert(params.end(), p.begin(), p.end()); };
  const std::string projectors = "(agent|lane)_projector\\..*";
  if (infra)
  {
    const bool backbone = stage == TrainingStage::kInfrastructure;
    infra->weights().setTrainable(".*", backbone);
    setHeads(infra->heads(), ".*", false);
    if (stage == TrainingStage::kInfrastructure)
      setHeads(infra->heads(), projectors, true);
    if (stage == TrainingStage::kLatent)
      setHeads(infra->heads(), "(hla|temporal)\\..*", true);
    if (backbone)
      collect(infra->weights().trainableParameters());
    collect(infra->heads().trainableParameters());
  }
  if (ego)
  {
    const bool backbone = stage == TrainingStage::kEgo;
    ego->weights().setTrainable(".*", backbone);
    setHeads(ego->heads(), ".*", false);
    if (stage == TrainingStage::kEgo)
      setHeads(ego->heads(), "((agent|lane)_projector|planner|activation)\\..*", true);
    if (stage == TrainingStage::kLatent)
      setHeads(ego->heads(), "(idle|plan_query|coop_residual)\\..*", true);
    if (backbone)
      collect(ego->weights().trainableParameters());
    collect(ego->heads().trainableParameters());
  }
  return params;
}

}  // namespace model
}  // namespace dh_vlm
