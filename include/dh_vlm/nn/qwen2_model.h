// Qwen2-architecture decoder (Qwen2ForCausalLM) on libtorch: Hugging Face tensor names, any
// mix of token and embedding segments as input with explicit positions, taps of the residual
// stream after chosen layers (HLA), a KV cache for prefix reuse (IDLE's second pass), logits
// only where requested, 16-bit weight storage, and autograd training with padding masks and
// freezable parameter groups.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "dh_vlm/nn/compute_path.h"
#include "dh_vlm/nn/kv_cache.h"
#include "dh_vlm/nn/model_config.h"

namespace dh_vlm
{
namespace nn
{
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

struct WeightSpec
{
  std::string name;
  std::vector<int64_t> shape;
};

class Qwen2Model : public torch::nn::Module
{
public:
  // Weights are allocated (zero) in `storage` (matrices; norms and biases stay fp32).
  explicit Qwen2Model(const ModelConfig& config, torch::ScalarType storage = torch::kFloat32);

  // Reads the config (HF folder or our YAML naming `weights`), loads weights, prepares.
  static std::shared_ptr<Qwen2Model> fromPretrained(const std::string& path, const ComputeOptions& options);
  // The dtype a checkpoint (as fromPretrained's path) stores model.embed_tokens.weight in,
  // read from the safetensors header only; throws naming the file when it is missing.
  static torch::ScalarType checkpointDtype(const std::string& path);

  const ModelConfig& config() const
  {
    return config_;
  }
  // Every weight, once, with its expected shape (HF names; lm_head.weight only if untied).
  const std::vector<WeightSpec>& weightSpecs() const
  {
    return specs_;
  }
  // Loads a .safetensors file or HF folder (sharded or not). Missing, unexpected and
  // wrongly shaped tensors are errors naming the file, the tensor and both shapes. A tied
  // model accepts (and ignores) a stored lm_head.weight, as Hugging Face does.
  void loadWeights(const std::string& path);
  // Writes a Hugging Face Qwen2 folder: config.json + model.safetensors (sharded above
  // max_shard_bytes) in the storage dtype.
  void save(const std::string& folder, uint64_t max_shard_bytes = 4ull << 30) const;
  // Seeded N(0, std) weights generated directly in the storage dtype; norm weights 1 + N(0, norm_std).
  void initRandom(uint64_t seed, double std = 0.02, double norm_std = 0.0);
  // Converts matrix storage to options.storage and picks kernels per shape (timed); packs
  // the matrices where the packed-panel GEMM is fastest (their row-major form is then
  // released until a method that needs it by name unpacks it).
  void prepare(const ComputeOptions& options);
  std::string kernelReport() const
  {
    return kernel_report_;
  }
  // Highest many-row GEMM rate timed by prepare() (0 when not timed).
  double gemmPeakGflops() const
  {
    return gemm_peak_gflops_;
  }
  // Number of layer matrices held in packed form (0 .. 4 per layer).
  int64_t packedMatrices() const;
  torch::ScalarType storage() const
  {
    return storage_;
  }
  torch::ScalarType compute() const
  {
    return compute_;
  }

  // Token embeddings (fp32) of ids of any shape; ids outside the vocabulary are an error.
  torch::Tensor embed(const torch::Tensor& ids) const;
  KvCache newCache(int64_t batch = 1) const;

  // Batch-1 inference on segments; with a cache, attends to its entries and appends the
  // new tokens to it.
  ForwardOutput forward(const std::vector<Segment>& segments, KvCache* cache = nullptr,
                        const ForwardOptions& options = {});
  // Batched core: embeds [B, T, hidden] fp32, positions [B, T] int64, valid [B, T] bool
  // (undefined: all valid). Differentiable when grad mode is on (no cache then).
  ForwardOutput forwardEmbeddings(const torch::Tensor& embeds, const torch::Tensor& positions,
                                  const torch::Tensor& valid, KvCache* cache, const ForwardOptions& options);
  // Vocabulary projection of final-norm states [..., hidden] -> [..., vocab].
  torch::Tensor projectLogits(const torch::Tensor& hidden) const;

  // Parameter groups by regular expression on HF names (e.g. "model\\.layers\\.(0|1)\\..*",
  // ".*norm.*"): the matching weights, and freezing / unfreezing them. Returns the count.
  std::vector<std::pair<std::string, torch::Tensor>> namedWeights(const std::string& regex) const;
  int64_t setTrainable(const std::string& regex, bool trainable);
  std::vector<torch::Tensor> trainableParameters() const;

  // Longest pass that runs in one thread team (see ComputeOptions::team_forward).
  static constexpr int64_t kTeamRows = 32;
  // True where an inference pass of this batch and token count runs all layers in one
  // thread team: team forward on (ComputeOptions::team_forward), batch 1, 1..kTeamRows
  // tokens, every layer matrix packed.
  bool runsInTeam(int64_t batch, int64_t tokens) const;

private:
  struct Layer
  {
    torch::Tensor q_w, q_b, k_w, k_b, v_w, v_b, o_w, gate_w, up_w, down_w, in_norm, post_norm;
    KernelChoice q, k, v, o, gate, up, down;
    // Set by prepare(): q/k/v and gate/up stacked into one matrix each (the parameters
    // above become views into them), so that inference runs 4 GEMMs per layer, not 7.
    torch::Tensor qkv_w, qkv_b, gate_up_w;
    KernelChoice qkv, gate_up;
    // Set by prepare() where the packed-panel GEMM won: the stacks in packed form, with the
    // row-major parameters released (unpackWeights() restores them).
    PackedMatrix qkv_p, o_p, gate_up_p, down_p;
  };
  torch::Tensor declare(const std::string& name, std::vector<int64_t> shape, torch::ScalarType type);
  // Restores row-major weights from packed panels (exact) where prepare() packed them; every
  // method that reads or writes the weights by name calls it first, so packing stays an
  // inference detail. Inference afterwards uses the row-major kernels until prepare().
  void unpackWeights() const;
  // The decoder layers for batch 1 in one OpenMP team, in place on x [1, T, hidden] fp32
  // (contiguous): the same arithmetic as the op-by-op loop, with the K/V of the new tokens
  // written to the cache (reserved) or, without a cache, to a scratch buffer.
  void layersInTeam(torch::Tensor& x, const torch::Tensor& allowed, const torch::Tensor& cos, const torch::Tensor& sin,
                    KvCache* cache, const std::vector<int64_t>& taps, std::map<int64_t, torch::Tensor>& tap_out) const;

  ModelConfig config_;
  torch::ScalarType storage_;
  torch::ScalarType compute_ = torch::kFloat32;
  std::vector<WeightSpec> specs_;
  std::map<std::string, torch::Tensor> weights_;  // HF name -> parameter
  std::map<std::string, std::shared_ptr<torch::nn::Module>> modules_;
  torch::Tensor embed_w_, norm_w_, lm_head_w_;
  KernelChoice lm_head_;
  mutable std::vector<Layer> layers_;  // mutable: unpackWeights() from const accessors
  mutable bool packed_ = false;
  bool team_forward_ = true;
  std::string kernel_report_;
  double gemm_peak_gflops_ = 0.0;
};

// Mean next-token cross-entropy of logits [B, T, V] against targets [B, T]; positions with
// valid == false (undefined: all valid) are left out.
torch::Tensor causalLmLoss(const torch::Tensor& logits, const torch::Tensor& targets, const torch::Tensor& valid);

}  // namespace nn
}  // namespace dh_vlm
