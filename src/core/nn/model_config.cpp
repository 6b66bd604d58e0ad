// Readers and writer of the Qwen2 model configuration (HF JSON and our YAML).
#include "dh_vlm/nn/model_config.h"

#include <filesystem>
#include <fstream>

#include <yaml-cpp/yaml.h>
#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/yaml_file.h"

namespace dh_vlm
{
namespace nn
{
namespace fs = std::filesystem;

int64_t ModelConfig::parameterCount() const
{
  const int64_t h = hidden_size, kv = num_key_value_heads * headDim();
  const int64_t per_layer = h * h + h + 2 * (kv * h + kv) + h * h  // q, k, v (+bias), o
                            + 3 * h * intermediate_size + 2 * h;   // mlp, two norms
  return vocab_size * h * (tie_word_embeddings ? 1 : 2) + num_hidden_layers * per_layer + h;
}

void ModelConfig::validate(const std::string& source) const
{
  auto positive = [&](int64_t v, const char* field)
  {
    if (v <= 0)
      throw Error(source, field, "must be a positive integer, got " + std::to_string(v));
  };
  positive(hidden_size, "hidden_size");
  positive(num_hidden_layers, "num_hidden_layers");
  positive(num_attention_heads, "num_attention_heads");
  positive(num_key_value_heads, "num_key_value_heads");
  positive(intermediate_size, "intermediate_size");
  positive(vocab_size, "vocab_size");
  positive(max_position_embeddings, "max_position_embeddings");
  if (hidden_size % num_attention_heads != 0)
    throw Error(
        source, "num_attention_heads",
        "hidden_size " + std::to_string(hidden_size) + " is not a multiple of " + std::to_string(num_attention_heads));
  if (headDim() % 2 != 0)
    throw Error(source, "num_attention_heads", "head dimension must be even for rotary embeddings");
  if (num_attention_heads % num_key_value_heads != 0)
    throw Error(source, "num_key_value_heads",
                std::to_string(num_attention_heads) + " attention heads are not a multiple of " +
                    std::to_string(num_key_value_heads));
  if (!(rope_theta > 0.0))
    throw Error(source, "rope_theta", "must be positive");
  if (!(rms_norm_eps > 0.0))
    throw Error(source, "rms_norm_eps", "must be positive");
}

namespace
{
template <typename T>
T jsonField(const nlohmann::json& j, const std::string& source, const char* field, bool required, T fallback)
{
  auto it = j.find(field);
  if (it == j.end() || it->is_null())
  {
    if (required)
      throw Error(source, field, "missing");
    return fallback;
  }
  try
  {
    return it->get<T>();
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(source, field, std::string("wrong type: ") + e.what());
  }
}

template <typename T>
T yamlField(const YAML::Node& n, const std::string& source, const char* field, bool required, T fallback)
{
  const YAML::Node v = n[field];
  if (!v || v.IsNull())
  {
    if (required)
      throw Error(source, field, "missing");
    return fallback;
  }
  try
  {
    return v.as<T>();
  }
  catch (const YAML::Exception& e)
  {
    throw Error(source, field, std::string("wrong type: ") + e.what());
  }
}
}  // namespace

ModelConfig loadHfConfig(const std::string& path)
{
  std::string file = path;
  if (fs::is_directory(path))
    file = (fs::path(path) / "config.json").string();
  std::ifstream in(file);
  if (!in)
    throw Error(file, "", "cannot open");
  nlohmann::json j;
  try
  {
    in >> j;
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(file, "", std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object())
    throw Error(file, "", "top level is not a JSON object");
  ModelConfig c;
  c.name = jsonField<std::string>(j, file, "model_type", false, "qwen2");
  c.hidden_size = jsonField<int64_t>(j, file, "hidden_size", true, 0);
  c.num_hidden_layers = jsonField<int64_t>(j, file, "num_hidden_layers", true, 0);
  c.num_attention_heads = jsonField<int64_t>(j, file, "num_attention_heads", true, 0);
  c.num_key_value_heads = jsonField<int64_t>(j, file, "num_key_value_heads", false, c.num_attention_heads);
  c.intermediate_size = jsonField<int64_t>(j, file, "intermediate_size", true, 0);
  c.vocab_size = jsonField<int64_t>(j, file, "vocab_size", true, 0);
  c.rope_theta = jsonField<double>(j, file, "rope_theta", false, 10000.0);
  c.rms_norm_eps = jsonField<double>(j, file, "rms_norm_eps", false, 1e-6);
  c.tie_word_embeddings = jsonField<bool>(j, file, "tie_word_embeddings", false, false);
  c.max_position_embeddings = jsonField<int64_t>(j, file, "max_position_embeddings", false, 32768);
  c.validate(file);
  return c;
}

ModelConfig loadYamlConfig(const std::string& path)
{
  YAML::Node n = loadYamlMapping(path);  // non-const: operator[] of a missing key stays chainable
  ModelConfig c;
  c.name = yamlField<std::string>(n, path, "name", false, fs::path(path).stem().string());
  c.hidden_size = yamlField<int64_t>(n, path, "hidden_size", true, 0);
  c.num_hidden_layers = yamlField<int64_t>(n, path, "num_hidden_layers", true, 0);
  c.num_attention_heads = yamlField<int64_t>(n, path, "num_attention_heads", true, 0);
  c.num_key_value_heads = yamlField<int64_t>(n, path, "num_key_value_heads", false, c.num_attention_heads);
  c.intermediate_size = yamlField<int64_t>(n, path, "intermediate_size", true, 0);
  c.vocab_size = yamlField<int64_t>(n, path, "vocab_size", true, 0);
  c.rope_theta = yamlField<double>(n, path, "rope_theta", false, 10000.0);
  c.rms_norm_eps = yamlField<double>(n, path, "rms_norm_eps", false, 1e-6);
  c.tie_word_embeddings = yamlField<bool>(n, path, "tie_word_embeddings", false, false);
  c.max_position_embeddings = yamlField<int64_t>(n, path, "max_position_embeddings", false, 32768);
  const std::string weights = yamlField<std::string>(n, path, "weights", false, "");
  if (!weights.empty())
  {
    fs::path w(weights);
    c.weights = w.is_absolute() ? w.string() : (fs::path(path).parent_path() / w).string();
  }
  c.validate(path);
  return c;
}

ModelConfig loadModelConfig(const std::string& path)
{
  const std::string ext = fs::path(path).extension().string();
  if (ext == ".yaml" || ext == ".yml")
    return loadYamlConfig(path);
  return loadHfConfig(path);
}

void saveHfConfig(const ModelConfig& c, const std::string& path)
{
  nlohmann::json j;
  j["architectures"] = {"Qwen2ForCausalLM"};
  j["model_type"] = "qwen2";
  j["hidden_act"] = "silu";
  j["hidden_size"] = c.hidden_size;
  j["num_hidden_layers"] = c.num_hidden_layers;
  j["num_attention_heads"] = c.num_attention_heads;
  j["num_key_value_heads"] = c.num_key_value_heads;
  j["intermediate_size"] = c.intermediate_size;
  j["vocab_size"] = c.vocab_size;
  j["rope_theta"] = c.rope_theta;
  j["rms_norm_eps"] = c.rms_norm_eps;
  j["tie_word_embeddings"] = c.tie_word_embeddings;
  j["max_position_embeddings"] = c.max_position_embeddings;
  j["torch_dtype"] = "float32";
  std::ofstream out(path);
  if (!out)
    throw Error(path, "", "cannot write");
  out << j.dump(2) << "\n";
}

}  // namespace nn
}  // namespace dh_vlm
