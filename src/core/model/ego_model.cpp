// Ego model: pass 1, IDLE, pass 2 by prefix reuse, planner and activation heads.
#include "dh_vlm/model/ego_model.h"

#include <torch/nn/functional.h>
#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
DhVlmConfig checkedEgo(DhVlmConfig c)
{
  if (c.role != Role::kEgo)
    throw Error(c.name, "role", "EgoModel needs role ego");
  return c;
}

torch::Tensor rows(const torch::Tensor& states, const std::vector<int64_t>& index)
{
  return states.index_select(0, torch::tensor(index, torch::kInt64));
}
}  // namespace

EgoModel::EgoModel(DhVlmConfig config, nn::Qwen2Weights backbone, text::Tokenizer tokenizer)
    : DhVlmModel(checkedEgo(std::move(config)), std::move(backbone), std::move(tokenizer)),
      idle_(config_.idle, heads_),
      planner_(config_.planner, heads_),
      activation_(config_.activation, heads_),
      plan_query_(heads_.declare("plan_query.embedding", {1, config_.llm.hidden_size}, HeadInit::Normal, 0.02))
{
  const int64_t he = config_.llm.hidden_size;
  res_plan_w_ = heads_.declare("coop_residual.plan.weight", {he, he}, HeadInit::Zeros);
  res_plan_b_ = heads_.declare("coop_residual.plan.bias", {he}, HeadInit::Zeros);
  res_latent_w_ = heads_.declare("coop_residual.latent.weight", {he, he}, HeadInit::Zeros);
  res_latent_b_ = heads_.declare("coop_residual.latent.bias", {he}, HeadInit::Zeros);
}

GuidanceExpectation EgoModel::guidanceExpectation() const
{
  GuidanceExpectation e;
  e.model_fingerprint = config_.guidance_fingerprint;
  e.layer_indices = config_.guidance_layers;
  e.num_latents = config_.guidance_tokens;
  e.dim = config_.idle.infra_hidden;
  return e;
}

void EgoModel::setGuidanceSource(const std::string& fingerprint, const std::vector<int64_t>& layers)
{
  config_.guidance_fingerprint = fingerprint;
  config_.guidance_layers = layers;
}

void EgoModel::setTrainedVariant(LatentKind guidance_latent, int ratio)
{
  if (ratio < 1)
    throw Error(config_.name, "variant.ratio", "must be >= 1");
  config_.variant.guidance_latent = guidance_latent;
  config_.variant.ratio = ratio;
}

GuidanceDecodeResult EgoModel::decode(const LatentGuidance& msg) const
{
  return decodeGuidance(msg, guidanceExpectation());
}

EgoPass1 EgoModel::pass1(const SceneInput& scene, nn::RunState& state) const
{
  torch::NoGradGuard no_grad;
  EgoPass1 p;
  p.prompt = buildPrompt(scene);
  state.reset();
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::None;
  p.hidden = plan().forward(segments(p.prompt), state, fo).hidden[0];  // [T, He]
  p.summary = rows(p.hidden, p.prompt.layout.summary);
  return p;
}

IdleOutput EgoModel::refine(const EgoPass1& p1, const torch::Tensor& z_inf) const
{
  torch::NoGradGuard no_grad;
  checkShape(z_inf, "ego", "z_inf", {config_.guidance_tokens, config_.idle.infra_hidden});
  return idle_.forward(p1.summary.unsqueeze(0), z_inf.unsqueeze(0));
}

torch::Tensor EgoModel::pass2(const EgoPass1& p1, const torch::Tensor& refined, nn::RunState& state) const
{
  torch::NoGradGuard no_grad;
  const int64_t t = p1.prompt.layout.length;
  if (state.cache.length() < t)
    throw Error(config_.name, "state", "the cache does not hold the pass-1 prompt (run pass1 on it first)");
  state.cache.truncate(t);
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::None;
  const torch::Tensor r = refined.dim() == 3 ? refined[0] : refined;  // [P, He]
  return plan()
      .forward({nn::Segment::fromEmbeddings(r.contiguous()), nn::Segment::fromEmbeddings(plan_query_)}, state, fo)
      .hidden[0];  // [P + 1, He]
}

torch::Tensor EgoModel::cooperativePlanState(const torch::Tensor& base, const torch::Tensor& pass2) const
{
  return base + torch::nn::functional::linear(pass2, res_plan_w_, res_plan_b_);
}

torch::Tensor EgoModel::cooperativeLatent(const torch::Tensor& base, const torch::Tensor& pass2) const
{
  return base + torch::nn::functional::linear(pass2, res_latent_w_, res_latent_b_);
}

EgoOutput EgoModel::headsCooperative(const EgoPass1& p1, const torch::Tensor& s) const
{
  torch::NoGradGuard no_grad;
  const int64_t p = s.size(0) - 1;
  if (p != p1.summary.size(0))
    throw Error(config_.name, "pass2_states",
                "has " + std::to_string(s.size(0)) + " rows, pass 1 has " + std::to_string(p1.summary.size(0)) +
                    " summary positions (+ 1 planning query expected)");
  EgoOutput o;
  o.cooperative = true;
  o.planning_state = cooperativePlanState(p1.hidden[p1.prompt.layout.last()], s[p]);
  o.plan = planner_.forward(o.planning_state.unsqueeze(0));
  o.latent = cooperativeLatent(p1.summary, s.narrow(0, 0, p));
  o.activation = activation_.forward(o.latent.unsqueeze(0));
  return o;
}

EgoOutput EgoModel::headsEgoOnly(const EgoPass1& p1) const
{
  torch::NoGradGuard no_grad;
  EgoOutput o;
  o.planning_state = p1.hidden[p1.prompt.layout.last()];
  o.plan = planner_.forward(o.planning_state.unsqueeze(0));
  o.latent = p1.summary;
  o.activation = activation_.forward(o.latent.unsqueeze(0));
  return o;
}

EgoOutput EgoModel::runCooperative(const SceneInput& scene, const torch::Tensor& z_inf, nn::RunState& state) const
{
  const EgoPass1 p1 = pass1(scene, state);
  const IdleOutput r = refine(p1, z_inf);
  return headsCooperative(p1, pass2(p1, r.refined, state));
}

EgoOutput EgoModel::runEgoOnly(const SceneInput& scene, nn::RunState& state) const
{
  return headsEgoOnly(pass1(scene, state));
}

EgoTrainOutput EgoModel::trainForward(const std::vector<ScenePrompt>& prompts, const torch::Tensor& z_inf,
                                      const torch::Tensor& guidance_valid) const
{
  const int64_t bsz = static_cast<int64_t>(prompts.size());
  EgoTrainOutput out;
  const PromptBatch b1 = batch(prompts);
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::None;
  const torch::Tensor h1 = weights().forward(b1.embeds, b1.positions, b1.valid, fo).hidden;  // [B, T, He]
  std::vector<torch::Tensor> summary, last;
  for (int64_t b = 0; b < bsz; ++b)
  {
    const PromptLayout& L = prompts[static_cast<size_t>(b)].layout;
    summary.push_back(rows(h1[b], L.summary));
    last.push_back(h1[b][L.last()]);
  }
  const torch::Tensor s1 = torch::stack(summary, 0);  // [B, P, He]
  out.ego_only = planner_.forward(torch::stack(last, 0));
  out.activation_ego = activation_.forward(s1);
  if (!z_inf.defined())
    return out;
  checkShape(z_inf, "ego", "z_inf", {bsz, config_.guidance_tokens, config_.idle.infra_hidden});
  out.idle = idle_.forward(s1, z_inf, guidance_valid);
  std::vector<torch::Tensor> appended;
  for (int64_t b = 0; b < bsz; ++b)
    appended.push_back(torch::cat({out.idle.refined[b], plan_query_}, 0));  // [P + 1, He]
  const PromptBatch b2 = batch(prompts, appended);
  const torch::Tensor h2 = weights().forward(b2.embeds, b2.positions, b2.valid, fo).hidden;
  const int64_t p = s1.size(1);
  std::vector<torch::Tensor> plan_state, latent;
  for (int64_t b = 0; b < bsz; ++b)
  {
    const int64_t t = prompts[static_cast<size_t>(b)].layout.length;
    latent.push_back(h2[b].narrow(0, t, p));
    plan_state.push_back(h2[b][t + p]);
  }
  // [B, He] -> [B, N, 2]; [B, P, He] -> [B, cellsY, cellsX]
  out.cooperative = planner_.forward(cooperativePlanState(torch::stack(last, 0), torch::stack(plan_state, 0)));
  out.activation_coop = activation_.forward(cooperativeLatent(s1, torch::stack(latent, 0)));
  return out;
}

}  // namespace model
}  // namespace dh_vlm
