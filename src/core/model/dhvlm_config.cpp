// Reader and writer of the DH-VLM model YAML (keys in the header).
#include "dh_vlm/model/dhvlm_config.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <yaml-cpp/yaml.h>

#include "dh_vlm/common/error.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/nn/yaml_file.h"

namespace fs = std::filesystem;

namespace dh_vlm
{
namespace model
{
namespace
{
template <typename T>
T get(const YAML::Node& n, const std::string& source, const std::string& field, const T& fallback)
{
  if (!n || !n.IsDefined() || n.IsNull())
    return fallback;
  try
  {
    return n.as<T>();
  }
  catch (const YAML::Exception&)
  {
    throw Error(source, field, "has the wrong type");
  }
}

YAML::Node child(const YAML::Node& n, const char* key)
{
  return n.IsMap() ? n[key] : YAML::Node();
}

// The variant block (keys in the header); absent: the full method.
void readVariant(const YAML::Node& v, const std::string& path, DhVlmConfig& c)
{
  if (!v || v.IsNull())
    return;
  if (!v.IsMap())
    throw Error(path, "variant", "must be a mapping");
  const bool infra = c.role == Role::kInfrastructure;
  for (const auto& kv : v)
  {
    const std::string key = kv.first.as<std::string>();
    const std::string field = "variant." + key;
    try
    {
      if (infra && key == "latent")
        c.variant.latent = parseLatentKind(get<std::string>(kv.second, path, field, ""));
      else if (infra && key == "qa_level")
        c.variant.qa_level = parseQaLevel(get<std::string>(kv.second, path, field, ""));
      else if (!infra && key == "integration")
        c.variant.integration = parseIntegrationKind(get<std::string>(kv.second, path, field, ""));
      else if (!infra && key == "guidance_latent")
        c.variant.guidance_latent = parseLatentKind(get<std::string>(kv.second, path, field, ""));
      else if (!infra && key == "ratio")
        c.variant.ratio = get<int>(kv.second, path, field, 5);
      else
        throw Error(path, field, std::string("unknown key for the ") + roleName(c.role) + " role");
    }
    catch (const Error& e)
    {
      if (e.file() == path)
        throw;
      throw Error(path, field, e.what());
    }
  }
}

std::string resolve(const std::string& source, const std::string& p)
{
  if (p.empty())
    return p;
  const fs::path path(p);
  return path.is_absolute() ? p : (fs::path(source).parent_path() / path).lexically_normal().string();
}

}  // namespace

const char* qaLevelName(QaLevel level)
{
  switch (level)
  {
    case QaLevel::kNone:
      return "none";
    case QaLevel::kFundamental:
      return "fundamental";
    case QaLevel::kFundamentalEgo:
      break;
  }
  return "fundamental+ego";
}

QaLevel parseQaLevel(const std::string& name)
{
  for (QaLevel l : {QaLevel::kNone, QaLevel::kFundamental, QaLevel::kFundamentalEgo})
    if (name == qaLevelName(l))
      return l;
  throw Error("", "qa_level", "unknown level '" + name + "' (none, fundamental or fundamental+ego)");
}

bool qaTypeInLevel(const std::string& type, QaLevel level)
{
  static const char* const kFundamentalTypes[] = {"scene_description", "traffic_rules", "presence", "counting"};
  if (level == QaLevel::kNone)
    return false;
  if (level == QaLevel::kFundamentalEgo)
    return true;
  for (const char* t : kFundamentalTypes)
    if (type == t)
      return true;
  return false;
}

std::string variantSummary(const DhVlmConfig& c)
{
  const VariantConfig& v = c.variant;
  if (c.role == Role::kInfrastructure)
    return std::string("infrastructure latent=") + latentKindName(v.latent) +
           " layers=" + std::to_string(c.hla.layers.size()) + " qa_level=" + qaLevelName(v.qa_level);
  return std::string("ego integration=") + integrationKindName(v.integration) +
         " guidance_latent=" + latentKindName(v.guidance_latent) +
         " guidance_layers=" + std::to_string(c.guidance_layers.size()) + " ratio=" + std::to_string(v.ratio);
}

std::vector<int64_t> defaultLayerSet(int64_t num_layers, int64_t count)
{
  const int64_t n = num_layers - 1;  // paper layers 1..L-1
  if (n <= 0)
    return {num_layers - 1};
  std::vector<int64_t> taps;
  if (n <= count)
  {
    for (int64_t l = 1; l <= n; ++l)
      taps.push_back(l - 1);
    return taps;
  }
  for (int64_t i = 1; i <= count; ++i)
  {
    const int64_t l = static_cast<int64_t>(std::llround(static_cast<double>(i) * static_cast<double>(n) / count));
    if (taps.empty() || l - 1 > taps.back())
      taps.push_back(l - 1);
  }
  return taps;
}

void DhVlmConfig::finalize(const std::string& source)
{
  llm.validate(source);
  const int64_t h = llm.hidden_size;
  prompt.agent_feature_dim = role == Role::kInfrastructure ? fusion::kFusedFeatureDim : perception::kAgentFeatureDim;
  prompt.lane_feature_dim = perception::kLaneFeatureDim;
  if (prompt.max_agents < 0)
    throw Error(source, "prompt.max_agents", "negative");
  if (prompt.max_lanes < 0)
    throw Error(source, "prompt.max_lanes", "negative");
  if (projector_hidden < 0)
    throw Error(source, "projector_hidden", "negative");
  if (!inference_storage.empty() && inference_storage != "f32" && inference_storage != "bf16" &&
      inference_storage != "int8")
    throw Error(source, "inference_storage", "is '" + inference_storage + "', expected f32, bf16 or int8");
  if (variant.ratio < 1)
    throw Error(source, "variant.ratio", "must be >= 1");
  hla.kind = variant.latent;
  idle.kind = variant.integration;
  try
  {
    if (role == Role::kInfrastructure)
    {
      hla.hidden = h;
      hla.validate(llm.num_hidden_layers);
      temporal.hidden = h;
      temporal.validate();
      if (advice_max_tokens < 1)
        throw Error("", "advice_max_tokens", "must be >= 1");
    }
    else
    {
      idle.ego_hidden = h;
      if (idle.infra_hidden <= 0)
        throw Error("", "idle.guidance_dim", "must be > 0 (the infrastructure model's width)");
      idle.validate();
      if (guidance_tokens < 1)
        throw Error("", "idle.guidance_tokens", "must be >= 1");
      planner.hidden = h;
      planner.validate();
      activation.hidden = h;
      activation.validate();
    }
  }
  catch (const Error& e)
  {
    throw Error(source, "", e.what());
  }
}

DhVlmConfig defaultDhVlmConfig(Role role, const nn::ModelConfig& llm, const std::string& tokenizer)
{
  DhVlmConfig c;
  c.name = std::string("dhvlm-") + roleName(role) + "-" + llm.name;
  c.role = role;
  c.llm = llm;
  c.tokenizer = tokenizer;
  c.hla.layers = defaultLayerSet(llm.num_hidden_layers);
  c.idle.infra_hidden = role == Role::kEgo ? 0 : llm.hidden_size;
  c.idle.num_heads = 4;
  c.finalize(c.name);
  return c;
}

DhVlmConfig loadDhVlmConfig(const std::string& path)
{
  YAML::Node n = nn::loadYamlMapping(path);  // non-const: operator[] of a missing key stays chainable
  DhVlmConfig c;
  c.name = get<std::string>(n["name"], path, "name", fs::path(path).stem().string());
  if (!n["role"])
    throw Error(path, "role", "missing");
  c.role = parseRole(get<std::string>(n["role"], path, "role", ""), path);
  const std::string backbone = get<std::string>(n["backbone"], path, "backbone", "");
  if (backbone.empty())
    throw Error(path, "backbone", "missing");
  c.backbone = resolve(path, backbone);
  c.llm = nn::loadModelConfig(c.backbone);
  c.tokenizer = resolve(path, get<std::string>(n["tokenizer"], path, "tokenizer", ""));
  if (c.tokenizer.empty())
    throw Error(path, "tokenizer", "missing");
  const YAML::Node p = n["prompt"];
  c.prompt.max_agents = get<int>(child(p, "max_agents"), path, "prompt.max_agents", 32);
  c.prompt.max_lanes = get<int>(child(p, "max_lanes"), path, "prompt.max_lanes", 16);
  c.projector_hidden = get<int64_t>(n["projector_hidden"], path, "projector_hidden", 0);

  const YAML::Node hla = n["hla"];
  const YAML::Node layers = child(hla, "layers");
  if (!layers || layers.IsNull() || (layers.IsScalar() && layers.as<std::string>() == "default"))
    c.hla.layers = defaultLayerSet(c.llm.num_hidden_layers);
  else if (layers.IsScalar() && layers.as<std::string>() == "final")
    c.hla.layers = {c.llm.num_hidden_layers - 1};
  else if (layers.IsScalar())
  {
    const int64_t count = get<int64_t>(layers, path, "hla.layers", 0);
    if (count < 1)
      throw Error(path, "hla.layers", "a layer count must be >= 1, got " + std::to_string(count));
    c.hla.layers = count == 1 ? std::vector<int64_t>{c.llm.num_hidden_layers - 1}
                              : defaultLayerSet(c.llm.num_hidden_layers, count);
    if (static_cast<int64_t>(c.hla.layers.size()) != count)
      throw Error(path, "hla.layers",
                  std::to_string(count) + " layers asked, the backbone has " +
                      std::to_string(c.llm.num_hidden_layers - 1) + " to choose from");
  }
  else
    c.hla.layers = get<std::vector<int64_t>>(layers, path, "hla.layers", {});
  c.hla.mlp_hidden = get<int64_t>(child(hla, "mlp_hidden"), path, "hla.mlp_hidden", 0);
  readVariant(n["variant"], path, c);
  if (c.variant.latent == LatentKind::kMlp && c.role == Role::kInfrastructure)
    c.hla.layers = {c.llm.num_hidden_layers - 1};  // w/o HLA reads the final layer
  c.hla.num_latents = get<int64_t>(child(hla, "latents"), path, "hla.latents", 1);
  const YAML::Node t = n["temporal"];
  c.temporal.window = get<int64_t>(child(t, "window"), path, "temporal.window", 5);
  c.temporal.max_age = get<int64_t>(child(t, "max_age"), path, "temporal.max_age", 10);
  c.advice_max_tokens = get<int64_t>(n["advice_max_tokens"], path, "advice_max_tokens", 160);

  const YAML::Node idle = n["idle"];
  c.idle.num_heads = get<int64_t>(child(idle, "heads"), path, "idle.heads", 4);
  c.idle.mlp_hidden = get<int64_t>(child(idle, "mlp_hidden"), path, "idle.mlp_hidden", 0);
  c.idle.infra_hidden = get<int64_t>(child(idle, "guidance_dim"), path, "idle.guidance_dim", 0);
  c.guidance_tokens = get<int64_t>(child(idle, "guidance_tokens"), path, "idle.guidance_tokens", 1);
  const YAML::Node pl = n["planner"];
  c.planner.mlp_hidden = get<int64_t>(child(pl, "mlp_hidden"), path, "planner.mlp_hidden", 0);
  c.planner.waypoints = get<int64_t>(child(pl, "waypoints"), path, "planner.waypoints", 10);
  c.planner.step_s = get<double>(child(pl, "step_s"), path, "planner.step_s", 0.5);
  const YAML::Node a = n["activation"];
  ActivationConfig& ac = c.activation;
  ac.x_min_m = get<double>(child(a, "x_min_m"), path, "activation.x_min_m", ac.x_min_m);
  ac.y_min_m = get<double>(child(a, "y_min_m"), path, "activation.y_min_m", ac.y_min_m);
  ac.size_x_m = get<double>(child(a, "size_x_m"), path, "activation.size_x_m", ac.size_x_m);
  ac.size_y_m = get<double>(child(a, "size_y_m"), path, "activation.size_y_m", ac.size_y_m);
  ac.resolution_m = get<double>(child(a, "resolution_m"), path, "activation.resolution_m", ac.resolution_m);
  ac.channels = get<int64_t>(child(a, "channels"), path, "activation.channels", ac.channels);
  ac.upsample_stages =
      get<int64_t>(child(a, "upsample_stages"), path, "activation.upsample_stages", ac.upsample_stages);
  c.guidance_fingerprint = get<std::string>(n["guidance_fingerprint"], path, "guidance_fingerprint", "");
  c.guidance_layers = get<std::vector<int64_t>>(n["guidance_layers"], path, "guidance_layers", {});
  c.inference_storage = get<std::string>(n["inference_storage"], path, "inference_storage", "");
  c.finalize(path);
  return c;
}

void saveDhVlmConfig(const DhVlmConfig& c, const std::string& path, const std::string& backbone,
                     const std::string& tokenizer)
{
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "name" << YAML::Value << c.name;
  e << YAML::Key << "role" << YAML::Value << roleName(c.role);
  e << YAML::Key << "backbone" << YAML::Value << backbone;
  e << YAML::Key << "tokenizer" << YAML::Value << tokenizer;
  e << YAML::Key << "prompt" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "max_agents" << YAML::Value
    << c.prompt.max_agents << YAML::Key << "max_lanes" << YAML::Value << c.prompt.max_lanes << YAML::EndMap;
  e << YAML::Key << "projector_hidden" << YAML::Value << c.projector_hidden;
  if (c.role == Role::kInfrastructure)
  {
    e << YAML::Key << "variant" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "latent" << YAML::Value
      << latentKindName(c.variant.latent) << YAML::Key << "qa_level" << YAML::Value << qaLevelName(c.variant.qa_level)
      << YAML::EndMap;
    e << YAML::Key << "hla" << YAML::Value << YAML::BeginMap << YAML::Key << "layers" << YAML::Value << YAML::Flow
      << c.hla.layers << YAML::Key << "latents" << YAML::Value << c.hla.num_latents << YAML::Key << "mlp_hidden"
      << YAML::Value << c.hla.mlp_hidden << YAML::EndMap;
    e << YAML::Key << "temporal" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "window" << YAML::Value
      << c.temporal.window << YAML::Key << "max_age" << YAML::Value << c.temporal.max_age << YAML::EndMap;
    e << YAML::Key << "advice_max_tokens" << YAML::Value << c.advice_max_tokens;
  }
  else
  {
    e << YAML::Key << "variant" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "integration"
      << YAML::Value << integrationKindName(c.variant.integration) << YAML::Key << "guidance_latent" << YAML::Value
      << latentKindName(c.variant.guidance_latent) << YAML::Key << "ratio" << YAML::Value << c.variant.ratio
      << YAML::EndMap;
    e << YAML::Key << "idle" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "heads" << YAML::Value
      << c.idle.num_heads << YAML::Key << "mlp_hidden" << YAML::Value << c.idle.mlp_hidden << YAML::Key
      << "guidance_dim" << YAML::Value << c.idle.infra_hidden << YAML::Key << "guidance_tokens" << YAML::Value
      << c.guidance_tokens << YAML::EndMap;
    e << YAML::Key << "planner" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key << "mlp_hidden"
      << YAML::Value << c.planner.mlp_hidden << YAML::Key << "waypoints" << YAML::Value << c.planner.waypoints
      << YAML::Key << "step_s" << YAML::Value << c.planner.step_s << YAML::EndMap;
    const ActivationConfig& a = c.activation;
    e << YAML::Key << "activation" << YAML::Value << YAML::Flow << YAML::BeginMap;
    e << YAML::Key << "x_min_m" << YAML::Value << a.x_min_m << YAML::Key << "y_min_m" << YAML::Value << a.y_min_m;
    e << YAML::Key << "size_x_m" << YAML::Value << a.size_x_m << YAML::Key << "size_y_m" << YAML::Value << a.size_y_m;
    e << YAML::Key << "resolution_m" << YAML::Value << a.resolution_m << YAML::Key << "channels" << YAML::Value
      << a.channels << YAML::Key << "upsample_stages" << YAML::Value << a.upsample_stages << YAML::EndMap;
    e << YAML::Key << "guidance_fingerprint" << YAML::Value << c.guidance_fingerprint;
    e << YAML::Key << "guidance_layers" << YAML::Value << YAML::Flow << c.guidance_layers;
  }
  if (!c.inference_storage.empty())
    e << YAML::Key << "inference_storage" << YAML::Value << c.inference_storage;
  e << YAML::EndMap;
  std::ofstream out(path);
  if (!out)
    throw Error(path, "", "cannot write");
  out << "# DH-VLM model config (include/dh_vlm/model/dhvlm_config.h)\n" << e.c_str() << "\n";
  if (!out)
    throw Error(path, "", "write failed");
}

}  // namespace model
}  // namespace dh_vlm
