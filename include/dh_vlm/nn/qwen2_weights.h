// The weights of a Qwen2-architecture decoder (Qwen2ForCausalLM): the config, every weight
// declared once by its Hugging Face name with its expected shape, and the tensors. Used for
// loading, saving and training; inference runs on a Qwen2Plan built from them
// (qwen2_plan.h). Also the plain differentiable forward, which is both the training path and
// the reference every optimised inference path is tested against.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/model_config.h"

namespace dh_vlm
{
namespace nn
{
struct WeightSpec
{
  std::string name;  // Hugging Face tensor name
  std::vector<int64_t> shape;
};

// One decoder layer's tensors (handles into Qwen2Weights' named tensors).
struct LayerWeights
{
  torch::Tensor q_w, q_b, k_w, k_b, v_w, v_b;  // [nh d, h], [nh d], [nkv d, h], [nkv d], ...
  torch::Tensor o_w;                           // [h, nh d]
  torch::Tensor gate_w, up_w, down_w;          // [inter, h], [inter, h], [h, inter]
  torch::Tensor in_norm, post_norm;            // [h] fp32
};

// A run of input tokens: either token ids or continuous embeddings [n, hidden] (perception
// tokens, an injected latent). Empty positions continue from the previous segment (or the
// cache); otherwise one explicit position per token.
struct Segment
{
  std::vector<int64_t> tokens;
  torch::Tensor embeddings;
  std::vector<int64_t> positions;

  static Segment fromTokens(std::vector<int64_t> ids, std::vector<int64_t> positions = {});
  static Segment fromEmbeddings(torch::Tensor embeddings, std::vector<int64_t> positions = {});
  int64_t size() const;
};

enum class LogitsMode
{
  None,  // no vocabulary projection
  Last,  // last input position of each batch row
  All,   // every input position
};

struct ForwardOptions
{
  std::vector<int64_t> taps;  // layer indices 0..L-1 whose output residual stream to return
  LogitsMode logits = LogitsMode::Last;
};

struct ForwardOutput
{
  torch::Tensor hidden;                   // final RMSNorm output [B, T, hidden]
  torch::Tensor logits;                   // [B, T or 1, vocab] (undefined for LogitsMode::None)
  std::map<int64_t, torch::Tensor> taps;  // layer -> residual stream after it [B, T, hidden]
};

class Qwen2Weights
{
public:
  // Declares every weight, zero-filled, matrices in `storage` (norms 1, biases and norms fp32).
  // kInt8 is a plan storage (Qwen2Plan quantizes at build): the weights are held in fp32.
  explicit Qwen2Weights(const ModelConfig& config, torch::ScalarType storage = torch::kFloat32);
  // Reads the config (Hugging Face folder, or our YAML naming `weights`) and loads the
  // weights, matrices kept in `storage` (kInt8: in the checkpoint's bf16, otherwise fp32, so
  // that the plan quantizes the stored values without a second rounding).
  static Qwen2Weights fromPretrained(const std::string& path, torch::ScalarType storage = torch::kFloat32);
  // The dtype a checkpoint (as fromPretrained's path) stores model.embed_tokens.weight in,
  // read from the safetensors header only; throws naming the file when it is missing.
  static torch::ScalarType checkpointDtype(const std::string& path);

  const ModelConfig& config() const
  {
    return config_;
  }
  // Every weight, once, with its expected shape (HF names; lm_head.weight only if untied).
  const std::vector<WeightSpec>& specs() const
  {
    return specs_;
  }
  torch::ScalarType storage() const
  {
    return storage_;
  }
  // Loads a .safetensors file or HF folder (sharded or not), converting to this storage.
  // Missing, unexpected and wrongly shaped tensors are errors naming the file, the tensor
  // and both shapes. A tied model accepts (and ignores) a stored lm_head.weight, as Hugging
  // Face does.
  void load(const std::string& path);
  // Writes a Hugging Face Qwen2 folder: config.json + model.safetensors (sharded above
  // max_shard_bytes) in the storage dtype.
  void save(const std::string& folder, uint64_t max_shard_bytes = 4ull << 30) const;
  // Seeded N(0, std) weights generated directly in the storage dtype; norm weights
  // 1 + N(0, norm_std).
  void initRandom(uint64_t seed, double std = 0.02, double norm_std = 0.0);
  // The weight matrices converted to `storage` (new tensors; norms and biases shared).
  Qwen2Weights withStorage(torch::ScalarType storage) const;

  const LayerWeights& layer(int64_t i) const
  {
    return layers_.at(static_cast<size_t>(i));
  }
  const torch::Tensor& embedding() const  // [vocab, hidden]
  {
    return embed_w_;
  }
  const torch::Tensor& finalNorm() const  // [hidden]
  {
    return norm_w_;
  }
  const torch::Tensor& lmHead() const  // [vocab, hidden]; the embedding itself when tied
  {
    return lm_head_w_;
  }
  // Token embeddings (fp32) of ids of any shape; ids outside the vocabulary are an error.
  torch::Tensor embed(const torch::Tensor& ids) const;

  // Parameter groups by regular expression on HF names (e.g. "model\\.layers\\.(0|1)\\..*",
  // ".*norm.*"): the matching weights (the tensors themselves: in-place updates reach the
  // model), and freezing / unfreezing them. Returns the count.
  std::vector<std::pair<std::string, torch::Tensor>> named(const std::string& regex) const;
  int64_t setTrainable(const std::string& regex, bool trainable);
  std::vector<torch::Tensor> trainableParameters() const;

  // The plain op-by-op forward on these weights (ops.h): differentiable under grad mode, no
  // cache. embeds [B, T, hidden] fp32, positions [B, T] int64, valid [B, T] bool (undefined:
  // all valid).
  ForwardOutput forward(const torch::Tensor& embeds, const torch::Tensor& positions, const torch::Tensor& valid,
                        const ForwardOptions& options = {}) const;
  // Batch-1 convenience over segments (positions start at 0).
  ForwardOutput forward(const std::vector<Segment>& segments, const ForwardOptions& options = {}) const;

private:
  friend class Qwen2Plan;  // takes the layers out of its own copy while it packs them
  // Moves layer i's tensors out of this object (its names then no longer resolve).
  LayerWeights takeLayer(int64_t i);
  torch::Tensor declare(const std::string& name, std::vector<int64_t> shape, torch::ScalarType type);
  void bindLayers();

  ModelConfig config_;
  torch::ScalarType storage_;
  std::vector<WeightSpec> specs_;
  std::map<std::string, torch::Tensor> tensors_;  // HF name -> tensor
  std::vector<LayerWeights> layers_;
  torch::Tensor embed_w_, norm_w_, lm_head_w_;
};

// Segments -> embeds [1, T, hidden] fp32 and positions [1, T] int64, positions continuing
// from `next_position`; checks shapes and names the offending segment.
std::pair<torch::Tensor, torch::Tensor> assembleSegments(const std::vector<Segment>& segments,
                                                         const torch::Tensor& embedding, const ModelConfig& config,
                                                         int64_t next_position);
// Vocabulary-limited check of the ids, then the rows of `table` as fp32.
torch::Tensor embedTokens(const torch::Tensor& table, const torch::Tensor& ids, int64_t vocab);
// Checks of ForwardOptions against the layer count; throws naming the field.
void checkForwardOptions(const ForwardOptions& options, int64_t layers);
std::string shapeString(const std::vector<int64_t>& shape);

// Mean next-token cross-entropy of logits [B, T, V] against targets [B, T]; positions with
// valid == false (undefined: all valid) are left out.
torch::Tensor causalLmLoss(const torch::Tensor& logits, const torch::Tensor& targets, const torch::Tensor& valid);

}  // namespace nn
}  // namespace dh_vlm
