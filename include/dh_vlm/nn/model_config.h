// Shape and hyper-parameters of a Qwen2-architecture decoder, read from a Hugging Face
// config.json or from our own YAML under config/models/ (which may also name a weights folder).
#pragma once

#include <cstdint>
#include <string>

namespace dh_vlm
{
namespace nn
{
struct ModelConfig
{
  std::string name = "qwen2";
  int64_t hidden_size = 0;
  int64_t num_hidden_layers = 0;
  int64_t num_attention_heads = 0;
  int64_t num_key_value_heads = 0;
  int64_t intermediate_size = 0;
  int64_t vocab_size = 0;
  double rope_theta = 10000.0;
  double rms_norm_eps = 1e-6;
  bool tie_word_embeddings = false;
  int64_t max_position_embeddings = 32768;
  // Folder of HF weights named by a YAML config (resolved relative to the YAML file); empty
  // when the config came from config.json or names no weights.
  std::string weights;

  int64_t headDim() const
  {
    return hidden_size / num_attention_heads;
  }
  // Number of weights (embedding counted once when tied).
  int64_t parameterCount() const;
  // Throws dh_vlm::Error(source, field, ...) when a field is missing its constraints.
  void validate(const std::string& source) const;
};

// Reads a Hugging Face config.json (a file, or a folder holding one).
ModelConfig loadHfConfig(const std::string& path);
// Reads our YAML model config: keys as in config.json, plus optional `name` and `weights`.
ModelConfig loadYamlConfig(const std::string& path);
// Picks the reader by file suffix (.yaml/.yml -> YAML) or folder (config.json inside).
ModelConfig loadModelConfig(const std::string& path);
// Writes a Hugging Face config.json for a Qwen2ForCausalLM with these shapes.
void saveHfConfig(const ModelConfig& config, const std::string& path);

}  // namespace nn
}  // namespace dh_vlm
