// Qwen2 weights: declaration, loading, saving, parameter groups, and the plain forward.
#include "dh_vlm/nn/qwen2_weights.h"

#include <filesystem>
#include <regex>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/ops.h"
#include "dh_vlm/nn/safetensors.h"

namespace dh_vlm
{
namespace nn
{
namespace fs = std::filesystem;

std::string shapeString(const std::vector<int64_t>& s)
{
  std::ostringstream os;
  os << "[";
  for (size_t i = 0; i < s.size(); ++i)
    os << (i ? ", " : "") << s[i];
  os << "]";
  return os.str();
}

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

torch::Tensor Qwen2Weights::declare(const std::string& name, std::vector<int64_t> shape, torch::ScalarType type)
{
  torch::Tensor t = torch::zeros(shape, torch::TensorOptions().dtype(type));
  // fp32 weights are trainable leaves by default (16-bit ones cannot be trained).
  if (type == torch::kFloat32)
    t.set_requires_grad(true);
  specs_.push_back({name, shape});
  tensors_[name] = t;
  return t;
}

Qwen2Weights::Qwen2Weights(const ModelConfig& config, torch::ScalarType storage_in)
    : config_(config), storage_(storage_in == torch::kInt8 ? torch::kFloat32 : storage_in)
{
  const torch::ScalarType storage = storage_;
  config_.validate("model config");
  const int64_t h = config_.hidden_size, d = config_.headDim();
  const int64_t qd = config_.num_attention_heads * d, kvd = config_.num_key_value_heads * d;
  const int64_t inter = config_.intermediate_size;
  const auto f32 = torch::kFloat32;
  declare("model.embed_tokens.weight", {config_.vocab_size, h}, storage);
  for (int64_t i = 0; i < config_.num_hidden_layers; ++i)
  {
    const std::string p = "model.layers." + std::to_string(i) + ".";
    declare(p + "self_attn.q_proj.weight", {qd, h}, storage);
    declare(p + "self_attn.q_proj.bias", {qd}, f32);
    declare(p + "self_attn.k_proj.weight", {kvd, h}, storage);
    declare(p + "self_attn.k_proj.bias", {kvd}, f32);
    declare(p + "self_attn.v_proj.weight", {kvd, h}, storage);
    declare(p + "self_attn.v_proj.bias", {kvd}, f32);
    declare(p + "self_attn.o_proj.weight", {h, qd}, storage);
    declare(p + "mlp.gate_proj.weight", {inter, h}, storage);
    declare(p + "mlp.up_proj.weight", {inter, h}, storage);
    declare(p + "mlp.down_proj.weight", {h, inter}, storage);
    declare(p + "input_layernorm.weight", {h}, f32);
    declare(p + "post_attention_layernorm.weight", {h}, f32);
  }
  declare("model.norm.weight", {h}, f32);
  if (!config_.tie_word_embeddings)
    declare("lm_head.weight", {config_.vocab_size, h}, storage);
  torch::NoGradGuard no_grad;
  for (const WeightSpec& spec : specs_)
    if (spec.name.find("norm") != std::string::npos)
      tensors_.at(spec.name).fill_(1.0);
  bindLayers();
}

void Qwen2Weights::bindLayers()
{
  layers_.clear();
  for (int64_t i = 0; i < config_.num_hidden_layers; ++i)
  {
    const std::string p = "model.layers." + std::to_string(i) + ".";
    auto at = [&](const std::string& n) { return tensors_.at(p + n); };
    LayerWeights l;
    l.q_w = at("self_attn.q_proj.weight");
    l.q_b = at("self_attn.q_proj.bias");
    l.k_w = at("self_attn.k_proj.weight");
    l.k_b = at("self_attn.k_proj.bias");
    l.v_w = at("self_attn.v_proj.weight");
    l.v_b = at("self_attn.v_proj.bias");
    l.o_w = at("self_attn.o_proj.weight");
    l.gate_w = at("mlp.gate_proj.weight");
    l.up_w = at("mlp.up_proj.weight");
    l.down_w = at("mlp.down_proj.weight");
    l.in_norm = at("input_layernorm.weight");
    l.post_norm = at("post_attention_layernorm.weight");
    layers_.push_back(l);
  }
  embed_w_ = tensors_.at("model.embed_tokens.weight");
  norm_w_ = tensors_.at("model.norm.weight");
  lm_head_w_ = config_.tie_word_embeddings ? embed_w_ : tensors_.at("lm_head.weight");
}

LayerWeights Qwen2Weights::takeLayer(int64_t i)
{
  LayerWeights l = layers_.at(static_cast<size_t>(i));
  layers_[static_cast<size_t>(i)] = LayerWeights();
  const std::string prefix = "model.layers." + std::to_string(i) + ".";
  for (auto it = tensors_.begin(); it != tensors_.end();)
    it = it->first.rfind(prefix, 0) == 0 ? tensors_.erase(it) : std::next(it);
  return l;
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

Qwen2Weights Qwen2Weights::fromPretrained(const std::string& path, torch::ScalarType storage)
{
  const ModelConfig config = loadModelConfig(path);
  if (storage == torch::kInt8)
    storage = checkpointDtype(path) == torch::kBFloat16 ? torch::kBFloat16 : torch::kFloat32;
  Qwen2Weights w(config, storage);
  w.load(weightsFolder(path, config));
  return w;
}

torch::ScalarType Qwen2Weights::checkpointDtype(const std::string& path)
{
  const std::string weights = weightsFolder(path, loadModelConfig(path));
  const SafetensorsReader reader(weights);
  const std::string name = "model.embed_tokens.weight";
  if (!reader.contains(name))
    throw Error(weights, name, "missing tensor");
  return safetensorsDtype(reader.entry(name).dtype, reader.file(name), name);
}

void Qwen2Weights::load(const std::string& path)
{
  const SafetensorsReader reader(path);
  for (const std::string& name : reader.names())
  {
    if (tensors_.count(name))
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
    tensors_.at(spec.name).copy_(reader.tensor(spec.name));
}

void Qwen2Weights::save(const std::string& folder, uint64_t max_shard_bytes) const
{
  fs::create_directories(folder);
  saveHfConfig(config_, (fs::path(folder) / "config.json").string());
  std::map<std::string, torch::Tensor> tensors;
  for (const auto& [name, t] : tensors_)
    tensors[name] = t.detach();
  saveSafetensorsFolder(folder, tensors, max_shard_bytes);
}

void Qwen2Weights::initRandom(uint64_t seed, double std, double norm_std)
{
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  for (const WeightSpec& spec : specs_)
  {
    torch::Tensor t = tensors_.at(spec.name);
    if (spec.name.find("norm") != std::string::npos)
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

Qwen2Weights Qwen2Weights::withStorage(torch::ScalarType storage) const
{
  if (storage == torch::kInt8)
    throw Error("", "storage", "int8 is quantized by the inference plan (Qwen2Plan), not held by the weights");
  Qwen2Weights w = *this;
  if (storage == storage_)
    return w;
  torch::NoGradGuard no_grad;
  for (const WeightSpec& spec : specs_)
  {
    torch::Tensor& t = w.tensors_.at(spec.name);
    if (t.dim() == 2)
      t = t.detach().to(storage).set_requires_grad(storage == torch::kFloat32 && t.requires_grad());
  }
  w.storage_ = storage;
  w.bindLayers();
  return w;
}

torch::Tensor embedTokens(const torch::Tensor& table, const torch::Tensor& ids, int64_t vocab)
{
  if (ids.numel() > 0)
  {
    const int64_t lo = ids.min().item<int64_t>(), hi = ids.max().item<int64_t>();
    if (lo < 0 || hi >= vocab)
      throw Error("", "tokens",
                  "token id " + std::to_string(lo < 0 ? lo : hi) + " outside the vocabulary [0, " +
                      std::to_string(vocab) + ")");
  }
  auto shape = ids.sizes().vec();
  shape.push_back(table.size(1));
  return table.index_select(0, ids.reshape({-1}).to(torch::kInt64)).to(torch::kFloat32).view(shape);
}

torch::Tensor Qwen2Weights::embed(const torch::Tensor& ids) const
{
  return embedTokens(embed_w_, ids, config_.vocab_size);
}

std::pair<torch::Tensor, torch::Tensor> assembleSegments(const std::vector<Segment>& segments,
                                                         const torch::Tensor& embedding, const ModelConfig& config,
                                                         int64_t next)
{
  std::vector<torch::Tensor> parts;
  std::vector<int64_t> positions;
  for (size_t si = 0; si < segments.size(); ++si)
  {
    const Segment& s = segments[si];
    const std::string field = "segments[" + std::to_string(si) + "]";
    if (s.embeddings.defined())
    {
      if (!s.tokens.empty())
        throw Error("", field, "holds both token ids and embeddings");
      if (s.embeddings.dim() != 2 || s.embeddings.size(1) != config.hidden_size)
        throw Error("", field,
                    "embeddings must be [n, " + std::to_string(config.hidden_size) + "], got " +
                        shapeString(s.embeddings.sizes().vec()));
      parts.push_back(s.embeddings.to(torch::kFloat32));
    }
    else
    {
      parts.push_back(embedTokens(embedding, torch::tensor(s.tokens, torch::kInt64), config.vocab_size));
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
  return {torch::cat(parts, 0).unsqueeze(0), torch::tensor(positions, torch::kInt64).unsqueeze(0)};
}

void checkForwardOptions(const ForwardOptions& options, int64_t layers)
{
  for (int64_t tap : options.taps)
    if (tap < 0 || tap >= layers)
      throw Error("", "taps", "layer " + std::to_string(tap) + " outside [0, " + std::to_string(layers) + ")");
}

ForwardOutput Qwen2Weights::forward(const torch::Tensor& embeds, const torch::Tensor& positions,
                                    const torch::Tensor& valid_in, const ForwardOptions& options) const
{
  const int64_t b = embeds.size(0), t = embeds.size(1);
  const int64_t nh = config_.num_attention_heads, nkv = config_.num_key_value_heads, d = config_.headDim();
  const int64_t nl = config_.num_hidden_layers;
  checkForwardOptions(options, nl);
  if (positions.size(0) != b || positions.size(1) != t)
    throw Error("", "positions", "shape must match the embeddings' [B, T]");
  const torch::Tensor valid = valid_in.defined() ? valid_in.to(torch::kBool) : torch::ones({b, t}, torch::kBool);
  const torch::Tensor allowed = attentionMask(positions, positions, valid);
  const auto [cos, sin] = ropeTables(positions, d, config_.rope_theta);
  const double eps = config_.rms_norm_eps;
  // 16-bit matrices are widened per use (training needs fp32 storage anyway).
  auto linear = [](const torch::Tensor& x, const torch::Tensor& w, const torch::Tensor& bias)
  { return torch::linear(x, w.scalar_type() == torch::kFloat32 ? w : w.to(torch::kFloat32), bias); };

  ForwardOutput out;
  torch::Tensor x = embeds.to(torch::kFloat32);  // [b, t, h]
  for (int64_t li = 0; li < nl; ++li)
  {
    const LayerWeights& l = layers_[li];
    const torch::Tensor hn = rmsNorm(x, l.in_norm, eps);
    const torch::Tensor q = applyRope(linear(hn, l.q_w, l.q_b).view({b, t, nh, d}).transpose(1, 2), cos, sin);
    const torch::Tensor k = applyRope(linear(hn, l.k_w, l.k_b).view({b, t, nkv, d}).transpose(1, 2), cos, sin);
    const torch::Tensor v = linear(hn, l.v_w, l.v_b).view({b, t, nkv, d}).transpose(1, 2);
    const torch::Tensor attn = groupedAttention(q, k, v, allowed).transpose(1, 2).reshape({b, t, nh * d});
    x = x + linear(attn, l.o_w, torch::Tensor());
    const torch::Tensor hp = rmsNorm(x, l.post_norm, eps);
    x = x + linear(swiglu(linear(hp, l.gate_w, torch::Tensor()), linear(hp, l.up_w, torch::Tensor())), l.down_w,
                   torch::Tensor());
    if (std::find(options.taps.begin(), options.taps.end(), li) != options.taps.end())
      out.taps[li] = x;
  }
  out.hidden = rmsNorm(x, norm_w_, eps);
  if (options.logits == LogitsMode::All)
    out.logits = linear(out.hidden, lm_head_w_, torch::Tensor());
  else if (options.logits == LogitsMode::Last)
    out.logits = linear(out.hidden.narrow(1, t - 1, 1), lm_head_w_, torch::Tensor());
  return out;
}

ForwardOutput Qwen2Weights::forward(const std::vector<Segment>& segments, const ForwardOptions& options) const
{
  const auto [embeds, positions] = assembleSegments(segments, embed_w_, config_, 0);
  return forward(embeds, positions, torch::Tensor(), options);
}

std::vector<std::pair<std::string, torch::Tensor>> Qwen2Weights::named(const std::string& regex) const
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
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& [name, t] : tensors_)
    if (std::regex_match(name, re))
      out.emplace_back(name, t);
  return out;
}

int64_t Qwen2Weights::setTrainable(const std::string& regex, bool trainable)
{
  auto group = named(regex);
  for (auto& [name, t] : group)
  {
    if (trainable && t.scalar_type() != torch::kFloat32)
      throw Error("", name, "16-bit stored weights cannot be trained; use f32 storage");
    t.set_requires_grad(trainable);
  }
  return static_cast<int64_t>(group.size());
}

std::vector<torch::Tensor> Qwen2Weights::trainableParameters() const
{
  std::vector<torch::Tensor> out;
  for (const auto& [name, t] : tensors_)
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
