// Infrastructure model: tapped forward, HLA, temporal window, advice generation.
#include "dh_vlm/model/infra_model.h"

#include <algorithm>

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/fingerprint.h"

namespace dh_vlm
{
namespace model
{
namespace
{
DhVlmConfig checkedInfra(DhVlmConfig c)
{
  if (c.role != Role::kInfrastructure)
    throw Error(c.name, "role", "InfraModel needs role infrastructure");
  return c;
}
}  // namespace

InfraModel::InfraModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer)
    : DhVlmModel(checkedInfra(std::move(config)), std::move(backbone), std::move(tokenizer)),
      hla_(config_.hla, heads_),
      temporal_(config_.temporal, heads_)
{
}

std::string InfraModel::fingerprint() const
{
  return modelFingerprint(config_.llm, hla_, temporal_);
}

InfraStep InfraModel::step(const SceneInput& scene, int64_t frame, nn::RunState& state, TemporalWindow& window) const
{
  torch::NoGradGuard no_grad;
  InfraStep out;
  out.prompt = buildPrompt(scene);
  state.reset();
  nn::ForwardOptions fo;
  fo.taps = config_.hla.layers;
  fo.logits = nn::LogitsMode::Last;
  const nn::ForwardOutput f = plan().forward(segments(out.prompt), state, fo);
  out.hla = hla_.forward(f.taps, torch::Tensor());  // one row, no padding
  out.last_logits = f.logits.reshape({-1});
  out.new_sequence = window.push(frame, out.hla.z[0].detach());
  const TemporalBatch w = window.gather(frame);
  out.z_inf = temporal_.forward(w.entries, w.ages, w.valid)[0];  // [M, H]
  return out;
}

InfraAdviceOutput InfraModel::advise(const InfraStep& step, nn::RunState& state, nn::GenerationOptions options) const
{
  torch::NoGradGuard no_grad;
  if (state.cache.length() < step.prompt.layout.length)
    throw Error(config_.name, "state", "the cache does not hold this step's prompt (run step on it first)");
  state.cache.truncate(step.prompt.layout.length);  // an earlier advice from this step is dropped
  if (options.max_new_tokens <= 0)
    options.max_new_tokens = config_.advice_max_tokens;
  if (options.stop_tokens.empty())
    for (const char* s : {"<|im_end|>", "<|endoftext|>"})
      if (tokenizer_.tokenToId(s) >= 0)
        options.stop_tokens.push_back(tokenizer_.tokenToId(s));
  const int64_t vocab = std::min<int64_t>(tokenizer_.vocabSize(), config_.llm.vocab_size);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(options.seed);
  InfraAdviceOutput out;
  torch::Tensor logits = step.last_logits;
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::Last;
  for (int64_t i = 0; i < options.max_new_tokens; ++i)
  {
    // Backbone rows past the tokenizer (a vocabulary padded for alignment) are never sampled.
    const int64_t token = nn::sampleToken(logits.narrow(0, 0, vocab), options.temperature, options.top_p, gen);
    out.tokens.push_back(token);
    if (std::find(options.stop_tokens.begin(), options.stop_tokens.end(), token) != options.stop_tokens.end())
    {
      out.stopped = true;
      break;
    }
    if (i + 1 == options.max_new_tokens)
      break;
    logits = plan().forward({nn::Segment::fromTokens({token})}, state, fo).logits.reshape({-1});
  }
  out.text = tokenizer_.decode(std::vector<int32_t>(out.tokens.begin(), out.tokens.end()), /*skip_special=*/true);
  out.parsed = parseAdvice(out.text);
  return out;
}

HlaOutput InfraModel::hlaBatch(const std::vector<ScenePrompt>& prompts) const
{
  const PromptBatch b = batch(prompts);
  nn::ForwardOptions fo;
  fo.taps = config_.hla.layers;
  fo.logits = nn::LogitsMode::None;
  const nn::ForwardOutput f = weights().forward(b.embeds, b.positions, b.valid, fo);
  return hla_.forward(f.taps, b.valid);
}

nn::ForwardOutput InfraModel::lmBatch(const std::vector<ScenePrompt>& prompts,
                                      const std::vector<std::vector<int64_t>>& answers, PromptBatch* batch_out) const
{
  if (answers.size() != prompts.size())
    throw Error(config_.name, "answers", "one per prompt expected");
  std::vector<torch::Tensor> appended;
  for (const auto& a : answers)
    appended.push_back(a.empty() ? torch::Tensor() : weights().embed(torch::tensor(a, torch::kInt64)));
  PromptBatch b = batch(prompts, appended);
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::All;
  nn::ForwardOutput f = weights().forward(b.embeds, b.positions, b.valid, fo);
  if (batch_out)
    *batch_out = std::move(b);
  return f;
}

}  // namespace model
}  // namespace dh_vlm
