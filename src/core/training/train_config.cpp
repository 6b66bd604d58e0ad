// Stage hyper-parameters from YAML and the learning-rate schedule (train_config.h).
#include "dh_vlm/training/train_config.h"

#include <cmath>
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

StageConfig loadStageConfig(const std::string& path, int stage)
{
  StageConfig c;
  c.stage = stage;
  const YAML::Node root = nn::loadYamlMapping(path);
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
  c.validate(path);
  return c;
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
