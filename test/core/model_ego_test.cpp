// Ego model: pass 2 by prefix reuse against a full recompute (plan and differentiable
// reference), the inference path against the batched training path (padding), the shared
// planner of the two modes, guidance acceptance, and the stage-3 gradient rule.
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"
#include "model_scene_fixtures.h"

namespace dh_vlm
{
namespace model
{
namespace
{
std::unique_ptr<EgoModel> smallEgo(uint64_t seed = 1)
{
  auto m = newEgoModel(test::smallEgoConfig(), "", seed);
  m->buildPlan(nn::ComputeOptions());
  return m;
}

double maxDiff(const torch::Tensor& a, const torch::Tensor& b)
{
  return (a - b).abs().max().item<double>();
}

TEST(ModelEgo, Pass2ByPrefixReuseEqualsFullRecompute)
{
  const auto ego = smallEgo();
  torch::NoGradGuard ng;
  const SceneInput s = test::scene(5, 2, perception::kAgentFeatureDim, false, 11);
  nn::RunState state = ego->plan().newState();
  const EgoPass1 p1 = ego->pass1(s, state);
  EXPECT_EQ(state.cache.length(), p1.prompt.layout.length);
  const torch::Tensor z = torch::randn({1, 64});
  const IdleOutput r = ego->refine(p1, z);
  ASSERT_EQ(r.refined.sizes(), (std::vector<int64_t>{1, 3, 32}));
  const torch::Tensor s2 = ego->pass2(p1, r.refined, state);
  ASSERT_EQ(s2.sizes(), (std::vector<int64_t>{4, 32}));
  EXPECT_EQ(state.cache.length(), p1.prompt.layout.length + 4);

  // Full recompute: the prompt and the appended tokens in one pass, on the plan and on the
  // plain differentiable forward of the weights.
  std::vector<nn::Segment> all = ego->segments(p1.prompt);
  all.push_back(nn::Segment::fromEmbeddings(r.refined[0]));
  all.push_back(nn::Segment::fromEmbeddings(ego->planningQuery()));
  nn::ForwardOptions fo;
  fo.logits = nn::LogitsMode::None;
  const torch::Tensor full = ego->plan().forward(all, fo).hidden[0];
  const torch::Tensor ref = ego->weights().forward(all, fo).hidden[0];
  const int64_t t = p1.prompt.layout.length;
  EXPECT_LT(maxDiff(s2, full.narrow(0, t, 4)), 1e-4);
  EXPECT_LT(maxDiff(s2, ref.narrow(0, t, 4)), 1e-4);
  EXPECT_LT(maxDiff(p1.hidden, ref.narrow(0, 0, t)), 1e-4);
  // Pass 2 again on the same pass 1 (cache truncated back to the prompt) gives the same.
  EXPECT_LT(maxDiff(ego->pass2(p1, r.refined, state), s2), 1e-6);
}

TEST(ModelEgo, InferenceAgreesWithBatchedTrainingForward)
{
  const auto ego = smallEgo(2);
  test::randomiseCooperativeResidual(*ego, 2);
  const SceneInput s0 = test::scene(6, 3, perception::kAgentFeatureDim, false, 21);
  const SceneInput s1 = test::scene(2, 1, perception::kAgentFeatureDim, false, 22);  // shorter: padded
  const torch::Tensor z = torch::randn({2, 1, 64});
  nn::RunState state = ego->plan().newState();
  const EgoOutput c0 = ego->runCooperative(s0, z[0], state);
  const EgoOutput c1 = ego->runCooperative(s1, z[1], state);
  const EgoOutput e1 = ego->runEgoOnly(s1, state);
  torch::NoGradGuard ng;
  const EgoTrainOutput tr = ego->trainForward({ego->buildPrompt(s0), ego->buildPrompt(s1)}, z);
  EXPECT_LT(maxDiff(tr.cooperative.waypoints[0], c0.plan.waypoints[0]), 1e-4);
  EXPECT_LT(maxDiff(tr.cooperative.waypoints[1], c1.plan.waypoints[0]), 1e-4);
  EXPECT_LT(maxDiff(tr.ego_only.waypoints[1], e1.plan.waypoints[0]), 1e-4);
  EXPECT_LT(maxDiff(tr.activation_coop[1], c1.activation[0]), 1e-4);
  EXPECT_LT(maxDiff(tr.activation_ego[1], e1.activation[0]), 1e-4);
  EXPECT_EQ(c0.activation.sizes(), (std::vector<int64_t>{1, 16, 16}));
  // The guidance matters: another z_inf moves the cooperative plan, not the ego-only one.
  const EgoOutput c0b = ego->runCooperative(s0, z[0] * 3.0 + 1.0, state);
  EXPECT_GT(maxDiff(c0b.plan.waypoints, c0.plan.waypoints), 1e-6);
}

TEST(ModelEgo, BothModesShareThePlanner)
{
  const auto ego = smallEgo(3);
  const SceneInput s = test::scene(4, 2, perception::kAgentFeatureDim, false, 31);
  nn::RunState state = ego->plan().newState();
  torch::NoGradGuard ng;
  const EgoPass1 p1 = ego->pass1(s, state);
  const EgoOutput e = ego->headsEgoOnly(p1);
  // Ego-only reads the pass-1 state of the last prompt token.
  EXPECT_TRUE(torch::equal(e.planning_state, p1.hidden[p1.prompt.layout.length - 1]));
  const torch::Tensor s2 = ego->pass2(p1, ego->refine(p1, torch::randn({1, 64})).refined, state);
  // Untrained residual (zeros): cooperative plans exactly as ego-only, activation included.
  const EgoOutput c0 = ego->headsCooperative(p1, s2);
  EXPECT_TRUE(torch::equal(c0.planning_state, e.planning_state));
  EXPECT_TRUE(torch::equal(c0.plan.waypoints, e.plan.waypoints));
  EXPECT_TRUE(torch::equal(c0.activation, e.activation));
  // Trained: the pass-1 state plus W s + b of the planning query's pass-2 state (row P = 3).
  test::randomiseCooperativeResidual(*ego, 3);
  const EgoOutput c = ego->headsCooperative(p1, s2);
  const torch::Tensor w = ego->heads().at("coop_residual.plan.weight"), b = ego->heads().at("coop_residual.plan.bias");
  EXPECT_LT(maxDiff(c.planning_state, p1.hidden[p1.prompt.layout.length - 1] + w.matmul(s2[3]) + b), 1e-5);
  const torch::Tensor wl = ego->heads().at("coop_residual.latent.weight");
  const torch::Tensor bl = ego->heads().at("coop_residual.latent.bias");
  EXPECT_LT(maxDiff(c.latent, p1.summary + s2.narrow(0, 0, 3).matmul(wl.t()) + bl), 1e-5);
  EXPECT_GT(maxDiff(c.plan.waypoints, e.plan.waypoints), 1e-6);
  // Pass-2 states of another length are refused, naming them.
  EXPECT_THROW(ego->headsCooperative(p1, s2.narrow(0, 0, 3)), Error);
  // One planner: changing its output bias shifts both modes' first offset by the same amount.
  torch::Tensor bias = ego->heads().at("planner.fc2.bias");
  bias[0] += 1.5;
  const EgoOutput e2 = ego->headsEgoOnly(p1), c2 = ego->headsCooperative(p1, s2);
  EXPECT_NEAR((e2.plan.offsets - e.plan.offsets)[0][0][0].item<double>(), 1.5, 1e-5);
  EXPECT_NEAR((c2.plan.offsets - c.plan.offsets)[0][0][0].item<double>(), 1.5, 1e-5);
}

TEST(ModelEgo, GuidanceAcceptedOnlyFromTheTrainedInfrastructureModel)
{
  const auto ego = smallEgo(4);
  GuidanceMeta meta;
  meta.model_fingerprint = std::string(64, 'a');
  meta.layer_indices = {1, 2, 3};
  const torch::Tensor z = torch::randn({1, 64});
  const GuidanceKey key = makeGuidanceKey(std::vector<uint8_t>(16, 7));
  ego->setGuidanceSource(meta.model_fingerprint, meta.layer_indices);
  const GuidanceDecodeResult ok = ego->decode(encodeGuidance(z, GuidanceEncoding::Float32, meta, key));
  ASSERT_TRUE(ok.ok()) << ok.reason;
  EXPECT_TRUE(torch::equal(ok.z, z));
  // The receiver's full check (tag, content, replay) against the ego's expectation.
  GuidanceVerifier verifier(key, ego->guidanceExpectation());
  EXPECT_TRUE(verifier.verify(encodeGuidance(z, GuidanceEncoding::Float32, meta, key)).ok());
  meta.model_fingerprint = std::string(64, 'b');
  EXPECT_EQ(ego->decode(encodeGuidance(z, GuidanceEncoding::Float32, meta, key)).rejection,
            GuidanceRejection::FingerprintMismatch);
  meta.model_fingerprint = std::string(64, 'a');
  EXPECT_NE(ego->decode(encodeGuidance(torch::randn({1, 32}), GuidanceEncoding::Float32, meta, key)).rejection,
            GuidanceRejection::None);
  nn::RunState state = ego->plan().newState();
  EXPECT_THROW(
      ego->runCooperative(test::scene(1, 1, perception::kAgentFeatureDim, false, 1), torch::randn({1, 63}), state),
      Error);
}

bool anyNonZeroGrad(const std::vector<std::pair<std::string, torch::Tensor>>& named)
{
  for (const auto& [name, t] : named)
    if (t.grad().defined() && t.grad().abs().sum().item<double>() > 0.0)
      return true;
  return false;
}

TEST(ModelEgo, StageThreeTrainsHlaAndIdleOnly)
{
  auto infra = newInfraModel(test::smallInfraConfig(), "", 5);
  auto ego = newEgoModel(test::smallEgoConfig(), "", 6);
  const std::vector<torch::Tensor> params = applyTrainingStage(TrainingStage::kLatent, infra.get(), ego.get());
  EXPECT_EQ(infra->weights().trainableParameters().size(), 0u);
  EXPECT_EQ(ego->weights().trainableParameters().size(), 0u);
  const int64_t expected = infra->heads().parameterCount("(hla|temporal)\\..*") +
                           ego->heads().parameterCount("(idle|plan_query|coop_residual)\\..*");
  int64_t got = 0;
  for (const auto& p : params)
    got += p.numel();
  EXPECT_EQ(got, expected);

  std::vector<ScenePrompt> ip, ep;
  for (uint64_t i = 0; i < 2; ++i)
  {
    ip.push_back(infra->buildPrompt(test::scene(3 + static_cast<int>(i), 2, fusion::kFusedFeatureDim, true, 40 + i)));
    ep.push_back(
        ego->buildPrompt(test::scene(2 + static_cast<int>(i), 1, perception::kAgentFeatureDim, false, 50 + i)));
  }
  const torch::Tensor ages = torch::tensor({1, 0, 1, 0}, torch::kInt64).reshape({2, 2});
  auto backward = [&]()
  {
    for (const auto& p : params)
      if (p.grad().defined())
        p.mutable_grad().zero_();
    const HlaOutput h = infra->hlaBatch(ip);  // z~ [2, 1, 64]
    // G over a two-entry window per sample (this frame and a frame-old copy of the other).
    const torch::Tensor entries = torch::stack({h.z.flip(0), h.z}, 1);  // [2, 2, 1, 64]
    const EgoTrainOutput out = ego->trainForward(ep, infra->temporal().forward(entries, ages, torch::Tensor()));
    (out.cooperative.waypoints.pow(2).sum() + out.activation_coop.sigmoid().sum()).backward();
  };
  // At the zero-initialised residual only the residual itself learns from the first step: the
  // cooperative output does not yet depend on anything before it.
  backward();
  EXPECT_TRUE(anyNonZeroGrad(ego->heads().named("coop_residual\\.plan\\..*")));
  EXPECT_TRUE(anyNonZeroGrad(ego->heads().named("coop_residual\\.latent\\..*")));
  EXPECT_FALSE(anyNonZeroGrad(ego->heads().named("idle\\..*")));
  EXPECT_FALSE(anyNonZeroGrad(infra->heads().named("hla\\..*")));
  test::randomiseCooperativeResidual(*ego, 7);  // as after some stage-3 steps
  backward();
  for (const auto& [name, t] : infra->weights().named(".*"))
    EXPECT_FALSE(t.grad().defined() && t.grad().abs().sum().item<double>() > 0) << name;
  for (const auto& [name, t] : ego->weights().named(".*"))
    EXPECT_FALSE(t.grad().defined() && t.grad().abs().sum().item<double>() > 0) << name;
  EXPECT_TRUE(anyNonZeroGrad(infra->heads().named("hla\\.queries")));
  EXPECT_TRUE(anyNonZeroGrad(infra->heads().named("hla\\.layer_logits")));
  EXPECT_TRUE(anyNonZeroGrad(ego->heads().named("idle\\.adapter\\..*")));
  EXPECT_TRUE(anyNonZeroGrad(ego->heads().named("idle\\.veh_mlp\\..*")));
  EXPECT_TRUE(anyNonZeroGrad(ego->heads().named("plan_query\\..*")));
  // Frozen heads (projectors, planner) get nothing either.
  EXPECT_FALSE(anyNonZeroGrad(ego->heads().named("planner\\..*")));
  EXPECT_FALSE(anyNonZeroGrad(infra->heads().named("agent_projector\\..*")));

  // Stage 2 for comparison: the ego backbone and its planner train, IDLE does not.
  const auto p2 = applyTrainingStage(TrainingStage::kEgo, nullptr, ego.get());
  EXPECT_GT(ego->weights().trainableParameters().size(), 0u);
  EXPECT_EQ(ego->heads().parameterCount("idle\\..*") > 0, true);
  for (const auto& [name, t] : ego->heads().named("idle\\..*"))
    EXPECT_FALSE(t.requires_grad()) << name;
  for (const auto& [name, t] : ego->heads().named("planner\\..*"))
    EXPECT_TRUE(t.requires_grad()) << name;
  EXPECT_FALSE(p2.empty());
}

}  // namespace
}  // namespace model
}  // namespace dh_vlm
