// Inference on a Qwen2 decoder, split as llama2.c and gemma.cpp do:
//   Qwen2Weights (qwen2_weights.h): what is loaded, saved and trained;
//   Qwen2Plan (here): built once from weights, then immutable: q/k/v and gate/up stacked,
//     matrices packed for the panel GEMM, the kernel chosen per matrix, the one-team flag;
//   RunState (here): what one caller's passes change: the KV cache and the preallocated
//     activations of the one-team forward.
// One plan serves any number of threads at once, each with its own RunState (two nodelets in
// one manager share a process and a model). Layout and threading: docs/architecture.md.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/few_row_kernels.h"
#include "dh_vlm/nn/int8_kernels.h"
#include "dh_vlm/nn/kv_cache.h"
#include "dh_vlm/nn/linear.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/qwen2_weights.h"

namespace dh_vlm
{
namespace nn
{
class KernelSelector;
class PanelSchedule;

// Longest inference pass whose attention runs the fused row kernels (attentionFused); longer
// prompts use the batched products of groupedAttention (docs/benchmarks.md).
constexpr int64_t kFusedAttentionMaxRows = 160;
// TeamForward::Auto runs the one-team forward where one layer's packed matrices hold at most
// this many bytes (0.5B: 30 MB in bf16 panels; 7B: 466 MB).
constexpr int64_t kTeamMaxLayerBytes = int64_t{32} << 20;

// Activations of the one-team forward, grown on first use and reused afterwards, so that a
// decode step or a second pass allocates nothing for them.
struct TeamScratch
{
  std::vector<float> normed;                   // per thread: rows x stride of the q/k/v and gate/up inputs
  std::vector<float> attn_in;                  // rows x stride of the o projection input
  std::vector<float> act_in;                   // rows x stride of the down projection input
  std::vector<float> qkv;                      // rows x (nh + 2 nkv) d
  std::vector<float> act;                      // rows x intermediate
  std::vector<float> row;                      // per thread: one normed row
  std::vector<float> att_out;                  // per thread: the attention rows of one K/V group
  std::vector<const float*> q_rows;            // per thread: query rows of one K/V group
  std::vector<const bool*> visible;            // per thread: their mask rows
  std::vector<float*> out_rows;                // per thread: their output rows
  std::vector<float*> k, v;                    // per layer: the cache's K/V storage
  std::vector<int64_t> kv_strides;             // per layer: K head, K row, V head, V row (floats)
  std::vector<float*> tap;                     // per layer: tap output or null
  std::unique_ptr<PanelSchedule[]> schedules;  // one per GEMM of a pass
  int64_t schedule_count = 0;
  TeamScratch();
  ~TeamScratch();
  TeamScratch(TeamScratch&&) noexcept;
  TeamScratch& operator=(TeamScratch&&) noexcept;
};

// One caller's state across passes: the KV cache (the ego's first pass, reused by the second)
// and scratch. Not shared between threads; make one per thread with Qwen2Plan::newState().
struct RunState
{
  KvCache cache;
  TeamScratch team;
  // Forget the cached tokens (keeps the storage).
  void reset()
  {
    cache.truncate(0);
  }
};

class Qwen2Plan
{
public:
  // Builds the plan: matrices converted to options.storage (int8: quantized per row, the
  // token embedding / vocabulary head included, int8_kernels.h), q/k/v and gate/up stacked,
  // kernels chosen (kernel_selection.h), packed where chosen. `weights` is taken by value:
  // std::move it in when it is not needed afterwards, and each row-major matrix is released
  // as soon as its packed form exists (peak memory one matrix above the weights); a caller
  // that keeps its Qwen2Weights keeps their memory as well. Nothing in the weights changes.
  Qwen2Plan(Qwen2Weights weights, const ComputeOptions& options);
  // Reads a checkpoint (as Qwen2Weights::fromPretrained) and builds its plan.
  static std::shared_ptr<const Qwen2Plan> fromPretrained(const std::string& path, const ComputeOptions& options);

  const ModelConfig& config() const
  {
    return config_;
  }
  torch::ScalarType storage() const
  {
    return storage_;
  }
  torch::ScalarType compute() const
  {
    return compute_;
  }
  // The kernel per matrix shape, one line each.
  const std::string& kernelReport() const
  {
    return kernel_report_;
  }
  // Fastest many-row GEMM rate timed with ComputeOptions::tune (0 otherwise).
  double gemmPeakGflops() const
  {
    return gemm_peak_gflops_;
  }
  // Number of layer matrices held in packed form (0 .. 4 per layer).
  int64_t packedMatrices() const;
  // True where a pass of this batch and token count runs all layers in one thread team:
  // team forward on, batch 1, 1..kFewRows tokens, every layer matrix packed.
  bool runsInTeam(int64_t batch, int64_t tokens) const;

  RunState newState(int64_t batch = 1) const;
  // Token embeddings (fp32) of ids of any shape; ids outside the vocabulary are an error.
  torch::Tensor embed(const torch::Tensor& ids) const;

  // Batch-1 pass over segments, attending to state.cache and appending the new tokens to it
  // (a fresh or reset() state: a pass from position 0).
  ForwardOutput forward(const std::vector<Segment>& segments, RunState& state,
                        const ForwardOptions& options = {}) const;
  // The same on a fresh state (no cache kept).
  ForwardOutput forward(const std::vector<Segment>& segments, const ForwardOptions& options = {}) const;
  // Batched core: embeds [B, T, hidden] fp32, positions [B, T] int64, valid [B, T] bool
  // (undefined: all valid); state made for batch B.
  ForwardOutput forwardEmbeddings(const torch::Tensor& embeds, const torch::Tensor& positions,
                                  const torch::Tensor& valid, RunState& state, const ForwardOptions& options) const;
  // Vocabulary projection of final-norm states [..., hidden] -> [..., vocab].
  torch::Tensor projectLogits(const torch::Tensor& hidden) const;

private:
  struct Layer
  {
    torch::Tensor in_norm, post_norm;  // [h] fp32, contiguous
    torch::Tensor qkv_b;               // [(nh + 2 nkv) d] fp32
    // Row-major stacks (undefined where packed): [(nh + 2 nkv) d, h], [h, nh d],
    // [2 inter, h] (gate rows, then up rows), [h, inter].
    torch::Tensor qkv_w, o_w, gate_up_w, down_w;
    KernelChoice qkv, o, gate_up, down;
    PackedMatrix qkv_p, o_p, gate_up_p, down_p;  // defined where packed
    Int8Matrix qkv_q, o_q, gate_up_q, down_q;    // int8 storage: these instead of the row-major stacks
  };
  void buildLayer(LayerWeights w, int64_t li, KernelSelector& selector, Layer& out) const;
  // One layer op by op (any batch and length) on x [B, T, h], in place.
  void layerOpByOp(const Layer& l, int64_t li, torch::Tensor& x, const torch::Tensor& allowed, const torch::Tensor& cos,
                   const torch::Tensor& sin, KvCache& cache) const;
  // Every layer for batch 1 in one OpenMP team, in place on x [1, T, h] fp32 (contiguous):
  // the same arithmetic as the op-by-op loop, K/V of the new tokens written to the cache.
  void layersInTeam(torch::Tensor& x, const torch::Tensor& allowed, const torch::Tensor& cos, const torch::Tensor& sin,
                    RunState& state, const std::vector<int64_t>& taps, std::map<int64_t, torch::Tensor>& tap_out) const;

  ModelConfig config_;
  torch::ScalarType storage_ = torch::kFloat32;
  torch::ScalarType compute_ = torch::kFloat32;
  std::vector<Layer> layers_;
  torch::Tensor embed_w_, norm_w_, lm_head_w_;
  Int8Matrix embed_q_, lm_head_q_;  // int8 storage: these instead of embed_w_ and lm_head_w_
  KernelChoice lm_head_;
  bool team_forward_ = false;
  std::string kernel_report_;
  double gemm_peak_gflops_ = 0.0;
};

}  // namespace nn
}  // namespace dh_vlm
