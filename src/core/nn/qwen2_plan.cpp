// Qwen2 inference plan: construction from weights (stacking, kernel choice, packing) and the
// op-by-op forward; the one-team forward is in qwen2_team_forward.cpp.
#include "dh_vlm/nn/qwen2_plan.h"

#include <algorithm>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/kernel_selection.h"
#include "dh_vlm/nn/ops.h"
#include "dh_vlm/nn/panel_schedule.h"

namespace dh_vlm
{
namespace nn
{
TeamScratch::TeamScratch() = default;
TeamScratch::~TeamScratch() = default;
TeamScratch::TeamScratch(TeamScratch&&) noexcept = default;
TeamScratch& TeamScratch::operator=(TeamScratch&&) noexcept = default;

namespace
{
torch::Tensor asStorage(const torch::Tensor& t, torch::ScalarType storage)
{
  return t.scalar_type() == storage ? t.detach() : t.detach().to(storage);
}

// Row-wise int8 matrices stacked along their rows (each quantized under its own name, so that
// a bad weight is reported by its tensor).
Int8Matrix quantizeStack(const std::vector<std::pair<torch::Tensor, std::string>>& parts)
{
  std::vector<torch::Tensor> q, scale;
  for (const auto& [w, name] : parts)
  {
    Int8Matrix m = quantizeRows(w, name);
    q.push_back(m.q);
    scale.push_back(m.scale);
  }
  return {torch::cat(q).contiguous(), torch::cat(scale).contiguous()};
}

// y = x W^T (+ b) on the form a matrix is held in: int8, packed or row-major.
torch::Tensor project(const torch::Tensor& x, const torch::Tensor& w, const Int8Matrix& q, const torch::Tensor& b,
                      const KernelChoice& c, const PackedMatrix* packed)
{
  return q.defined() ? int8Linear(x, q, b, c) : applyLinear(x, w, b, c, packed);
}
}  // namespace

Qwen2Plan::Qwen2Plan(Qwen2Weights weights, const ComputeOptions& options)
    : config_(weights.config()), storage_(options.storage)
{
  torch::NoGradGuard no_grad;
  KernelSelector selector(options);
  compute_ = selector.compute();
  norm_w_ = weights.finalNorm().detach().to(torch::kFloat32).contiguous();
  if (storage_ == torch::kInt8)
  {
    // The tied embedding / vocabulary head is quantized too: one int8 table serves the
    // lookups (rows dequantized) and the head (docs/model.md).
    embed_q_ = quantizeRows(weights.embedding(), "model.embed_tokens.weight");
    lm_head_q_ = config_.tie_word_embeddings ? embed_q_ : quantizeRows(weights.lmHead(), "lm_head.weight");
    lm_head_ = selector.choose(lm_head_q_.q, torch::Tensor(), /*vocabulary_head=*/true);
  }
  else
  {
    embed_w_ = asStorage(weights.embedding(), storage_);
    lm_head_w_ = config_.tie_word_embeddings ? embed_w_ : asStorage(weights.lmHead(), storage_);
    lm_head_ = selector.choose(lm_head_w_, torch::Tensor(), /*vocabulary_head=*/true);
  }
  layers_.resize(static_cast<size_t>(config_.num_hidden_layers));
  // Layer by layer, taking each out of `weights` first: a moved-in model then frees its
  // row-major matrices as their packed forms appear.
  for (int64_t li = 0; li < config_.num_hidden_layers; ++li)
    buildLayer(weights.takeLayer(li), li, selector, layers_[static_cast<size_t>(li)]);
  int64_t layer_bytes = 0;
  if (!layers_.empty())
    for (const PackedMatrix* p : {&layers_[0].qkv_p, &layers_[0].o_p, &layers_[0].gate_up_p, &layers_[0].down_p})
      layer_bytes += p->defined() ? p->data.numel() * p->data.element_size() : 0;
  team_forward_ = options.team_forward == TeamForward::Always ||
                  (options.team_forward == TeamForward::Auto && layer_bytes <= kTeamMaxLayerBytes);
  for (const Layer& l : layers_)
    for (const KernelChoice* c : {&l.qkv, &l.o, &l.gate_up, &l.down})
      gemm_peak_gflops_ = std::max({gemm_peak_gflops_, c->gflops[2], c->packed_gflops[2]});
  kernel_report_ = selector.report();
}

void Qwen2Plan::buildLayer(LayerWeights w, int64_t li, KernelSelector& selector, Layer& l) const
{
  l.in_norm = w.in_norm.detach().to(torch::kFloat32).contiguous();
  l.post_norm = w.post_norm.detach().to(torch::kFloat32).contiguous();
  l.qkv_b = torch::cat({w.q_b.detach(), w.k_b.detach(), w.v_b.detach()}, 0).to(torch::kFloat32).contiguous();
  if (storage_ == torch::kInt8)
  {
    const std::string p = "model.layers." + std::to_string(li) + ".";
    l.qkv_q = quantizeStack({{w.q_w, p + "self_attn.q_proj.weight"},
                             {w.k_w, p + "self_attn.k_proj.weight"},
                             {w.v_w, p + "self_attn.v_proj.weight"}});
    l.o_q = quantizeStack({{w.o_w, p + "self_attn.o_proj.weight"}});
    l.gate_up_q = quantizeStack({{w.gate_w, p + "mlp.gate_proj.weight"}, {w.up_w, p + "mlp.up_proj.weight"}});
    l.down_q = quantizeStack({{w.down_w, p + "mlp.down_proj.weight"}});
    l.qkv = selector.choose(l.qkv_q.q, l.qkv_b);
    l.o = selector.choose(l.o_q.q, torch::Tensor());
    l.gate_up = selector.choose(l.gate_up_q.q, torch::Tensor());
    l.down = selector.choose(l.down_q.q, torch::Tensor());
    return;
  }
  // q/k/v and gate/up stacked: 4 GEMMs per layer instead of 7.
  torch::Tensor qkv = torch::cat({asStorage(w.q_w, storage_), asStorage(w.k_w, storage_), asStorage(w.v_w, storage_)});
  w.q_w = w.k_w = w.v_w = torch::Tensor();
  torch::Tensor gate_up = torch::cat({asStorage(w.gate_w, storage_), asStorage(w.up_w, storage_)});
  w.gate_w = w.up_w = torch::Tensor();
  torch::Tensor o = asStorage(w.o_w, storage_).contiguous(), down = asStorage(w.down_w, storage_).contiguous();
  w = LayerWeights();
  l.qkv = selector.choose(qkv, l.qkv_b);
  l.o = selector.choose(o, torch::Tensor());
  l.gate_up = selector.choose(gate_up, torch::Tensor());
  l.down = selector.choose(down, torch::Tensor());
  // A packed matrix keeps only its panels (the gate/up stack as panel pairs, so that SwiGLU
  // runs in the GEMM's epilogue).
  auto place = [&](const KernelChoice& c, torch::Tensor& matrix, PackedMatrix& packed, bool gated)
  {
    if (!c.packed)
      return;
    packed = gated ? packGated(matrix, c.compute) : packWeight(matrix, c.compute);
    matrix = torch::Tensor();
  };
  place(l.qkv, qkv, l.qkv_p, false);
  place(l.o, o, l.o_p, false);
  place(l.gate_up, gate_up, l.gate_up_p, true);
  place(l.down, down, l.down_p, false);
  l.qkv_w = qkv;
  l.o_w = o;
  l.gate_up_w = gate_up;
  l.down_w = down;
}

std::shared_ptr<const Qwen2Plan> Qwen2Plan::fromPretrained(const std::string& path, const ComputeOptions& options)
{
  return std::make_shared<const Qwen2Plan>(Qwen2Weights::fromPretrained(path, options.storage), options);
}

int64_t Qwen2Plan::packedMatrices() const
{
  int64_t n = 0;
  for (const auto& l : layers_)
    for (const PackedMatrix* p : {&l.qkv_p, &l.o_p, &l.gate_up_p, &l.down_p})
      n += p->defined() ? 1 : 0;
  return n;
}

bool Qwen2Plan::runsInTeam(int64_t batch, int64_t tokens) const
{
  if (!team_forward_ || batch != 1 || tokens < 1 || tokens > kFewRows || layers_.empty())
    return false;
  for (const Layer& l : layers_)
    if (!l.qkv_p.defined() || !l.o_p.defined() || !l.gate_up_p.defined() || !l.down_p.defined())
      return false;
  return true;
}

RunState Qwen2Plan::newState(int64_t batch) const
{
  RunState s;
  s.cache = KvCache(config_.num_hidden_layers, batch, config_.num_key_value_heads, config_.headDim());
  return s;
}

torch::Tensor Qwen2Plan::embed(const torch::Tensor& ids) const
{
  if (!embed_q_.defined())
    return embedTokens(embed_w_, ids, config_.vocab_size);
  // The int8 rows times their scales (the second lookup takes the scales as a [vocab, 1] table).
  return embedTokens(embed_q_.q, ids, config_.vocab_size) *
         embedTokens(embed_q_.scale.unsqueeze(1), ids, config_.vocab_size);
}

ForwardOutput Qwen2Plan::forward(const std::vector<Segment>& segments, RunState& state,
                                 const ForwardOptions& options) const
{
  if (embed_q_.defined())
  {
    // No fp32 table to look token ids up in: token segments become their dequantized rows.
    std::vector<Segment> looked_up = segments;
    for (Segment& s : looked_up)
      if (!s.embeddings.defined())
      {
        s.embeddings = embed(torch::tensor(s.tokens, torch::kInt64));
        s.tokens.clear();
      }
    const auto [embeds, positions] = assembleSegments(looked_up, embed_w_, config_, state.cache.nextPosition());
    return forwardEmbeddings(embeds, positions, torch::Tensor(), state, options);
  }
  const auto [embeds, positions] = assembleSegments(segments, embed_w_, config_, state.cache.nextPosition());
  return forwardEmbeddings(embeds, positions, torch::Tensor(), state, options);
}

ForwardOutput Qwen2Plan::forward(const std::vector<Segment>& segments, const ForwardOptions& options) const
{
  RunState state = newState();
  return forward(segments, state, options);
}

void Qwen2Plan::layerOpByOp(const Layer& l, int64_t li, torch::Tensor& x, const torch::Tensor& allowed,
                            const torch::Tensor& cos, const torch::Tensor& sin, KvCache& cache) const
{
  const int64_t b = x.size(0), t = x.size(1);
  const int64_t nh = config_.num_attention_heads, nkv = config_.num_key_value_heads, d = config_.headDim();
  const int64_t inter = config_.intermediate_size;
  const double eps = config_.rms_norm_eps;
  const torch::Tensor hn = rmsNormFused(x, l.in_norm, eps);
  const torch::Tensor qkv = project(hn, l.qkv_w, l.qkv_q, l.qkv_b, l.qkv, &l.qkv_p);  // [b, t, (nh + 2 nkv) d]
  // RoPE in place on the fresh projection output, before the head transpose.
  torch::Tensor qv = qkv.narrow(2, 0, nh * d).view({b, t, nh, d});
  torch::Tensor kv = qkv.narrow(2, nh * d, nkv * d).view({b, t, nkv, d});
  ropeInPlace(qv, cos, sin);
  ropeInPlace(kv, cos, sin);
  cache.write(li, kv.transpose(1, 2), qkv.narrow(2, (nh + nkv) * d, nkv * d).view({b, t, nkv, d}).transpose(1, 2));
  const torch::Tensor k = cache.keys(li, t), v = cache.values(li, t);  // [b, nkv, past + t, d]
  const torch::Tensor attn =
      t <= kFusedAttentionMaxRows
          ? attentionFused(qv, k, v, allowed)
          : groupedAttention(qv.transpose(1, 2), k, v, allowed).transpose(1, 2).reshape({b, t, nh * d});
  x.add_(project(attn, l.o_w, l.o_q, torch::Tensor(), l.o, &l.o_p));
  const torch::Tensor hp = rmsNormFused(x, l.post_norm, eps);
  torch::Tensor act;  // [b, t, inter]
  if (l.gate_up_p.defined())
  {
    act = packedGatedLinear(hp.reshape({-1, hp.size(-1)}), l.gate_up_p).view({b, t, inter});
  }
  else
  {
    const torch::Tensor gu = project(hp, l.gate_up_w, l.gate_up_q, torch::Tensor(), l.gate_up, nullptr);
    act = swigluFused(gu.narrow(2, 0, inter), gu.narrow(2, inter, inter));
  }
  x.add_(project(act, l.down_w, l.down_q, torch::Tensor(), l.down, &l.down_p));
}

ForwardOutput Qwen2Plan::forwardEmbeddings(const torch::Tensor& embeds, const torch::Tensor& positions,
                                           const torch::Tensor& valid_in, RunState& state,
                                           const ForwardOptions& options) const
{
  torch::NoGradGuard no_grad;  // inference only: the plan's tensors are not the trained leaves
  const int64_t b = embeds.size(0), t = embeds.size(1);
  const int64_t nl = config_.num_hidden_layers;
  checkForwardOptions(options, nl);
  if (embeds.dim() != 3 || embeds.size(2) != config_.hidden_size)
    throw Error("", "embeds", "must be [B, T, " + std::to_string(config_.hidden_size) + "]");
  if (positions.dim() != 2 || positions.size(0) != b || positions.size(1) != t)
    throw Error("", "positions", "shape must match the embeddings' [B, T]");
  KvCache& cache = state.cache;
  if (cache.layers() != nl)
    throw Error("", "run_state",
                "cache has " + std::to_string(cache.layers()) + " layers, model " + std::to_string(nl) +
                    " (make states with Qwen2Plan::newState)");
  if (cache.batch() != b)
    throw Error("", "run_state",
                "state made for batch " + std::to_string(cache.batch()) + ", input has " + std::to_string(b));
  const torch::Tensor valid = valid_in.defined() ? valid_in.to(torch::kBool) : torch::ones({b, t}, torch::kBool);
  cache.reserve(t);
  cache.writePositions(positions, valid);
  const torch::Tensor allowed = attentionMask(positions, cache.positions(t), cache.valid(t));
  const auto [cos, sin] = ropeTables(positions, config_.headDim(), config_.rope_theta);

  ForwardOutput out;
  torch::Tensor x = embeds.to(torch::kFloat32).clone().contiguous();  // the caller's embeds stay
  if (runsInTeam(b, t))
  {
    layersInTeam(x, allowed, cos, sin, state, options.taps, out.taps);
  }
  else
  {
    for (int64_t li = 0; li < nl; ++li)
    {
      layerOpByOp(layers_[static_cast<size_t>(li)], li, x, allowed, cos, sin, cache);
      if (std::find(options.taps.begin(), options.taps.end(), li) != options.taps.end())
        out.taps[li] = x.clone();  // x is updated in place afterwards
    }
  }
  cache.commit(t);
  out.hidden = rmsNormFused(x, norm_w_, config_.rms_norm_eps);
  if (options.logits == LogitsMode::All)
    out.logits = projectLogits(out.hidden);
  else if (options.logits == LogitsMode::Last)
    out.logits = projectLogits(out.hidden.narrow(1, t - 1, 1));
  return out;
}

torch::Tensor Qwen2Plan::projectLogits(const torch::Tensor& hidden) const
{
  torch::NoGradGuard no_grad;
  if (lm_head_q_.defined())
    return int8Linear(hidden, lm_head_q_, torch::Tensor(), lm_head_);
  return applyLinear(hidden, lm_head_w_, torch::Tensor(), lm_head_);
}

}  // namespace nn
}  // namespace dh_vlm
