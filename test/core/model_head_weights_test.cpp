// Head checkpoint (one safetensors file of every head): exact round trip, each load rejection,
// parameter groups; and the model fingerprint: changed by every HLA / G weight, the layer set
// and the config, by nothing else.
#include <gtest/gtest.h>

#include <set>

#include "dh_vlm/model/activation_head.h"
#include "dh_vlm/model/fingerprint.h"
#include "dh_vlm/model/hla.h"
#include "dh_vlm/model/idle.h"
#include "dh_vlm/model/planner_head.h"
#include "dh_vlm/model/query_projector.h"
#include "dh_vlm/model/temporal_aggregator.h"
#include "dh_vlm/nn/safetensors.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
// Every head of both roles in one registry, as small as the shapes allow.
struct AllHeads
{
  HeadWeights w;
  QueryProjector agents, lanes;
  Hla hla;
  TemporalAggregator temporal;
  Idle idle;
  PlannerHead planner;
  ActivationHead activation;
  explicit AllHeads(std::vector<int64_t> layers = {1, 2, 4}, int64_t window = 5)
      : agents(QueryProjectorConfig{6, 0, 8}, w, "agent_projector"),
        lanes(QueryProjectorConfig{4, 0, 8}, w, "lane_projector"),
        hla(HlaConfig{LatentKind::kHla, 0, 8, layers, 1}, w),
        temporal(TemporalConfig{8, window, 10}, w),
        idle(IdleConfig{IntegrationKind::kIdle, 8, 8, 2, 0}, w),
        planner(PlannerConfig{8, 0, 10}, w),
        activation(activationConfig(), w)
  {
  }
  static ActivationConfig activationConfig()
  {
    ActivationConfig c;
    c.hidden = 8;
    c.size_x_m = c.size_y_m = 16;
    c.channels = 2;
    return c;
  }
};

// Every weight to seeded random values (including the ones whose init is zero).
void randomise(HeadWeights& w, uint64_t seed)
{
  for (const auto& spec : w.specs())
    model_test::fillNormal(w.at(spec.name), seed++, 0.3);
}

dh_vlm::nn::ModelConfig llmConfig()
{
  dh_vlm::nn::ModelConfig c;
  c.hidden_size = 8;
  c.num_hidden_layers = 6;
  c.num_attention_heads = 2;
  c.num_key_value_heads = 1;
  c.intermediate_size = 16;
  c.vocab_size = 64;
  return c;
}
}  // namespace

TEST(ModelHeadWeights, DeclaresEveryWeightOnceWithItsShape)
{
  AllHeads a;
  std::set<std::string> names;
  for (const auto& spec : a.w.specs())
  {
    EXPECT_TRUE(names.insert(spec.name).second) << spec.name;
    EXPECT_EQ(a.w.at(spec.name).sizes().vec(), spec.shape) << spec.name;
    EXPECT_EQ(a.w.at(spec.name).scalar_type(), torch::kFloat32);
  }
  EXPECT_EQ(a.w.at("hla.layer_logits").sizes(), (std::vector<int64_t>{3}));
  EXPECT_EQ(a.w.at("idle.adapter.fc1.weight").sizes(), (std::vector<int64_t>{8, 8}));
  EXPECT_NE(errorOf([&] { a.w.declare("hla.queries", {1, 8}); }).find("declared twice"), std::string::npos);
  // Freshly declared weights of one shape are not copies of each other, and are reproducible.
  EXPECT_FALSE(torch::equal(a.w.at("idle.attn.q.weight"), a.w.at("idle.attn.k.weight")));
  AllHeads again;
  EXPECT_TRUE(torch::equal(a.w.at("idle.attn.q.weight"), again.w.at("idle.attn.q.weight")));
  EXPECT_NE(errorOf([&] { a.w.at("hla.query"); }).find("hla.query"), std::string::npos);
  EXPECT_NE(errorOf([&] { a.w.declare("x", {2, 0}); }).find("non-positive"), std::string::npos);
  // Parameter counts: the sum of the shapes' products.
  int64_t n = 0;
  for (const auto& spec : a.w.specs())
  {
    int64_t p = 1;
    for (int64_t d : spec.shape)
      p *= d;
    n += p;
  }
  EXPECT_EQ(a.w.parameterCount(), n);
  EXPECT_EQ(a.w.parameterCount("hla\\..*"), 8 + 3);
}

TEST(ModelHeadWeights, SeededInitIsReproducible)
{
  AllHeads a, b;
  a.w.initRandom(5);
  b.w.initRandom(5);
  for (const auto& spec : a.w.specs())
    EXPECT_TRUE(torch::equal(a.w.at(spec.name), b.w.at(spec.name))) << spec.name;
  b.w.initRandom(6);
  EXPECT_FALSE(torch::equal(a.w.at("planner.fc1.weight"), b.w.at("planner.fc1.weight")));
  EXPECT_TRUE(torch::equal(b.w.at("planner.norm.weight"), torch::ones({8})));
  EXPECT_EQ(b.w.at("hla.queries").abs().sum().item<float>(), 0.0f);
}

TEST(ModelHeadWeights, CheckpointRoundTripIsExact)
{
  const auto dir = model_test::tempDir("heads_rt");
  const std::string path = (dir / "heads.safetensors").string();
  AllHeads a;
  randomise(a.w, 1);
  a.w.save(path, {{"role", "ego"}});
  AllHeads b;
  const auto meta = b.w.load(path);
  EXPECT_EQ(meta.at("role"), "ego");
  for (const auto& spec : a.w.specs())
    EXPECT_TRUE(torch::equal(a.w.at(spec.name), b.w.at(spec.name))) << spec.name;
  // The heads' own handles see the loaded values (loading copies in place).
  const torch::Tensor state = model_test::randn({2, 8}, 2);
  EXPECT_TRUE(torch::equal(a.planner.forward(state).waypoints, b.planner.forward(state).waypoints));
  const torch::Tensor taps = model_test::randn({1, 3, 5, 8}, 3);
  EXPECT_TRUE(torch::equal(a.hla.forward(taps, {}).z, b.hla.forward(taps, {}).z));
  // And a trainable flag survives loading.
  b.w.setTrainable("planner\\..*", true);
  b.w.load(path);
  EXPECT_TRUE(b.w.at("planner.fc1.weight").requires_grad());
  std::filesystem::remove_all(dir);
}

TEST(ModelHeadWeights, LoadRejectsMissingWrongShapeAndUnexpectedTensors)
{
  const auto dir = model_test::tempDir("heads_bad");
  AllHeads a;
  randomise(a.w, 1);
  AllHeads b;
  randomise(b.w, 50);
  const torch::Tensor before = b.w.at("agent_projector.fc1.weight").clone();
  auto tensors = a.w.tensors();

  auto missing = tensors;
  missing.erase("temporal.age_bias");
  dh_vlm::nn::saveSafetensors((dir / "missing.safetensors").string(), missing);
  std::string e = errorOf([&] { b.w.load((dir / "missing.safetensors").string()); });
  EXPECT_NE(e.find("temporal.age_bias"), std::string::npos) << e;
  EXPECT_NE(e.find("missing"), std::string::npos) << e;
  EXPECT_NE(e.find("missing.safetensors"), std::string::npos) << e;

  AllHeads other_layers({1, 2});  // |S| = 2: hla.layer_logits [2]
  other_layers.w.save((dir / "shape.safetensors").string());
  e = errorOf([&] { b.w.load((dir / "shape.safetensors").string()); });
  EXPECT_NE(e.find("hla.layer_logits"), std::string::npos) << e;
  EXPECT_NE(e.find("[2]"), std::string::npos) << e;
  EXPECT_NE(e.find("[3]"), std::string::npos) << e;

  auto extra = tensors;
  extra.emplace("planner.extra", torch::zeros({2}));
  dh_vlm::nn::saveSafetensors((dir / "extra.safetensors").string(), extra);
  e = errorOf([&] { b.w.load((dir / "extra.safetensors").string()); });
  EXPECT_NE(e.find("planner.extra"), std::string::npos) << e;
  EXPECT_NE(e.find("unexpected"), std::string::npos) << e;

  e = errorOf([&] { b.w.load((dir / "absent.safetensors").string()); });
  EXPECT_NE(e.find("absent.safetensors"), std::string::npos) << e;

  // None of the failed loads changed anything.
  EXPECT_TRUE(torch::equal(b.w.at("agent_projector.fc1.weight"), before));
  std::filesystem::remove_all(dir);
}

TEST(ModelHeadWeights, ParameterGroupsFreezeAndUnfreeze)
{
  AllHeads a;
  const int64_t stage3 = a.w.setTrainable("(hla|temporal|idle)\\..*", true);
  EXPECT_EQ(stage3, 2 + 2 + 4 + 5 + 8);  // HLA 2, G 2, IDLE: vehicle MLP 4, adapter 5, attention 8
  EXPECT_EQ(static_cast<int64_t>(a.w.trainableParameters().size()), stage3);
  for (const auto& t : a.w.trainableParameters())
    EXPECT_TRUE(t.requires_grad());
  EXPECT_FALSE(a.w.at("planner.fc1.weight").requires_grad());
  a.w.setTrainable(".*", false);
  EXPECT_TRUE(a.w.trainableParameters().empty());
  EXPECT_NE(errorOf([&] { a.w.named("(("); }).find("invalid regular expression"), std::string::npos);
}

TEST(ModelFingerprint, ChangesWithHlaAndTemporalWeightsLayersAndConfigOnly)
{
  const auto llm = llmConfig();
  AllHeads a;
  randomise(a.w, 1);
  const std::string base = modelFingerprint(llm, a.hla, a.temporal);
  EXPECT_EQ(base.size(), 64u);
  EXPECT_EQ(base.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_EQ(modelFingerprint(llm, a.hla, a.temporal), base);  // deterministic

  // Any single HLA / G value changes it.
  for (const std::string name : {"hla.queries", "hla.layer_logits", "temporal.content_query", "temporal.age_bias"})
  {
    torch::Tensor t = a.w.at(name);
    const int64_t last = t.numel() - 1;
    const float old = t.view(-1)[last].item<float>();
    t.view(-1)[last] = std::nextafter(old, 1e9f);  // one ulp
    EXPECT_NE(modelFingerprint(llm, a.hla, a.temporal), base) << name;
    t.view(-1)[last] = old;
  }
  EXPECT_EQ(modelFingerprint(llm, a.hla, a.temporal), base);

  // The other heads' weights, the model's name and weights path do not.
  for (const auto& spec : a.w.specs())
    if (spec.name.rfind("hla.", 0) != 0 && spec.name.rfind("temporal.", 0) != 0)
      model_test::fillNormal(a.w.at(spec.name), 999, 1.0);
  auto renamed = llm;
  renamed.name = "other";
  renamed.weights = "/elsewhere";
  EXPECT_EQ(modelFingerprint(renamed, a.hla, a.temporal), base);

  // The layer set (same weights otherwise), G's window, the LLM config and extras do.
  AllHeads shifted({1, 3, 4});
  for (const std::string name : {"hla.queries", "hla.layer_logits", "temporal.content_query", "temporal.age_bias"})
    shifted.w.at(name).copy_(a.w.at(name));
  EXPECT_NE(modelFingerprint(llm, shifted.hla, shifted.temporal), base);
  AllHeads window4({1, 2, 4}, 4);
  for (const std::string name : {"hla.queries", "hla.layer_logits", "temporal.content_query", "temporal.age_bias"})
    window4.w.at(name).copy_(a.w.at(name));
  EXPECT_NE(modelFingerprint(llm, window4.hla, window4.temporal), base);
  auto deeper = llm;
  deeper.num_hidden_layers = 7;
  EXPECT_NE(modelFingerprint(deeper, a.hla, a.temporal), base);
  auto theta = llm;
  theta.rope_theta = 1000000.0;
  EXPECT_NE(modelFingerprint(theta, a.hla, a.temporal), base);
  EXPECT_NE(modelFingerprint(llm, a.hla, a.temporal, {{"prompt_layout", "v2"}}), base);

  // A checkpoint round trip keeps it.
  const auto dir = model_test::tempDir("fingerprint");
  a.w.save((dir / "h.safetensors").string());
  AllHeads b;
  b.w.load((dir / "h.safetensors").string());
  EXPECT_EQ(modelFingerprint(llm, b.hla, b.temporal), base);
  std::filesystem::remove_all(dir);
}

TEST(ModelFingerprint, BuilderFramesItems)
{
  // "ab" + "c" and "a" + "bc" must differ (items are length-framed).
  FingerprintBuilder x, y;
  x.addText("k", "ab");
  x.addText("k", "c");
  y.addText("k", "a");
  y.addText("k", "bc");
  EXPECT_NE(x.hex(), y.hex());
  EXPECT_NE(errorOf([&] { x.addInt("n", 1); }).find("after hex"), std::string::npos);
}
