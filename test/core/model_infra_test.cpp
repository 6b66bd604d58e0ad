// Infrastructure model: the inference step (taps, HLA, G) against an independent reference on
// the differentiable backbone, the batched training path with padding, the final-layer
// ablation, and advice generation continuing the prompt's KV cache.
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"
#include "model_scene_fixtures.h"

namespace dh_vlm
{
namespace model
{
namespace
{
double maxDiff(const torch::Tensor& a, const torch::Tensor& b)
{
  return (a - b).abs().max().item<double>();
}

// HLA by its definition (eq. 2-3) with plain loops: per layer, softmax over the tokens of
// q . h_i, then the alpha-weighted sum over layers.
torch::Tensor hlaByHand(const std::map<int64_t, torch::Tensor>& taps, const std::vector<int64_t>& layers,
                        const torch::Tensor& q /*[H]*/, const torch::Tensor& w /*[|S|]*/)
{
  const auto wv = w.accessor<float, 1>();
  double wsum = 0.0;
  for (int64_t s = 0; s < w.size(0); ++s)
    wsum += std::exp(static_cast<double>(wv[s]));
  torch::Tensor z = torch::zeros({q.size(0)}, torch::kFloat64);
  for (size_t s = 0; s < layers.size(); ++s)
  {
    const torch::Tensor h = taps.at(layers[s])[0].to(torch::kFloat64);  // [T, H]
    std::vector<double> e;
    double den = 0.0;
    for (int64_t i = 0; i < h.size(0); ++i)
    {
      e.push_back(std::exp((h[i] * q.to(torch::kFloat64)).sum().item<double>()));
      den += e.back();
    }
    torch::Tensor agg = torch::zeros_like(z);
    for (int64_t i = 0; i < h.size(0); ++i)
      agg += h[i] * (e[static_cast<size_t>(i)] / den);
    z += agg * (std::exp(static_cast<double>(wv[static_cast<int64_t>(s)])) / wsum);
  }
  return z.to(torch::kFloat32);
}

TEST(ModelInfra, StepMatchesReferenceAndOneEntryWindowIsTheEntry)
{
  auto infra = newInfraModel(test::smallInfraConfig(), "", 7);
  // Non-trivial HLA weights (they start at zero: the mean).
  torch::NoGradGuard ng;
  infra->heads().at("hla.queries").normal_(0.0, 0.3);
  infra->heads().at("hla.layer_logits").copy_(torch::tensor({0.5f, -1.0f, 2.0f}));
  infra->buildPlan(nn::ComputeOptions());
  const SceneInput s = test::scene(5, 2, fusion::kFusedFeatureDim, true, 61);
  nn::RunState state = infra->plan().newState();
  TemporalWindow window = infra->newWindow();
  const InfraStep st = infra->step(s, 0, state, window);
  EXPECT_EQ(state.cache.length(), st.prompt.layout.length);
  ASSERT_EQ(st.z_inf.sizes(), (std::vector<int64_t>{1, 64}));

  nn::ForwardOptions fo;
  fo.taps = infra->config().hla.layers;
  const nn::ForwardOutput ref = infra->weights().forward(infra->segments(st.prompt), fo);
  const torch::Tensor z_ref =
      hlaByHand(ref.taps, fo.taps, infra->heads().at("hla.queries")[0], infra->heads().at("hla.layer_logits"));
  EXPECT_LT(maxDiff(st.hla.z[0][0], z_ref), 1e-4);
  EXPECT_LT(maxDiff(st.z_inf[0], z_ref), 1e-4);  // G of one entry is that entry
  EXPECT_LT(maxDiff(st.last_logits, ref.logits.reshape({-1})), 1e-3);

  // A second frame: G combines both entries, so z_inf lies between them.
  const InfraStep st2 = infra->step(test::scene(3, 1, fusion::kFusedFeatureDim, true, 62), 1, state, window);
  EXPECT_EQ(window.size(), 2u);
  const torch::Tensor lo = torch::min(st.hla.z[0][0], st2.hla.z[0][0]) - 1e-5;
  const torch::Tensor hi = torch::max(st.hla.z[0][0], st2.hla.z[0][0]) + 1e-5;
  EXPECT_TRUE((st2.z_inf[0] >= lo).all().item<bool>());
  EXPECT_TRUE((st2.z_inf[0] <= hi).all().item<bool>());
  // A frame not after the newest restarts the sequence.
  EXPECT_TRUE(infra->step(s, 0, state, window).new_sequence);
  EXPECT_EQ(window.size(), 1u);
}

TEST(ModelInfra, BatchedHlaWithPaddingAgreesWithSingleSteps)
{
  auto infra = newInfraModel(test::smallInfraConfig(), "", 8);
  infra->buildPlan(nn::ComputeOptions());
  const SceneInput a = test::scene(6, 3, fusion::kFusedFeatureDim, true, 71);
  const SceneInput b = test::scene(1, 0, fusion::kFusedFeatureDim, true, 72);
  nn::RunState state = infra->plan().newState();
  TemporalWindow wa = infra->newWindow(), wb = infra->newWindow();
  const InfraStep sa = infra->step(a, 0, state, wa);
  const InfraStep sb = infra->step(b, 0, state, wb);
  torch::NoGradGuard ng;
  const HlaOutput h = infra->hlaBatch({infra->buildPrompt(a), infra->buildPrompt(b)});
  EXPECT_LT(maxDiff(h.z[0], sa.hla.z[0]), 1e-4);
  EXPECT_LT(maxDiff(h.z[1], sb.hla.z[0]), 1e-4);
  // Padding is never pooled.
  const int64_t tb = sb.prompt.layout.length;
  EXPECT_EQ(h.beta[1].narrow(-1, tb, h.beta.size(-1) - tb).abs().sum().item<double>(), 0.0);
}

TEST(ModelInfra, FinalLayerAblationAndLayerChecks)
{
  auto infra = newInfraModel(test::smallInfraConfig(5, {4}), "", 9);
  infra->buildPlan(nn::ComputeOptions());
  nn::RunState state = infra->plan().newState();
  TemporalWindow w = infra->newWindow();
  const InfraStep st = infra->step(test::scene(2, 1, fusion::kFusedFeatureDim, true, 81), 0, state, w);
  EXPECT_NEAR(st.hla.alpha.sum().item<double>(), 1.0, 1e-6);
  EXPECT_EQ(st.hla.alpha.numel(), 1);
  EXPECT_THROW(test::smallInfraConfig(5, {2, 5}), Error);  // tap 5 of 5 layers
  EXPECT_EQ(defaultLayerSet(12), (std::vector<int64_t>{0, 2, 3, 5, 6, 7, 9, 10}));
  EXPECT_EQ(defaultLayerSet(28).size(), 8u);
  EXPECT_EQ(defaultLayerSet(28).back(), 26);
  EXPECT_EQ(defaultLayerSet(4), (std::vector<int64_t>{0, 1, 2}));
}

TEST(ModelInfra, AdviceContinuesThePromptCache)
{
  auto infra = newInfraModel(test::smallInfraConfig(), "", 10);
  infra->buildPlan(nn::ComputeOptions());
  nn::RunState state = infra->plan().newState();
  TemporalWindow w = infra->newWindow();
  const InfraStep st = infra->step(test::scene(3, 1, fusion::kFusedFeatureDim, true, 91), 0, state, w);
  nn::GenerationOptions go;
  go.max_new_tokens = 5;
  go.stop_tokens = {-1};  // never stops: the full budget is generated
  const InfraAdviceOutput adv = infra->advise(st, state, go);
  ASSERT_EQ(adv.tokens.size(), 5u);
  EXPECT_EQ(state.cache.length(), st.prompt.layout.length + 4);
  // Greedy decoding by full recompute on the differentiable backbone gives the same tokens.
  torch::NoGradGuard ng;
  std::vector<nn::Segment> segs = infra->segments(st.prompt);
  std::vector<int64_t> generated;
  for (int i = 0; i < 5; ++i)
  {
    const torch::Tensor logits = infra->weights().forward(segs).logits.reshape({-1});
    const int64_t next = logits.narrow(0, 0, infra->tokenizer().vocabSize()).argmax().item<int64_t>();
    generated.push_back(next);
    segs.push_back(nn::Segment::fromTokens({next}));
  }
  EXPECT_EQ(adv.tokens, generated);
  // A random model writes no valid advice: the parser says why.
  EXPECT_FALSE(adv.parsed.ok);
  EXPECT_FALSE(adv.parsed.error.empty());
  // Advice needs the step's cache.
  state.reset();
  EXPECT_THROW(infra->advise(st, state, go), Error);
}

}  // namespace
}  // namespace model
}  // namespace dh_vlm
