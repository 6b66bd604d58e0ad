// Shared part of the DH-VLM models: backbone, tokenizer, prompt builder, projectors.
#include "dh_vlm/model/dhvlm_model.h"

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
QueryProjectorConfig projectorConfig(int64_t in, const DhVlmConfig& c)
{
  QueryProjectorConfig p;
  p.in_dim = in;
  p.hidden_dim = c.projector_hidden;
  p.out_dim = c.llm.hidden_size;
  p.eps = c.llm.rms_norm_eps;
  return p;
}
}  // namespace

void checkBackboneShapes(const nn::ModelConfig& e, const nn::ModelConfig& g, const std::string& source)
{
  auto same = [&](const char* field, int64_t a, int64_t b)
  {
    if (a != b)
      throw Error(source, field, "backbone has " + std::to_string(b) + ", the model config " + std::to_string(a));
  };
  same("hidden_size", e.hidden_size, g.hidden_size);
  same("num_hidden_layers", e.num_hidden_layers, g.num_hidden_layers);
  same("num_attention_heads", e.num_attention_heads, g.num_attention_heads);
  same("num_key_value_heads", e.num_key_value_heads, g.num_key_value_heads);
  same("intermediate_size", e.intermediate_size, g.intermediate_size);
  same("vocab_size", e.vocab_size, g.vocab_size);
  same("tie_word_embeddings", e.tie_word_embeddings, g.tie_word_embeddings);
}

DhVlmModel::DhVlmModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer)
    : config_(std::move(config)),
      weights_(std::make_unique<nn::Qwen2Weights>(std::move(backbone))),
      tokenizer_(std::move(tokenizer)),
      prompts_(config_.role, tokenizer_, config_.prompt),
      agent_proj_(projectorConfig(config_.prompt.agent_feature_dim, config_), heads_, "agent_projector"),
      lane_proj_(projectorConfig(config_.prompt.lane_feature_dim, config_), heads_, "lane_projector")
{
  checkBackboneShapes(config_.llm, weights_->config(), config_.name);
  if (tokenizer_.vocabSize() > config_.llm.vocab_size)
    throw Error(config_.tokenizer, "vocab_size",
                "tokenizer has " + std::to_string(tokenizer_.vocabSize()) + " ids, the backbone " +
                    std::to_string(config_.llm.vocab_size));
}

nn::Qwen2Weights& DhVlmModel::weights()
{
  if (!weights_)
    throw Error(config_.name, "backbone", "moved into the inference plan (buildPlan with keep_weights = false)");
  return *weights_;
}

const nn::Qwen2Weights& DhVlmModel::weights() const
{
  if (!weights_)
    throw Error(config_.name, "backbone", "moved into the inference plan (buildPlan with keep_weights = false)");
  return *weights_;
}

nn::ComputeOptions DhVlmModel::inferenceOptions() const
{
  nn::ComputeOptions o;
  if (!config_.inference_storage.empty())
    o.storage = nn::parseDtype(config_.inference_storage, "inference_storage");
  return o;
}

void DhVlmModel::buildPlan(const nn::ComputeOptions& options, bool keep_weights)
{
  if (keep_weights)
  {
    plan_ = std::make_shared<const nn::Qwen2Plan>(weights(), options);
  }
  else
  {
    nn::Qwen2Weights w = std::move(weights());
    weights_.reset();
    plan_ = std::make_shared<const nn::Qwen2Plan>(std::move(w), options);
  }
}

const nn::Qwen2Plan& DhVlmModel::plan() const
{
  if (!plan_)
    throw Error(config_.name, "plan", "not built (call buildPlan first)");
  return *plan_;
}

std::vector<nn::Segment> DhVlmModel::segments(const ScenePrompt& prompt) const
{
  torch::Tensor agents, lanes;
  if (prompt.layout.agents_count > 0)
    agents = agent_proj_.forward(prompt.agent_features);  // [Na, H]
  if (prompt.layout.lanes_count > 0)
    lanes = lane_proj_.forward(prompt.lane_features);  // [Nl, H]
  return promptSegments(prompt, agents, lanes);
}

PromptBatch DhVlmModel::batch(const std::vector<ScenePrompt>& prompts, const std::vector<torch::Tensor>& appended) const
{
  std::vector<torch::Tensor> agents, lanes;
  for (const ScenePrompt& p : prompts)
  {
    agents.push_back(p.layout.agents_count > 0 ? agent_proj_.forward(p.agent_features) : torch::Tensor());
    lanes.push_back(p.layout.lanes_count > 0 ? lane_proj_.forward(p.lane_features) : torch::Tensor());
  }
  return assembleBatch(prompts, agents, lanes, weights(), appended);
}

}  // namespace model
}  // namespace dh_vlm
