// Stage hyper-parameters from YAML and the learning-rate schedule (train_config.h).
#include "dh_vlm/training/train_config.h"

#include <cmath>
#include <filesystem>
#include <functional>
#include <map>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/yaml_file.h"

namespace dh_vlm
{
namespace training
{
void StageConfig::validate(const std::string& source) const
{
  const std::string b = "stage" + std::to_string(stage) + ".";
  auto need = [&](bool ok, const char* field, const char* what)
  {
    if (!ok)
      throw Error(source, b + field, what);
  };
  need(stage >= 1 && stage <= 3, "stage", "must be 1, 2 or 3");
  need(std::isfinite(learning_rate) && learning_rate > 0, "learning_rate", "must be > 0");
  need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio", "must be in [0, 1]");
  need(weight_decay >= 0, "weight_decay", "must be >= 0");
  need(beta1 >= 0 && beta1 < 1 && beta2 >= 0 && beta2 < 1, "beta1", "betas must be in [0, 1)");
  need(eps > 0, "eps", "must be > 0");
  need(steps >= 1, "steps", "must be >= 1");
  need(warmup_steps >= 0 && warmup_steps <= steps, "warmup_steps", "must be in [0, steps]");
  need(batch_size >= 1, "batch_size", "must be >= 1");
  need(grad_clip >= 0, "grad_clip", "must be >= 0");
  need(checkpoint_every >= 1, "checkpoint_every", "must be >= 1");
  need(log_every >= 1, "log_every", "must be >= 1");
  need(validate_every >= 0, "validate_every", "must be >= 0");
  need(val_samples >= 1, "val_samples", "must be >= 1");
  need(max_answer_tokens >= 1, "max_answer_tokens", "must be >= 1");
  need(waypoint_weight >= 0 && collision_weight >= 0 && activation_weight >= 0, "waypoint_weight",
       "loss weights must be >= 0");
  need(collision_margin_m >= 0, "collision_margin_m", "must be >= 0");
  need(activation_pos_weight > 0, "activation_pos_weight", "must be > 0");
  need(activation_roadside_weight >= 0, "activation_roadside_weight", "must be >= 0");
  need(activation_roadside_weight == 0 || stage == 3, "activation_roadside_weight", "only for stage 3");
  need(collision_ego_length_m >= 0, "collision_ego_length_m", "must be >= 0");
  need(relevance_weight >= 0, "relevance_weight", "must be >= 0");
  need(relevance_weight == 0 || stage == 3, "relevance_weight", "only for stage 3");
  need(relevance_radius_m > 0, "relevance_radius_m", "must be > 0");
  need(ratio >= 1, "ratio", "must be >= 1");
  need(max_guidance_age_s > 0, "max_guidance_age_s", "must be > 0");
  need(ego_only_weight >= 0, "ego_only_weight", "must be >= 0");
  need(!train_planner || stage == 3, "train_planner", "only for stage 3");
  need(qa_repeat.empty() || stage == 1, "qa_repeat", "only for stage 1");
  for (const auto& kv : qa_repeat)
    if (kv.second < 1)
      throw Error(source, b + "qa_repeat." + kv.first, "must be >= 1");
}

namespace
{
constexpr int kMaxBaseDepth = 8;  // a chain of base recipes longer than this is taken for a cycle

// The recipe a recipe builds on (its "base" key, relative to it), "" when none.
std::string baseOf(const YAML::Node& root, const std::string& path, int depth)
{
  const YAML::Node b = root["base"];
  if (!b || b.IsNull())
    return "";
  if (!b.IsScalar())
    throw Error(path, "base", "must be the path of a recipe");
  if (depth >= kMaxBaseDepth)
    throw Error(path, "base", "more than " + std::to_string(kMaxBaseDepth) + " nested base recipes (a cycle?)");
  const std::filesystem::path p(b.as<std::string>());
  return p.is_absolute() ? p.string() : (std::filesystem::path(path).parent_path() / p).lexically_normal().string();
}

void readStageBlock(const std::string& path, int stage, StageConfig& c, int depth)
{
  const YAML::Node root = nn::loadYamlMapping(path);
  const std::string base = baseOf(root, path, depth);
  if (!base.empty())
    readStageBlock(base, stage, c, depth + 1);
  const std::string block = "stage" + std::to_string(stage);
  const YAML::Node n = root[block];
  if (n && !n.IsNull())
  {
    if (!n.IsMap())
      throw Error(path, block, "must be a mapping");
    std::map<std::string, std::function<void(const YAML::Node&)>> keys = {
        {"learning_rate", [&](const YAML::Node& v) { c.learning_rate = v.as<double>(); }},
        {"min_lr_ratio", [&](const YAML::Node& v) { c.min_lr_ratio = v.as<double>(); }},
        {"weight_decay", [&](const YAML::Node& v) { c.weight_decay = v.as<double>(); }},
        {"beta1", [&](const YAML::Node& v) { c.beta1 = v.as<double>(); }},
        {"beta2", [&](const YAML::Node& v) { c.beta2 = v.as<double>(); }},
        {"eps", [&](const YAML::Node& v) { c.eps = v.as<double>(); }},
        {"warmup_steps", [&](const YAML::Node& v) { c.warmup_steps = v.as<int64_t>(); }},
        {"steps", [&](const YAML::Node& v) { c.steps = v.as<int64_t>(); }},
        {"batch_size", [&](const YAML::Node& v) { c.batch_size = v.as<int64_t>(); }},
        {"grad_clip", [&](const YAML::Node& v) { c.grad_clip = v.as<double>(); }},
        {"seed", [&](const YAML::Node& v) { c.seed = v.as<uint64_t>(); }},
        {"checkpoint_every", [&](const YAML::Node& v) { c.checkpoint_every = v.as<int64_t>(); }},
        {"log_every", [&](const YAML::Node& v) { c.log_every = v.as<int64_t>(); }},
        {"validate_every", [&](const YAML::Node& v) { c.validate_every = v.as<int64_t>(); }},
        {"val_samples", [&](const YAML::Node& v) { c.val_samples = v.as<int64_t>(); }},
        {"max_answer_tokens", [&](const YAML::Node& v) { c.max_answer_tokens = v.as<int64_t>(); }},
        {"waypoint_weight", [&](const YAML::Node& v) { c.waypoint_weight = v.as<double>(); }},
        {"collision_weight", [&](const YAML::Node& v) { c.collision_weight = v.as<double>(); }},
        {"collision_margin_m", [&](const YAML::Node& v) { c.collision_margin_m = v.as<double>(); }},
        {"activation_weight", [&](const YAML::Node& v) { c.activation_weight = v.as<double>(); }},
        {"activation_pos_weight", [&](const YAML::Node& v) { c.activation_pos_weight = v.as<double>(); }},
        {"activation_roadside_weight", [&](const YAML::Node& v) { c.activation_roadside_weight = v.as<double>(); }},
        {"collision_ego_length_m", [&](const YAML::Node& v) { c.collision_ego_length_m = v.as<double>(); }},
        {"relevance_weight", [&](const YAML::Node& v) { c.relevance_weight = v.as<double>(); }},
        {"relevance_radius_m", [&](const YAML::Node& v) { c.relevance_radius_m = v.as<double>(); }},
        {"ratio", [&](const YAML::Node& v) { c.ratio = v.as<int>(); }},
        {"max_guidance_age_s", [&](const YAML::Node& v) { c.max_guidance_age_s = v.as<double>(); }},
        {"train_planner", [&](const YAML::Node& v) { c.train_planner = v.as<bool>(); }},
        {"ego_only_weight", [&](const YAML::Node& v) { c.ego_only_weight = v.as<double>(); }},
        {"qa_repeat",
         [&](const YAML::Node& v)
         {
           if (!v.IsMap())
             throw Error(path, block + ".qa_repeat", "must be a mapping from QA type to a count");
           for (const auto& e : v)
             c.qa_repeat[e.first.as<std::string>()] = e.second.as<int64_t>();
         }},
    };
    for (const auto& kv : n)
    {
      const std::string key = kv.first.as<std::string>();
      auto it = keys.find(key);
      if (it == keys.end())
        throw Error(path, block + "." + key, "unknown key");
      try
      {
        it->second(kv.second);
      }
      catch (const YAML::Exception& e)
      {
        throw Error(path, block + "." + key, std::string("bad value: ") + e.what());
      }
    }
  }
}

void readVariantBlock(const std::string& path, RecipeVariant& r, int depth)
{
  const YAML::Node root = nn::loadYamlMapping(path);
  const std::string base = baseOf(root, path, depth);
  if (!base.empty())
    readVariantBlock(base, r, depth + 1);
  const YAML::Node v = root["variant"];
  if (!v || v.IsNull())
    return;
  if (!v.IsMap())
    throw Error(path, "variant", "must be a mapping");
  const std::filesystem::path dir = std::filesystem::path(path).parent_path();
  for (const auto& kv : v)
  {
    const std::string key = kv.first.as<std::string>();
    const std::string field = "variant." + key;
    try
    {
      if (!kv.second.IsScalar())
        throw Error(path, field, "must be a scalar");
      const std::string value = kv.second.as<std::string>();
      if (key == "latent")
        r.latent = model::parseLatentKind(value);
      else if (key == "integration")
        r.integration = model::parseIntegrationKind(value);
      else if (key == "qa_level")
        r.qa_level = model::parseQaLevel(value);
      else if (key == "layers")
      {
        if (value == "default")
          r.layers = 0;
        else if (value == "final")
          r.layers = 1;
        else
        {
          r.layers = kv.second.as<int64_t>();
          if (r.layers < 1)
            throw Error(path, field, "a layer count must be >= 1 (or default, final)");
        }
      }
      else if (key == "infra_model_config" || key == "ego_model_config")
      {
        const std::filesystem::path p(value);
        (key == "infra_model_config" ? r.infra_model_config : r.ego_model_config) =
            p.is_absolute() ? value : (dir / p).lexically_normal().string();
      }
      else
        throw Error(path, field,
                    "unknown key (latent, layers, integration, qa_level, infra_model_config, ego_model_config)");
    }
    catch (const YAML::Exception& e)
    {
      throw Error(path, field, std::string("bad value: ") + e.what());
    }
    catch (const Error& e)
    {
      if (e.file() == path)
        throw;
      throw Error(path, field, e.what());
    }
  }
}
}  // namespace

StageConfig loadStageConfig(const std::string& path, int stage)
{
  StageConfig c;
  c.stage = stage;
  readStageBlock(path, stage, c, 0);
  c.validate(path);
  return c;
}

RecipeVariant loadRecipeVariant(const std::string& path)
{
  RecipeVariant r;
  readVariantBlock(path, r, 0);
  if (r.latent == model::LatentKind::kMlp && r.layers > 1)
    throw Error(path, "variant.layers", "the MLP latent (w/o HLA) reads the final layer only");
  return r;
}

void applyRecipeVariant(const RecipeVariant& r, model::DhVlmConfig& c, const std::string& source)
{
  if (c.role == model::Role::kInfrastructure)
  {
    c.variant.latent = r.latent;
    c.variant.qa_level = r.qa_level;
    const int64_t n = c.llm.num_hidden_layers;
    if (r.latent == model::LatentKind::kMlp || r.layers == 1)
      c.hla.layers = {n - 1};
    else if (r.layers > 1)
    {
      c.hla.layers = model::defaultLayerSet(n, r.layers);
      if (static_cast<int64_t>(c.hla.layers.size()) != r.layers)
        throw Error(
            source, "variant.layers",
            std::to_string(r.layers) + " layers asked, the backbone has " + std::to_string(n - 1) + " to choose from");
    }
  }
  else
    c.variant.integration = r.integration;
  c.finalize(source);
}

double learningRateAt(const StageConfig& c, int64_t step)
{
  if (c.warmup_steps > 0 && step < c.warmup_steps)
    return c.learning_rate * static_cast<double>(step + 1) / static_cast<double>(c.warmup_steps);
  const int64_t decay = c.steps - c.warmup_steps;
  if (decay <= 0)
    return c.learning_rate;
  const double progress = std::min(1.0, static_cast<double>(step - c.warmup_steps) / static_cast<double>(decay));
  const double floor = c.learning_rate * c.min_lr_ratio;
  return floor + (c.learning_rate - floor) * 0.5 * (1.0 + std::cos(M_PI * progress));
}

}  // namespace training
}  // namespace dh_vlm
