// Qwen2Weights / Qwen2Plan / RunState behaviour on a seeded tiny random model: KV-cache
// decoding equals one full forward, prefix reuse equals recompute, embedding injection equals
// token input, taps equal the residual stream, padded batches equal single rows, save/load
// round trips, weight errors, training under autograd with frozen groups, generation, the
// plan against the plain reference forward, every packed path against the row-major one,
// and concurrent forwards on one plan against serial ones.
#include <gtest/gtest.h>

#include <filesystem>
#include <thread>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/generation.h"
#include "dh_vlm/nn/ops.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/nn/safetensors.h"
#include <torch/optim.h>

using namespace dh_vlm::nn;
namespace fs = std::filesystem;

namespace
{
ModelConfig tinyConfig(int64_t layers = 3, bool tied = true)
{
  ModelConfig c;
  c.hidden_size = 64;
  c.num_hidden_layers = layers;
  c.num_attention_heads = 4;
  c.num_key_value_heads = 2;
  c.intermediate_size = 96;
  c.vocab_size = 300;
  c.rope_theta = 1e6;
  c.tie_word_embeddings = tied;
  return c;
}

Qwen2Weights tinyWeights(int64_t layers = 3, bool tied = true)
{
  Qwen2Weights w(tinyConfig(layers, tied));
  w.initRandom(7, 0.08, 0.1);
  return w;
}

// The plan of tinyWeights with the default options (the kernel rule of this CPU).
std::shared_ptr<const Qwen2Plan> tinyModel(int64_t layers = 3, bool tied = true)
{
  return std::make_shared<const Qwen2Plan>(tinyWeights(layers, tied), ComputeOptions());
}

double maxDiff(const torch::Tensor& a, const torch::Tensor& b)
{
  return (a - b).abs().max().item<double>();
}

const std::vector<int64_t> kTokens = {5, 17, 200, 3, 99, 42, 7, 7, 250, 1, 64, 128};

fs::path tempDir(const std::string& name)
{
  const fs::path p = fs::temp_directory_path() / ("dh_vlm_nn_model_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

std::string errorOf(const std::function<void()>& f)
{
  try
  {
    f();
  }
  catch (const dh_vlm::Error& e)
  {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(NnModel, IncrementalDecodingEqualsFullForward)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  ForwardOptions all;
  all.logits = LogitsMode::All;
  const auto full = m->forward({Segment::fromTokens(kTokens)}, all);
  RunState state = m->newState();
  const std::vector<int64_t> prompt(kTokens.begin(), kTokens.begin() + 5);
  auto out = m->forward({Segment::fromTokens(prompt)}, state, all);
  double diff = maxDiff(out.logits[0], full.logits[0].narrow(0, 0, 5));
  for (size_t i = 5; i < kTokens.size(); ++i)
  {
    out = m->forward({Segment::fromTokens({kTokens[i]})}, state, all);
    diff = std::max(diff, maxDiff(out.logits[0][0], full.logits[0][static_cast<int64_t>(i)]));
  }
  EXPECT_EQ(state.cache.length(), static_cast<int64_t>(kTokens.size()));
  std::cout << "[ cache ] incremental vs full forward, max |diff| of logits " << diff << "\n";
  EXPECT_LT(diff, 1e-4);
}

TEST(NnModel, PrefixReuseEqualsRecompute)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  torch::manual_seed(11);
  const torch::Tensor perception = torch::randn({3, 64});
  const torch::Tensor latent = torch::randn({1, 64});
  const std::vector<Segment> prefix = {Segment::fromTokens({4, 8, 15}), Segment::fromEmbeddings(perception),
                                       Segment::fromTokens({16, 23})};
  const std::vector<Segment> second = {Segment::fromEmbeddings(latent), Segment::fromTokens({42, 43, 44, 45})};
  ForwardOptions fo;
  fo.logits = LogitsMode::All;
  fo.taps = {1};
  std::vector<Segment> whole = prefix;
  whole.insert(whole.end(), second.begin(), second.end());
  const auto ref = m->forward(whole, fo);

  RunState state = m->newState();
  m->forward(prefix, state, fo);  // pass 1
  ASSERT_EQ(state.cache.length(), 8);
  // Two second passes from the same prefix: one on a copy, one after truncating.
  RunState copy = m->newState();
  copy.cache = state.cache.copy();
  const auto p2 = m->forward(second, copy, fo);
  m->forward({Segment::fromTokens({9, 9, 9})}, state, fo);  // something else first
  state.cache.truncate(8);
  const auto p3 = m->forward(second, state, fo);
  const double d2 = maxDiff(p2.logits[0], ref.logits[0].narrow(0, 8, 5));
  const double d3 = maxDiff(p3.logits[0], ref.logits[0].narrow(0, 8, 5));
  const double dt = maxDiff(p2.taps.at(1)[0], ref.taps.at(1)[0].narrow(0, 8, 5));
  std::cout << "[ prefix ] reuse vs recompute, max |diff| logits " << d2 << " / after truncate " << d3 << ", tap " << dt
            << "\n";
  EXPECT_LT(d2, 1e-4);
  EXPECT_LT(d3, 1e-4);
  EXPECT_LT(dt, 1e-4);
  EXPECT_EQ(copy.cache.length(), 13);
  EXPECT_THROW(state.cache.truncate(99), dh_vlm::Error);
}

TEST(NnModel, InjectedEmbeddingEqualsToken)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  const torch::Tensor e = m->embed(torch::tensor({200}, torch::kInt64));
  const auto a = m->forward({Segment::fromTokens({5, 17, 200, 3})});
  const auto b = m->forward({Segment::fromTokens({5, 17}), Segment::fromEmbeddings(e), Segment::fromTokens({3})});
  EXPECT_LT(maxDiff(a.logits, b.logits), 1e-6);
  EXPECT_LT(maxDiff(a.hidden, b.hidden), 1e-6);
}

TEST(NnModel, ExplicitPositionsShiftInvariance)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  ForwardOptions all;
  all.logits = LogitsMode::All;
  const auto a = m->forward({Segment::fromTokens({5, 17, 200, 3})}, all);
  // Default positions are 0..3: stating them changes nothing; a common shift changes only
  // rounding (RoPE attention depends on relative positions).
  const auto b = m->forward({Segment::fromTokens({5, 17}, {0, 1}), Segment::fromTokens({200, 3}, {2, 3})}, all);
  const auto c = m->forward({Segment::fromTokens({5, 17, 200, 3}, {100, 101, 102, 103})}, all);
  const auto d = m->forward({Segment::fromTokens({5, 17, 200, 3}, {0, 1, 2, 5})}, all);
  EXPECT_LT(maxDiff(a.logits, b.logits), 1e-6);
  EXPECT_LT(maxDiff(a.logits, c.logits), 1e-3);
  EXPECT_GT(maxDiff(a.logits[0][3], d.logits[0][3]), 1e-3);  // a gap does change the last token
}

TEST(NnModel, TapsEqualResidualStreamOfTruncatedModel)
{
  torch::NoGradGuard ng;
  const Qwen2Weights w = tinyWeights(3);
  auto m = std::make_shared<const Qwen2Plan>(w, ComputeOptions());
  ForwardOptions fo;
  fo.taps = {0, 1, 2};
  fo.logits = LogitsMode::None;
  const auto out = m->forward({Segment::fromTokens(kTokens)}, fo);
  EXPECT_FALSE(out.logits.defined());
  const torch::Tensor norm_w = w.named("model\\.norm\\.weight").at(0).second;
  // Last tap, normed, is the final hidden state.
  EXPECT_LT(maxDiff(rmsNorm(out.taps.at(2), norm_w, 1e-6), out.hidden), 1e-6);
  // Tap after layer i = final stream of the same weights cut to i + 1 layers.
  for (int64_t keep : {1, 2})
  {
    Qwen2Weights cut_w(tinyConfig(keep));
    for (auto& [name, t] : cut_w.named(".*"))
      t.detach().copy_(w.named(name.c_str()).at(0).second);  // HF names are literal regexes here (dots match)
    const Qwen2Plan cut(cut_w, ComputeOptions());
    ForwardOptions plain;
    plain.logits = LogitsMode::None;
    const auto r = cut.forward({Segment::fromTokens(kTokens)}, plain);
    EXPECT_LT(maxDiff(rmsNorm(out.taps.at(keep - 1), norm_w, 1e-6), r.hidden), 1e-6) << keep;
  }
}

TEST(NnModel, PaddedBatchEqualsSingleRows)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  ForwardOptions all;
  all.logits = LogitsMode::All;
  const std::vector<int64_t> a = {5, 17, 200, 3, 99}, b = {42, 7, 250};
  const auto ra = m->forward({Segment::fromTokens(a)}, all);
  const auto rb = m->forward({Segment::fromTokens(b)}, all);
  // Row 0 full; row 1 right-padded with token 0 at masked positions.
  const torch::Tensor ids = torch::tensor({5, 17, 200, 3, 99, 42, 7, 250, 0, 0}, torch::kInt64).view({2, 5});
  const torch::Tensor valid = torch::tensor({1, 1, 1, 1, 1, 1, 1, 1, 0, 0}).to(torch::kBool).view({2, 5});
  const torch::Tensor pos = torch::arange(5, torch::kInt64).repeat({2, 1});
  RunState two = m->newState(2);
  const auto batch = m->forwardEmbeddings(m->embed(ids), pos, valid, two, all);
  EXPECT_LT(maxDiff(batch.logits[0], ra.logits[0]), 1e-5);
  EXPECT_LT(maxDiff(batch.logits[1].narrow(0, 0, 3), rb.logits[0]), 1e-5);
  // Left padding with positions starting at the first real token.
  const torch::Tensor lids = torch::tensor({0, 0, 42, 7, 250}, torch::kInt64).view({1, 5});
  const torch::Tensor lvalid = torch::tensor({0, 0, 1, 1, 1}).to(torch::kBool).view({1, 5});
  const torch::Tensor lpos = torch::tensor({0, 0, 0, 1, 2}, torch::kInt64).view({1, 5});
  RunState one = m->newState();
  const auto left = m->forwardEmbeddings(m->embed(lids), lpos, lvalid, one, all);
  EXPECT_LT(maxDiff(left.logits[0].narrow(0, 2, 3), rb.logits[0]), 1e-5);
  EXPECT_TRUE(torch::isfinite(left.logits).all().item<bool>());
}

TEST(NnModel, SaveLoadRoundTripTiedUntiedSharded)
{
  torch::NoGradGuard ng;
  for (bool tied : {true, false})
  {
    const Qwen2Weights w = tinyWeights(2, tied);
    auto m = std::make_shared<const Qwen2Plan>(w, ComputeOptions());
    const fs::path dir = tempDir(tied ? "tied" : "untied");
    w.save(dir.string(), tied ? (4ull << 30) : 60000);  // untied: sharded folder
    EXPECT_EQ(fs::exists(dir / "model.safetensors.index.json"), !tied);
    auto r = Qwen2Plan::fromPretrained(dir.string(), ComputeOptions());
    EXPECT_EQ(r->config().tie_word_embeddings, tied);
    const auto a = m->forward({Segment::fromTokens(kTokens)});
    const auto b = r->forward({Segment::fromTokens(kTokens)});
    EXPECT_TRUE(torch::equal(a.logits, b.logits)) << tied;
    EXPECT_EQ(SafetensorsReader(dir.string()).contains("lm_head.weight"), !tied);
    fs::remove_all(dir);
  }
}

TEST(NnModel, CheckpointDtypeIsTheStoredOne)
{
  // Saved from f32 and from bf16 storage, read from the header; a folder without weights
  // names the folder.
  torch::NoGradGuard ng;
  for (torch::ScalarType type : {torch::kFloat32, torch::kBFloat16})
  {
    Qwen2Weights m(tinyConfig(), type);
    m.initRandom(3);
    const fs::path dir = tempDir("dtype_" + dtypeName(type));
    m.save(dir.string());
    EXPECT_EQ(Qwen2Weights::checkpointDtype(dir.string()), type);
    fs::remove(dir / "model.safetensors");
    try
    {
      Qwen2Weights::checkpointDtype(dir.string());
      ADD_FAILURE() << "no error without weights";
    }
    catch (const std::exception& e)
    {
      EXPECT_NE(std::string(e.what()).find(dir.string()), std::string::npos) << e.what();
    }
    fs::remove_all(dir);
  }
}

TEST(NnModel, WeightErrorsNameTensorAndShapes)
{
  torch::NoGradGuard ng;
  const Qwen2Weights m = tinyWeights(1);
  const fs::path dir = tempDir("errors");
  fs::create_directories(dir);
  std::map<std::string, torch::Tensor> w;
  for (auto& [name, t] : m.named(".*"))
    w[name] = t.detach();
  auto load = [&](const std::map<std::string, torch::Tensor>& tensors)
  {
    saveSafetensors((dir / "model.safetensors").string(), tensors);
    return errorOf([&] { Qwen2Weights(tinyConfig(1)).load(dir.string()); });
  };
  auto missing = w;
  missing.erase("model.layers.0.mlp.up_proj.weight");
  const std::string e1 = load(missing);
  EXPECT_NE(e1.find("model.layers.0.mlp.up_proj.weight: missing tensor (expected shape [96, 64])"), std::string::npos)
      << e1;
  auto extra = w;
  extra["model.layers.0.self_attn.o_proj.bias"] = torch::zeros({64});
  const std::string e2 = load(extra);
  EXPECT_NE(e2.find("model.layers.0.self_attn.o_proj.bias: unexpected tensor of shape [64]"), std::string::npos) << e2;
  EXPECT_NE(e2.find("model.safetensors"), std::string::npos) << e2;
  auto shape = w;
  shape["model.layers.0.self_attn.k_proj.weight"] = torch::zeros({64, 64});
  const std::string e3 = load(shape);
  EXPECT_NE(e3.find("model.layers.0.self_attn.k_proj.weight: shape [64, 64] in file, expected [32, 64]"),
            std::string::npos)
      << e3;
  // A tied model accepts a stored lm_head.weight (HF writes one at times).
  auto with_head = w;
  with_head["lm_head.weight"] = w["model.embed_tokens.weight"];
  EXPECT_EQ(load(with_head), "");
  fs::remove_all(dir);
}

TEST(NnModel, InputErrors)
{
  torch::NoGradGuard ng;
  auto m = tinyModel(1);
  EXPECT_NE(errorOf(
                [&] {
                  m->forward({Segment::fromTokens({1, 300})});
                })
                .find("tokens: token id 300 outside"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  m->forward({Segment::fromEmbeddings(torch::zeros({2, 63}))});
                })
                .find("segments[0]: embeddings must be [n, 64], got [2, 63]"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  m->forward({Segment::fromTokens({1, 2}, {0})});
                })
                .find("segments[0].positions"),
            std::string::npos);
  ForwardOptions fo;
  fo.taps = {1};
  EXPECT_NE(errorOf([&] { m->forward({Segment::fromTokens({1})}, fo); }).find("taps: layer 1 outside [0, 1)"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { m->forward({}); }).find("no input tokens"), std::string::npos);
  EXPECT_NE(errorOf([&] { tinyWeights(1).named("(("); }).find("invalid regular expression"), std::string::npos);
  RunState batch_two = m->newState(2);
  EXPECT_NE(errorOf([&] { m->forward({Segment::fromTokens({1})}, batch_two); }).find("state made for batch 2"),
            std::string::npos);
}

TEST(NnModel, TrainingWithFrozenGroupsAndPadding)
{
  Qwen2Weights w = tinyWeights(2);
  Qwen2Weights* m = &w;
  EXPECT_GT(m->setTrainable(".*", false), 0);
  const int64_t n = m->setTrainable("model\\.layers\\.1\\..*", true);
  EXPECT_EQ(n, 12);  // q/k/v weights and biases, o, gate, up, down, two norms
  const auto params = m->trainableParameters();
  EXPECT_EQ(static_cast<int64_t>(params.size()), n);
  const torch::Tensor frozen_before = m->named("model\\.layers\\.0\\.mlp\\.up_proj\\.weight")[0].second.clone();
  const torch::Tensor trained_before = m->named("model\\.layers\\.1\\.mlp\\.up_proj\\.weight")[0].second.clone();

  // Two sequences (the second right-padded), next-token targets.
  const torch::Tensor ids = torch::tensor({5, 17, 200, 3, 99, 42, 7, 250, 0, 0}, torch::kInt64).view({2, 5});
  const torch::Tensor valid = torch::tensor({1, 1, 1, 1, 1, 1, 1, 1, 0, 0}).to(torch::kBool).view({2, 5});
  const torch::Tensor pos = torch::arange(5, torch::kInt64).repeat({2, 1});
  const torch::Tensor inputs = ids.narrow(1, 0, 4), targets = ids.narrow(1, 1, 4);
  const torch::Tensor target_valid = valid.narrow(1, 1, 4);
  torch::optim::Adam opt(params, torch::optim::AdamOptions(1e-2));
  ForwardOptions all;
  all.logits = LogitsMode::All;
  double first = 0.0, last = 0.0;
  for (int step = 0; step < 30; ++step)
  {
    opt.zero_grad();
    const auto out = m->forward(m->embed(inputs), pos.narrow(1, 0, 4), valid.narrow(1, 0, 4), all);
    const torch::Tensor loss = causalLmLoss(out.logits, targets, target_valid);
    loss.backward();
    opt.step();
    if (step == 0)
      first = loss.item<double>();
    last = loss.item<double>();
  }
  std::cout << "[ train ] loss " << first << " -> " << last << " after 30 Adam steps on layer 1 only\n";
  EXPECT_LT(last, 0.5 * first);
  EXPECT_TRUE(torch::equal(m->named("model\\.layers\\.0\\.mlp\\.up_proj\\.weight")[0].second, frozen_before));
  EXPECT_FALSE(torch::equal(m->named("model\\.layers\\.1\\.mlp\\.up_proj\\.weight")[0].second, trained_before));
}

TEST(NnModel, LossMatchesDefinition)
{
  const torch::Tensor logits = torch::tensor({1.0f, 2.0f, 0.5f, 0.0f, -1.0f, 3.0f}).view({1, 2, 3});
  const torch::Tensor targets = torch::tensor({1, 2}, torch::kInt64).view({1, 2});
  auto nll = [](std::vector<double> l, int t)
  {
    double s = 0;
    for (double v : l)
      s += std::exp(v);
    return -(l[t] - std::log(s));
  };
  const double both = 0.5 * (nll({1, 2, 0.5}, 1) + nll({0, -1, 3}, 2));
  EXPECT_NEAR(causalLmLoss(logits, targets, torch::Tensor()).item<double>(), both, 1e-6);
  const torch::Tensor only_first = torch::tensor({true, false}).view({1, 2});
  EXPECT_NEAR(causalLmLoss(logits, targets, only_first).item<double>(), nll({1, 2, 0.5}, 1), 1e-6);
}

TEST(NnModel, GreedyGenerationEqualsArgmaxOfRecompute)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  GenerationOptions g;
  g.max_new_tokens = 6;
  std::vector<int64_t> seen;
  RunState cache = m->newState();
  const auto r = generate(*m, {Segment::fromTokens({5, 17, 200})}, cache, g,
                          [&](int64_t t, int64_t)
                          {
                            seen.push_back(t);
                            return true;
                          });
  std::vector<int64_t> seq = {5, 17, 200}, ref;
  for (int i = 0; i < 6; ++i)
  {
    const int64_t next = m->forward({Segment::fromTokens(seq)}).logits[0][0].argmax().item<int64_t>();
    ref.push_back(next);
    seq.push_back(next);
  }
  EXPECT_EQ(r.tokens, ref);
  EXPECT_EQ(seen, ref);
  EXPECT_FALSE(r.stopped);
  EXPECT_EQ(cache.cache.length(), 3 + 5);

  // Stop token: ends right after emitting it.
  GenerationOptions s = g;
  s.stop_tokens = {ref[2]};
  RunState c2 = m->newState();
  const auto rs = generate(*m, {Segment::fromTokens({5, 17, 200})}, c2, s);
  EXPECT_TRUE(rs.stopped);
  const auto first_stop = std::find(ref.begin(), ref.end(), ref[2]);
  EXPECT_EQ(rs.tokens, std::vector<int64_t>(ref.begin(), first_stop + 1));
  // Callback returning false stops after the first token.
  RunState c3 = m->newState();
  const auto rc = generate(*m, {Segment::fromTokens({5})}, c3, g, [](int64_t, int64_t) { return false; });
  EXPECT_EQ(rc.tokens.size(), 1u);
}

TEST(NnModel, SeededSamplingIsReproducibleAndTopPNarrows)
{
  torch::NoGradGuard ng;
  auto m = tinyModel();
  GenerationOptions g;
  g.max_new_tokens = 8;
  g.temperature = 1.5;
  g.seed = 123;
  auto run = [&](const GenerationOptions& o)
  {
    RunState c = m->newState();
    return generate(*m, {Segment::fromTokens({5, 17})}, c, o).tokens;
  };
  EXPECT_EQ(run(g), run(g));
  GenerationOptions other = g;
  other.seed = 124;
  GenerationOptions greedy = g;
  greedy.temperature = 0.0;
  GenerationOptions nucleus = g;
  nucleus.top_p = 1e-6;  // keeps the single most likely token
  EXPECT_EQ(run(nucleus), run(greedy));
  EXPECT_NE(run(g), run(other));  // 8 draws at T=1.5 over 300 tokens: equal with negligible odds

  // sampleToken against the distribution: with top_p = 0.5 over p = (0.4, 0.3, 0.2, 0.1)
  // only the first two tokens may be drawn (cumulative 0.4 < 0.5, then 0.7).
  auto gen = at::make_generator<at::CPUGeneratorImpl>(5);
  const torch::Tensor logits = torch::log(torch::tensor({0.2f, 0.4f, 0.1f, 0.3f}));
  int counts[4] = {0, 0, 0, 0};
  for (int i = 0; i < 400; ++i)
    ++counts[sampleToken(logits, 1.0, 0.5, gen)];
  EXPECT_EQ(counts[0] + counts[2], 0);
  EXPECT_GT(counts[1], counts[3]);  // 4:3 odds over 400 draws
  EXPECT_GT(counts[3], 100);
}

TEST(NnModel, PlanEqualsReferenceForwardAndIsASnapshot)
{
  // The plan (stacked, kernels by rule) against the plain differentiable forward of the
  // weights it was built from; changing the weights afterwards changes a rebuilt plan only.
  Qwen2Weights w = tinyWeights();
  const Qwen2Plan plan(w, ComputeOptions());
  ForwardOptions all;
  all.logits = LogitsMode::All;
  all.taps = {1};
  const torch::Tensor ids = torch::tensor(kTokens, torch::kInt64).unsqueeze(0);
  const torch::Tensor pos = torch::arange(static_cast<int64_t>(kTokens.size()), torch::kInt64).unsqueeze(0);
  const auto reference = w.forward(w.embed(ids), pos, torch::Tensor(), all);
  EXPECT_TRUE(reference.logits.requires_grad());  // the training path
  const auto inference = plan.forward({Segment::fromTokens(kTokens)}, all);
  EXPECT_LT(maxDiff(reference.logits.detach(), inference.logits), 1e-4);
  EXPECT_LT(maxDiff(reference.taps.at(1).detach(), inference.taps.at(1)), 1e-4);
  {
    torch::NoGradGuard ng;
    w.named("model\\.layers\\.0\\.self_attn\\.k_proj\\.weight")[0].second.mul_(0.5);
  }
  const auto same = plan.forward({Segment::fromTokens(kTokens)}, all);
  EXPECT_TRUE(torch::equal(same.logits, inference.logits));
  const auto rebuilt = Qwen2Plan(w, ComputeOptions()).forward({Segment::fromTokens(kTokens)}, all);
  EXPECT_GT(maxDiff(rebuilt.logits, inference.logits), 1e-4);
}

namespace
{
// Storage and compute dtypes of the packed paths: f32, bf16, and bf16 panels widened for
// fp32 compute.
struct PackedMode
{
  torch::ScalarType storage, compute;
};
std::string modeName(const testing::TestParamInfo<PackedMode>& info)
{
  return dtypeName(info.param.storage) + "_storage_" + dtypeName(info.param.compute) + "_compute";
}

class NnModelPacked : public testing::TestWithParam<PackedMode>
{
protected:
  void SetUp() override
  {
    if (!packedAvailable(GetParam().storage, GetParam().compute))
      GTEST_SKIP() << "packed " << dtypeName(GetParam().storage) << " panels with " << dtypeName(GetParam().compute)
                   << " compute need " << (GetParam().compute == torch::kBFloat16 ? "AVX512-BF16" : "AVX-512F")
                   << ", which this CPU lacks";
  }
  // tinyWeights' plan in this mode with the given packing and team forward.
  std::shared_ptr<const Qwen2Plan> plan(Packing packing, TeamForward team = TeamForward::Auto) const
  {
    ComputeOptions o;
    o.storage = GetParam().storage;
    o.compute = GetParam().compute;
    o.packing = packing;
    o.team_forward = team;
    return std::make_shared<const Qwen2Plan>(tinyWeights(), o);
  }
  // fp32: the same products summed in another order; bf16: such differences can flip a
  // rounding of the GEMM inputs (row-major Linear also rounds its outputs).
  double tolerance() const
  {
    return GetParam().compute == torch::kFloat32 ? 1e-4 : 5e-2;
  }
};
}  // namespace

TEST_P(NnModelPacked, PackedPlanEqualsRowMajorAndLeavesWeightsAlone)
{
  const Qwen2Weights w = tinyWeights();
  std::vector<torch::Tensor> before;
  for (const auto& [name, t] : w.named(".*"))
    before.push_back(t.detach().clone());
  ComputeOptions o;
  o.storage = GetParam().storage;
  o.compute = GetParam().compute;
  const Qwen2Plan packed(w, o);
  o.packing = Packing::Never;
  const Qwen2Plan plain(w, o);
  ASSERT_EQ(packed.packedMatrices(), 4 * 3);
  EXPECT_EQ(plain.packedMatrices(), 0);
  // Building a plan from weights the caller keeps changes none of them.
  const auto after = w.named(".*");
  for (size_t i = 0; i < after.size(); ++i)
    EXPECT_TRUE(torch::equal(after[i].second.detach(), before[i])) << after[i].first;
  ForwardOptions opt;
  opt.taps = {0, 2};
  opt.logits = LogitsMode::All;
  // Prefix reuse through the cache: the first 8 tokens, then the rest.
  const std::vector<int64_t> head(kTokens.begin(), kTokens.begin() + 8), tail(kTokens.begin() + 8, kTokens.end());
  RunState sa = plain.newState(), sb = packed.newState();
  plain.forward({Segment::fromTokens(head)}, sa, opt);
  packed.forward({Segment::fromTokens(head)}, sb, opt);
  const ForwardOutput a = plain.forward({Segment::fromTokens(tail)}, sa, opt);
  const ForwardOutput b = packed.forward({Segment::fromTokens(tail)}, sb, opt);
  EXPECT_LT(maxDiff(a.logits, b.logits), tolerance());
  EXPECT_LT(maxDiff(a.taps.at(2), b.taps.at(2)), tolerance());
}

TEST_P(NnModelPacked, TeamForwardEqualsOpByOp)
{
  // The few-row forward in one thread team (packed weights, batch 1, <= kFewRows tokens)
  // against the op-by-op loop on the same packed weights: a second pass after a cached
  // prefix (embedding + tokens, with taps), one decoded token, and a pass on a fresh state;
  // the same RunState twice (its scratch reused).
  std::vector<std::shared_ptr<const Qwen2Plan>> models;
  for (bool team : {false, true})
  {
    auto m = plan(Packing::Rule, team ? TeamForward::Always : TeamForward::Never);
    EXPECT_EQ(m->runsInTeam(1, 5), team);
    EXPECT_FALSE(m->runsInTeam(2, 5));
    EXPECT_FALSE(m->runsInTeam(1, kFewRows + 1));
    models.push_back(m);
  }
  torch::NoGradGuard ng;
  torch::manual_seed(3);
  const torch::Tensor latent = torch::randn({1, 64});
  ForwardOptions opt;
  opt.taps = {0, 2};
  opt.logits = LogitsMode::All;
  std::vector<ForwardOutput> second, decoded, fresh, again;
  for (auto& m : models)
  {
    RunState state = m->newState();
    m->forward({Segment::fromTokens(kTokens)}, state, opt);
    second.push_back(m->forward({Segment::fromEmbeddings(latent), Segment::fromTokens({3, 9, 27, 81})}, state, opt));
    decoded.push_back(m->forward({Segment::fromTokens({5})}, state, opt));
    EXPECT_EQ(state.cache.length(), static_cast<int64_t>(kTokens.size()) + 6);
    fresh.push_back(m->forward({Segment::fromTokens({1, 2, 3, 4, 5, 6})}, opt));
    state.reset();
    again.push_back(m->forward({Segment::fromTokens({1, 2, 3, 4, 5, 6})}, state, opt));
  }
  for (const auto* pair : {&second, &decoded, &fresh, &again})
  {
    EXPECT_LT(maxDiff((*pair)[0].logits, (*pair)[1].logits), tolerance());
    EXPECT_LT(maxDiff((*pair)[0].hidden, (*pair)[1].hidden), tolerance());
    EXPECT_LT(maxDiff((*pair)[0].taps.at(0), (*pair)[1].taps.at(0)), tolerance());
    EXPECT_LT(maxDiff((*pair)[0].taps.at(2), (*pair)[1].taps.at(2)), tolerance());
  }
  EXPECT_TRUE(torch::equal(fresh[1].logits, again[1].logits));  // reused scratch, same numbers
}

INSTANTIATE_TEST_SUITE_P(Modes, NnModelPacked,
                         testing::Values(PackedMode{torch::kFloat32, torch::kFloat32},
                                         PackedMode{torch::kBFloat16, torch::kBFloat16},
                                         PackedMode{torch::kBFloat16, torch::kFloat32}),
                         modeName);

TEST(NnModel, ConcurrentForwardsOnOnePlanEqualSerial)
{
  // One plan, several threads, each with its own RunState (two nodelets in one manager):
  // pass 1, a second pass after it, and decoded tokens, bit-identical to the same passes run
  // one after another.
  auto m = tinyModel();
  torch::manual_seed(21);
  const torch::Tensor latent = torch::randn({1, 64});
  auto run = [&](int variant)
  {
    torch::NoGradGuard ng;
    std::vector<int64_t> prompt(kTokens.begin(), kTokens.end());
    prompt[0] = 10 + variant;  // a different prompt per thread
    RunState state = m->newState();
    ForwardOptions opt;
    opt.taps = {1};
    opt.logits = LogitsMode::All;
    std::vector<torch::Tensor> out;
    for (int round = 0; round < 5; ++round)
    {
      state.reset();
      out.push_back(m->forward({Segment::fromTokens(prompt)}, state, opt).logits);
      const auto second = m->forward({Segment::fromEmbeddings(latent), Segment::fromTokens({3, 9})}, state, opt);
      out.push_back(second.logits);
      out.push_back(second.taps.at(1));
      out.push_back(m->forward({Segment::fromTokens({7})}, state, opt).logits);
    }
    return out;
  };
  const int kThreads = 4;
  std::vector<std::vector<torch::Tensor>> serial, parallel(kThreads);
  for (int i = 0; i < kThreads; ++i)
    serial.push_back(run(i));
  std::vector<std::thread> threads;
  for (int i = 0; i < kThreads; ++i)
    threads.emplace_back([&, i] { parallel[i] = run(i); });
  for (auto& t : threads)
    t.join();
  for (int i = 0; i < kThreads; ++i)
  {
    ASSERT_EQ(parallel[i].size(), serial[i].size());
    for (size_t j = 0; j < serial[i].size(); ++j)
      EXPECT_TRUE(torch::equal(parallel[i][j], serial[i][j])) << "thread " << i << " output " << j;
  }
  EXPECT_FALSE(torch::equal(serial[0][0], serial[1][0]));  // the threads did different work
}
