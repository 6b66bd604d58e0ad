// Qwen2 decoder: weight declaration and loading, forward pass with cache and taps, training helpers.
#include "dh_vlm/nn/qwen2_model.h"

#include <malloc.h>

#include <filesystem>
#include <regex>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/ops.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/safetensors.h"

namespace dh_vlm
{
namespace nn
{
namespace fs = std::filesystem;

namespace
{
std::string shapeString(const std::vector<int64_t>& s)
{
  std::ostringstream os;
  os << "[";
  for (size_t i = 0; i < s.size(); ++i)
    os << (i ? ", " : "") << s[i];
  os << "]";
  return os.str();
}
}  // namespace

Segment Segment::fromTokens(std::vector<int64_t> ids, std::vector<int64_t> positions)
{
  Segment s;
  s.tokens = std::move(ids);
  s.positions = std::move(positions);
  return s;
}

Segment Segment::fromEmbeddings(torch::Tensor embeddings, std::vector<int64_t> positions)
{
  Segment s;
  s.embeddings = std::move(embeddings);
  s.positions = std::move(positions);
  return s;
}

int64_t Segment::size() const
{
  return embeddings.defined() ? embeddings.size(0) : static_cast<int64_t>(tokens.size());
}

torch::Tensor Qwen2Model::declare(const std::string& name, std::vector<int64_t> shape, torch::ScalarType type)
{
  // Walk/create the module chain so that named_parameters() yields the HF dotted name.
  std::vector<std::string> parts;
  std::stringstream ss(name);
  for (std::string p; std::getline(ss, p, '.');)
    parts.push_back(p);
  torch::nn::Module* parent = this;
  std::string prefix;
  for (size_t i = 0; i + 1 < parts.size(); ++i)
  {
    prefix += (i ? "." : "") + parts[i];
    auto it = modules_.find(prefix);
    if (it == modules_.end())
    {
      auto m = std::make_shared<torch::nn::Module>();
      parent->register_module(parts[i], m);
      it = modules_.emplace(prefix, m).first;
    }
    parent = it->second.get();
  }
  torch::Tensor t = parent->register_parameter(parts.back(), torch::zeros(shape, torch::TensorOptions().dtype(type)),
                                               /*requires_grad=*/type == torch::kFloat32);
  specs_.push_back({name, shape});
  weights_[name] = t;
  return t;
}

Qwen2Model::Qwen2Model(const ModelConfig& config, torch::ScalarType storage) : config_(config), storage_(storage)
{
  config_.validate("model config");
  const int64_t h = config_.hidden_size, d = config_.headDim();
  const int64_t qd = config_.num_attention_heads * d, kvd = config_.num_key_value_heads * d;
  const int64_t inter = config_.intermediate_size;
  const auto f32 = torch::kFloat32;
  embed_w_ = declare("model.embed_tokens.weight", {config_.vocab_size, h}, storage);
  for (int64_t i = 0; i < config_.num_hidden_layers; ++i)
  {
    const std::string p = "model.layers." + std::to_string(i) + ".";
    Layer l;
    l.q_w = declare(p + "self_attn.q_proj.weight", {qd, h}, storage);
    l.q_b = declare(p + "self_attn.q_proj.bias", {qd}, f32);
    l.k_w = declare(p + "self_attn.k_proj.weight", {kvd, h}, storage);
    l.k_b = declare(p + "self_attn.k_proj.bias", {kvd}, f32);
    l.v_w = declare(p + "self_attn.v_proj.weight", {kvd, h}, storage);
    l.v_b = declare(p + "self_attn.v_proj.bias", {kvd}, f32);
    l.o_w = declare(p + "self_attn.o_proj.weight", {h, qd}, storage);
    l.gate_w = declare(p + "mlp.gate_proj.weight", {inter, h}, storage);
    l.up_w = declare(p + "mlp.up_proj.weight", {inter, h}, storage);
    l.down_w = declare(p + "mlp.down_proj.weight", {h, inter}, storage);
    l.in_norm = declare(p + "input_layernorm.weight", {h}, f32);
    l.post_norm = declare(p + "post_attention_layernorm.weight", {h}, f32);
    layers_.push_back(l);
  }
  norm_w_ = declare("model.norm.weight", {h}, f32);
  lm_head_w_ = config_.tie_word_embeddings ? embed_w_ : declare("lm_head.weight", {config_.vocab_size, h}, storage);
  {
    torch::NoGradGuard no_grad;
    for (auto& l : layers_)
    {
      l.in_norm.fill_(1.0);
      l.post_norm.fill_(1.0);
    }
    norm_w_.fill_(1.0);
  }
}

namespace
{
// The weights folder of a checkpoint path: the one its YAML names, or the HF folder itself.
std::string weightsFolder(const std::string& path, const ModelConfig& config)
{
  if (!config.weights.empty())
    return config.weights;
  return fs::is_directory(path) ? path : fs::path(path).parent_path().string();
}
}  // namespace

std::shared_ptr<Qwen2Model> Qwen2Model::fromPretrained(const std::string& path, const ComputeOptions& options)
{
  const ModelConfig config = loadModelConfig(path);
  const std::string weights = weightsFolder(path, config);
  auto model = std::make_shared<Qwen2Model>(config, options.storage);
  model->loadWeights(weights);
  model->prepare(options);
  return model;
}

torch::ScalarType Qwen2Model::checkpointDtype(const std::string& path)
{
  const std::string weights = weightsFolder(path, loadModelConfig(path));
  const SafetensorsReader reader(weights);
  const std::string name = "model.embed_tokens.weight";
  if (!reader.contains(name))
    throw Error(weights, name, "missing tensor");
  return safetensorsDtype(reader.entry(name).dtype, reader.file(name), name);
}

void Qwen2Model::loadWeights(const std::string& path)
{
  unpackWeights();
  const SafetensorsReader reader(path);
  for (const std::string& name : reader.names())
  {
    if (weights_.count(name))
      continue;
    if (name == "lm_head.weight" && config_.tie_word_embeddings)
      continue;
    throw Error(
        reader.file(name), name,
        "unexpected tensor of shape " + shapeString(reader.entry(name).shape) + " (not a Qwen2 weight of this config)");
  }
  for (const WeightSpec& spec : specs_)
  {
    if (!reader.contains(spec.name))
      throw Error(fs::is_directory(path) ? path : reader.file(spec.name), spec.name,
                  "missing tensor (expected shape " + shapeString(spec.shape) + ")");
    const auto& e = reader.entry(spec.name);
    if (e.shape != spec.shape)
      throw Error(reader.file(spec.name), spec.name,
                  "shape " + shapeString(e.shape) + " in file, expected " + shapeString(spec.shape));
  }
  torch::NoGradGuard no_grad;
  for (const WeightSpec& spec : specs_)
    weights_.at(spec.name).copy_(reader.tensor(spec.name));
}

void Qwen2Model::save(const std::string& folder, uint64_t max_shard_bytes) const
{
  unpackWeights();
  fs::create_directories(folder);
  saveHfConfig(config_, (fs::path(folder) / "config.json").string());
  std::map<std::string, torch::Tensor> tensors;
  for (const auto& [name, t] : weights_)
    tensors[name] = t.detach();
  saveSafetensorsFolder(folder, tensors, max_shard_bytes);
}

void Qwen2Model::initRandom(uint64_t seed, double std, double norm_std)
{
  unpackWeights();
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  for (const WeightSpec& spec : specs_)
  {
    torch::Tensor t = weights_.at(spec.name);
    const bool is_norm = spec.name.find("norm") != std::string::npos;
    if (is_norm)
    {
      if (norm_std > 0)
        t.normal_(1.0, norm_std, gen);
      else
        t.fill_(1.0);
    }
    else
    {
      t.normal_(0.0, std, gen);
    }
  }
}

void Qwen2Model::unpackWeights() const
{
  if (!packed_)
    return;
  torch::NoGradGuard no_grad;
  // Views of the restored stack become the per-name parameters again, as after stacking.
  auto restore =
      [](PackedMatrix& p, torch::Tensor& stack, std::initializer_list<std::pair<torch::Tensor*, int64_t>> parts)
  {
    if (!p.defined())
      return;
    stack = unpackWeight(p);
    int64_t offset = 0;
    for (const auto& [part, rows] : parts)
    {
      part->set_data(stack.narrow(0, offset, rows));
      offset += rows;
    }
    p = PackedMatrix();
  };
  const int64_t q = config_.num_attention_heads * config_.headDim(),
                kv = config_.num_key_value_heads * config_.headDim();
  const int64_t h = config_.hidden_size, inter = config_.intermediate_size;
  for (auto& l : layers_)
  {
    restore(l.qkv_p, l.qkv_w, {{&l.q_w, q}, {&l.k_w, kv}, {&l.v_w, kv}});
    torch::Tensor o, down;  // single matrices: the parameter is the whole restored tensor
    restore(l.o_p, o, {{&l.o_w, h}});
    restore(l.gate_up_p, l.gate_up_w, {{&l.gate_w, inter}, {&l.up_w, inter}});
    restore(l.down_p, down, {{&l.down_w, h}});
  }
  packed_ = false;
}

int64_t Qwen2Model::packedMatrices() const
{
  int64_t n = 0;
  for (const auto& l : layers_)
    for (const PackedMatrix* p : {&l.qkv_p, &l.o_p, &l.gate_up_p, &l.down_p})
      n += p->defined() ? 1 : 0;
  return n;
}

void Qwen2Model::prepare(const ComputeOptions& options)
{
  unpackWeights();
  torch::set_num_threads(options.threads);
  // While weights are restacked and packed, each matrix-sized block comes from its own
  // mmap and goes back to the system when freed: on the heap, the freed row-major copies
  // were not reused by the packed ones and the peak RSS grew by 1 GB (0.5B, f32).
  mallopt(M_MMAP_THRESHOLD, 1 << 20);
  {
    torch::NoGradGuard no_grad;
    if (options.storage != storage_)
    {
      for (const WeightSpec& spec : specs_)
      {
        torch::Tensor t = weights_.at(spec.name);
        if (t.dim() == 2)
          t.set_data(t.to(options.storage));
      }
      storage_ = options.storage;
    }
  }
  KernelSelector selector(options);
  {
    torch::NoGradGuard no_grad;
    // Stack q/k/v and gate/up; the separate parameters become views of the stacks, so
    // loading, saving and training still see one tensor per HF name, with no extra memory.
    auto stack = [](std::initializer_list<torch::Tensor*> parts)
    {
      std::vector<torch::Tensor> list;
      for (torch::Tensor* p : parts)
        list.push_back(p->detach());
      torch::Tensor fused = torch::cat(list, 0);
      int64_t offset = 0;
      for (torch::Tensor* p : parts)
      {
        const int64_t n = p->size(0);
        p->set_data(fused.narrow(0, offset, n));
        offset += n;
      }
      return fused;
    };
    for (auto& l : layers_)
    {
      l.qkv_w = stack({&l.q_w, &l.k_w, &l.v_w});
      l.qkv_b = stack({&l.q_b, &l.k_b, &l.v_b});
      l.gate_up_w = stack({&l.gate_w, &l.up_w});
    }
  }
  // Packing replaces the row-major matrix (released right after, so at most one extra
  // matrix exists at a time); the per-name parameters become empty until unpackWeights().
  auto pack =
      [&](const KernelChoice& c, torch::Tensor& stack, std::initializer_list<torch::Tensor*> parts, bool gated = false)
  {
    if (!c.packed)
      return PackedMatrix();
    // The gate/up stack as panel pairs: SwiGLU then runs in the GEMM's epilogue.
    PackedMatrix p = gated ? packGated(stack, c.compute) : packWeight(stack, c.compute);
    torch::NoGradGuard no_grad;
    for (torch::Tensor* part : parts)
      part->set_data(torch::empty({0}, stack.options()));
    stack = torch::Tensor();
    packed_ = true;
    return p;
  };
  // Kernels are timed with the heap settings of inference (a fresh mmap per activation
  // would add page faults to every timed call).
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  for (auto& l : layers_)
  {
    l.qkv = selector.choose(l.qkv_w, l.qkv_b);
    l.o = selector.choose(l.o_w, torch::Tensor());
    l.gate_up = selector.choose(l.gate_up_w, torch::Tensor());
    l.down = selector.choose(l.down_w, torch::Tensor());
  }
  lm_head_ = selector.choose(lm_head_w_, torch::Tensor(), /*vocabulary_head=*/true);
  mallopt(M_MMAP_THRESHOLD, 1 << 20);
  for (auto& l : layers_)
  {
    torch::Tensor o = l.o_w, down = l.down_w;
    l.qkv_p = pack(l.qkv, l.qkv_w, {&l.q_w, &l.k_w, &l.v_w});
    l.o_p = pack(l.o, o, {&l.o_w});
    l.gate_up_p = pack(l.gate_up, l.gate_up_w, {&l.gate_w, &l.up_w}, /*gated=*/true);
    l.down_p = pack(l.down, down, {&l.down_w});
  }
  compute_ = lm_head_.compute;
  // See ComputeOptions::team_forward for the size rule.
  int64_t layer_bytes = 0;
  if (!layers_.empty())
    for (const PackedMatrix* p : {&layers_[0].qkv_p, &layers_[0].o_p, &layers_[0].gate_up_p, &layers_[0].down_p})
      layer_bytes += p->defined() ? p->data.numel() * p->data.element_size() : 0;
  team_forward_ = options.team_forward == TeamForward::Always ||
                  (options.team_forward == TeamForward::Auto && layer_bytes <= (int64_t{32} << 20));
  gemm_peak_gflops_ = 0.0;
  for (const auto& l : layers_)
    for (const KernelChoice* c : {&l.qkv, &l.o, &l.gate_up, &l.down})
      gemm_peak_gflops_ = std::max({gemm_peak_gflops_, c->prefill_gflops, c->packed_gflops[2]});
  kernel_report_ = selector.report();
  // Activations of a forward pass are MB-sized: by default glibc serves each from a fresh
  // mmap and unmaps it on free, so every pass paid page faults (~8 % of a profile). From
  // here on, keep blocks below 256 MB on the heap and do not trim it back eagerly.
  malloc_trim(0);
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
}

torch::Tensor Qwen2Model::embed(const torch::Tensor& ids) const
{
  if (ids.numel() > 0)
  {
    const int64_t lo = ids.min().item<int64_t>(), hi = ids.max().item<int64_t>();
    if (lo < 0 || hi >= config_.vocab_size)
      throw Error("", "tokens",
                  "token id " + std::to_string(lo < 0 ? lo : hi) + " outside the vocabulary [0, " +
                      std::to_string(config_.vocab_size) + ")");
  }
  auto shape = ids.sizes().vec();
  shape.push_back(config_.hidden_size);
  return embed_w_.index_select(0, ids.reshape({-1}).to(torch::kInt64)).to(torch::kFloat32).view(shape);
}

KvCache Qwen2Model::newCache(int64_t batch) const
{
  return KvCache(config_.num_hidden_layers, batch, config_.num_key_value_heads, config_.headDim());
}

ForwardOutput Qwen2Model::forward(const std::vector<Segment>& segments, KvCache* cache, const ForwardOptions& options)
{
  std::vector<torch::Tensor> parts;
  std::vector<int64_t> positions;
  int64_t next = cache != nullptr ? cache->nextPosition() : 0;
  for (size_t si = 0; si < segments.size(); ++si)
  {
    const Segment& s = segments[si];
    const std::string field = "segments[" + std::to_string(si) + "]";
    if (s.embeddings.defined())
    {
      if (!s.tokens.empty())
        throw Error("", field, "holds both token ids and embeddings");
      if (s.embeddings.dim() != 2 || s.embeddings.size(1) != config_.hidden_size)
        throw Error("", field,
                    "embeddings must be [n, " + std::to_string(config_.hidden_size) + "], got " +
                        shapeString(s.embeddings.sizes().vec()));
      parts.push_back(s.embeddings.to(torch::kFloat32));
    }
    else
    {
      parts.push_back(embed(torch::tensor(s.tokens, torch::kInt64)));
    }
    const int64_t n = s.size();
    if (!s.positions.empty())
    {
      if (static_cast<int64_t>(s.positions.size()) != n)
        throw Error("", field + ".positions",
                    std::to_string(s.positions.size()) + " positions for " + std::to_string(n) + " tokens");
      positions.insert(positions.end(), s.positions.begin(), s.positions.end());
      if (n > 0)
        next = s.positions.back() + 1;
    }
    else
    {
      for (int64_t i = 0; i < n; ++i)
        positions.push_back(next++);
    }
  }
  if (positions.empty())
    throw Error("", "segments", "no input tokens");
  const torch::Tensor embeds = torch::cat(parts, 0).unsqueeze(0);
  const torch::Tensor pos = torch::tensor(positions, torch::kInt64).unsqueeze(0);
  return forwardEmbeddings(embeds, pos, torch::Tensor(), cache, options);
}

ForwardOutput Qwen2Model::forwardEmbeddings(const torch::Tensor& embeds, const torch::Tensor& positions,
                                            const torch::Tensor& valid_in, KvCache* cache,
                                            const ForwardOptions& options)
{
  const int64_t b = embeds.size(0), t = embeds.size(1);
  const int64_t nh = config_.num_attention_heads, nkv = config_.num_key_value_heads, d = config_.headDim();
  const int64_t nl = config_.num_hidden_layers;
  for (int64_t tap : options.taps)
    if (tap < 0 || tap >= nl)
      throw Error("", "taps", "layer " + std::to_string(tap) + " outside [0, " + std::to_string(nl) + ")");
  if (positions.size(0) != b || positions.size(1) != t)
    throw Error("", "positions", "shape must match the embeddings' [B, T]");
  if (torch::GradMode::is_enabled())
    unpackWeights();  // autograd needs the row-major parameters
  const torch::Tensor valid = valid_in.defined() ? valid_in.to(torch::kBool) : torch::ones({b, t}, torch::kBool);
  if (cache != nullptr)
  {
    if (torch::GradMode::is_enabled())
      throw Error("", "kv_cache", "the cache is for inference; disable grad mode (torch::NoGradGuard)");
    if (cache->layers() != nl)
      throw Error("", "kv_cache",
                  "cache has " + std::to_string(cache->layers()) + " layers, model " + std::to_string(nl));
    cache->reserve(t);
    cache->writePositions(positions, valid);
  }
  const torch::Tensor key_pos = cache != nullptr ? cache->positions(t) : positions;
  const torch::Tensor key_valid = cache != nullptr ? cache->valid(t) : valid;
  const torch::Tensor allowed = attentionMask(positions, key_pos, key_valid);
  const auto [cos, sin] = ropeTables(positions, d, config_.rope_theta);
  const double eps = config_.rms_norm_eps;

  ForwardOutput out;
  // Inference runs the fused norms and RoPE (fused_ops.h) and adds residuals in place; with
  // grad mode on, the differentiable ops of ops.h. Both give the same values (tested).
  const bool infer = !torch::GradMode::is_enabled();
  auto norm = [&](const torch::Tensor& v, const torch::Tensor& w)
  { return infer ? rmsNormFused(v, w, eps) : rmsNorm(v, w, eps); };
  torch::Tensor x = infer ? embeds.to(torch::kFloat32).clone() : embeds;  // clone: the caller's embeds stay
  const bool team = infer && runsInTeam(b, t);
  if (team)
  {
    x = x.contiguous();
    layersInTeam(x, allowed, cos, sin, cache, options.taps, out.taps);
  }
  for (int64_t li = 0; li < nl && !team; ++li)
  {
    const Layer& l = layers_[li];
    const torch::Tensor hn = norm(x, l.in_norm);
    // Stacked matrices when prepared and not training (the stacks are not the leaves
    // autograd tracks); the per-name parameters otherwise.
    const bool fused = (l.qkv_w.defined() || l.qkv_p.defined()) && infer;
    torch::Tensor q, k, v;
    if (fused)
    {
      const torch::Tensor qkv = applyLinear(hn, l.qkv_w, l.qkv_b, l.qkv, &l.qkv_p);  // [b, t, (nh + 2 nkv) d]
      // RoPE in place on the fresh projection output, before the head transpose.
      torch::Tensor qv = qkv.narrow(2, 0, nh * d).view({b, t, nh, d});
      torch::Tensor kv = qkv.narrow(2, nh * d, nkv * d).view({b, t, nkv, d});
      ropeInPlace(qv, cos, sin);
      ropeInPlace(kv, cos, sin);
      q = qv.transpose(1, 2);
      k = kv.transpose(1, 2);
      v = qkv.narrow(2, (nh + nkv) * d, nkv * d).view({b, t, nkv, d}).transpose(1, 2);
    }
    else
    {
      q = applyLinear(hn, l.q_w, l.q_b, l.q).view({b, t, nh, d}).transpose(1, 2);
      k = applyLinear(hn, l.k_w, l.k_b, l.k).view({b, t, nkv, d}).transpose(1, 2);
      v = applyLinear(hn, l.v_w, l.v_b, l.v).view({b, t, nkv, d}).transpose(1, 2);
      q = applyRope(q, cos, sin);
      k = applyRope(k, cos, sin);
    }
    if (cache != nullptr)
    {
      cache->write(li, k, v);
      k = cache->keys(li, t);
      v = cache->values(li, t);
    }
    // Inference up to 160 query rows: one fused pass per row (measured per layer of the
    // 0.5B shape: 12 vs 40 us at 1 row, 79 vs 146 us at 11, 1.0 vs 1.7 ms at 139, against
    // the batched products of groupedAttention, which serve longer prompts and training).
    const torch::Tensor attn = infer && t <= 160
                                   ? attentionFused(q.transpose(1, 2), k, v, allowed)
                                   : groupedAttention(q, k, v, allowed).transpose(1, 2).reshape({b, t, nh * d});
    const torch::Tensor o = applyLinear(attn, l.o_w, torch::Tensor(), l.o, &l.o_p);
    x = infer ? x.add_(o) : x + o;
    const torch::Tensor hp = norm(x, l.post_norm);
    torch::Tensor act;
    if (fused && l.gate_up_p.defined())
    {
      act = packedGatedLinear(hp.reshape({-1, hp.size(-1)}), l.gate_up_p).view({b, t, config_.intermediate_size});
    }
    else if (fused)
    {
      const torch::Tensor gu = applyLinear(hp, l.gate_up_w, torch::Tensor(), l.gate_up);
      const int64_t inter = config_.intermediate_size;
      act = swigluFused(gu.narrow(2, 0, inter), gu.narrow(2, inter, inter));
    }
    else
    {
      act = swiglu(applyLinear(hp, l.gate_w, torch::Tensor(), l.gate), applyLinear(hp, l.up_w, torch::Tensor(), l.up));
    }
    const torch::Tensor down = applyLinear(act, l.down_w, torch::Tensor(), l.down, &l.down_p);
    x = infer ? x.add_(down) : x + down;
    if (std::find(options.taps.begin(), options.taps.end(), li) != options.taps.end())
      out.taps[li] = infer ? x.clone() : x;  // x is updated in place afterwards
  }
  if (cache != nullptr)
    cache->commit(t);
  out.hidden = norm(x, norm_w_);
  if (options.logits == LogitsMode::All)
    out.logits = projectLogits(out.hidden);
  else if (options.logits == LogitsMode::Last)
    out.logits = projectLogits(out.hidden.narrow(1, t - 1, 1));
  return out;
}

torch::Tensor Qwen2Model::projectLogits(const torch::Tensor& hidden) const
{
  return applyLinear(hidden, lm_head_w_, torch::Tensor(), lm_head_);
}

std::vector<std::pair<std::string, torch::Tensor>> Qwen2Model::namedWeights(const std::string& regex) const
{
  std::regex re;
  try
  {
    re = std::regex(regex);
  }
  catch (const std::regex_error& e)
  {
    throw Error("", "parameter group", "invalid regular expression '" + regex + "': " + e.what());
  }
  unpackWeights();
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& [name, t] : weights_)
    if (std::regex_match(name, re))
      out.emplace_back(name, t);
  return out;
}

int64_t Qwen2Model::setTrainable(const std::string& regex, bool trainable)
{
  auto group = namedWeights(regex);
  for (auto& [name, t] : group)
  {
    if (trainable && t.scalar_type() != torch::kFloat32)
      throw Error("", name, "16-bit stored weights cannot be trained; prepare with f32 storage");
    t.set_requires_grad(trainable);
  }
  return static_cast<int64_t>(group.size());
}

std::vector<torch::Tensor> Qwen2Model::trainableParameters() const
{
  unpackWeights();
  std::vector<torch::Tensor> out;
  for (const auto& [name, t] : weights_)
    if (t.requires_grad())
      out.push_back(t);
  return out;
}

torch::Tensor causalLmLoss(const torch::Tensor& logits, const torch::Tensor& targets, const torch::Tensor& valid)
{
  const int64_t v = logits.size(-1);
  const torch::Tensor lp = torch::log_softmax(logits.reshape({-1, v}), -1);
  const torch::Tensor nll = -lp.gather(1, targets.reshape({-1, 1}).to(torch::kInt64)).squeeze(1);
  if (!valid.defined())
    return nll.mean();
  const torch::Tensor m = valid.reshape({-1}).to(torch::kFloat32);
  return (nll * m).sum() / m.sum().clamp_min(1.0);
}

}  // namespace nn
}  // namespace dh_vlm
