// int8 weights on the golden tiny Qwen2 folder (test/data/golden/qwen2-tiny):
//   - the int8 plan computes exactly what the plain reference forward computes on the
//     dequantized weights (so every difference from f32 is the quantization itself), through
//     the panel (prefill), the widening kernel on 5 and on 1 rows (cached passes, decoding);
//   - its error against the f32 plan is within the rounding noise the quantization step
//     predicts, and visibly above zero;
//   - bad weights (non-finite) are errors naming the tensor; int8 is a plan storage only.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/int8_kernels.h"
#include "dh_vlm/nn/qwen2_plan.h"

using namespace dh_vlm::nn;

namespace
{
const std::string kDir = std::string(DH_VLM_TEST_DATA_DIR) + "/golden/qwen2-tiny";
constexpr int64_t kPrefix = 12;

std::vector<int64_t> goldenTokens()
{
  std::ifstream in(kDir + "/index.json");
  nlohmann::json j;
  in >> j;
  return j["tokens"].get<std::vector<int64_t>>();
}

struct Outputs
{
  torch::Tensor logits, hidden;
  std::map<int64_t, torch::Tensor> taps;
};

ForwardOptions allOutputs()
{
  ForwardOptions fo;
  fo.taps = {0, 1, 2, 3};
  fo.logits = LogitsMode::All;
  return fo;
}

// The plan on the tokens fed as a prefix of kPrefix, then chunks of `chunk` tokens through the
// cache (chunk 0: all at once).
Outputs runPlan(const Qwen2Plan& plan, const std::vector<int64_t>& tokens, int64_t chunk)
{
  RunState state = plan.newState();
  std::vector<ForwardOutput> parts;
  if (chunk == 0)
  {
    parts.push_back(plan.forward({Segment::fromTokens(tokens)}, state, allOutputs()));
  }
  else
  {
    parts.push_back(
        plan.forward({Segment::fromTokens({tokens.begin(), tokens.begin() + kPrefix})}, state, allOutputs()));
    for (size_t i = kPrefix; i < tokens.size(); i += static_cast<size_t>(chunk))
    {
      const size_t end = std::min(tokens.size(), i + static_cast<size_t>(chunk));
      parts.push_back(plan.forward({Segment::fromTokens({tokens.begin() + static_cast<std::ptrdiff_t>(i),
                                                         tokens.begin() + static_cast<std::ptrdiff_t>(end)})},
                                   state, allOutputs()));
    }
  }
  Outputs o;
  std::vector<torch::Tensor> logits, hidden;
  std::map<int64_t, std::vector<torch::Tensor>> taps;
  for (const auto& p : parts)
  {
    logits.push_back(p.logits[0]);
    hidden.push_back(p.hidden[0]);
    for (const auto& [l, t] : p.taps)
      taps[l].push_back(t[0]);
  }
  o.logits = torch::cat(logits, 0);
  o.hidden = torch::cat(hidden, 0);
  for (auto& [l, list] : taps)
    o.taps[l] = torch::cat(list, 0);
  return o;
}

double maxAbs(const torch::Tensor& a, const torch::Tensor& b)
{
  return (a - b).abs().max().item<double>();
}
double rms(const torch::Tensor& t)
{
  return t.to(torch::kFloat64).pow(2).mean().sqrt().item<double>();
}

ComputeOptions int8Options()
{
  ComputeOptions o;
  o.storage = torch::kInt8;
  return o;
}
}  // namespace

TEST(NnInt8Golden, PlanEqualsReferenceForwardOnDequantizedWeights)
{
  torch::NoGradGuard no_grad;
  const std::vector<int64_t> tokens = goldenTokens();
  // Every matrix (the tied embedding included) replaced by its dequantized int8 form.
  Qwen2Weights dequantized = Qwen2Weights::fromPretrained(kDir);
  for (auto& [name, t] : dequantized.named(".*"))
    if (t.dim() == 2)
      t.copy_(dequantizeRows(quantizeRows(t, name)));
  const ForwardOutput ref = dequantized.forward({Segment::fromTokens(tokens)}, allOutputs());
  const auto plan = Qwen2Plan::fromPretrained(kDir, int8Options());
  ASSERT_EQ(plan->storage(), torch::kInt8);
  ASSERT_EQ(plan->packedMatrices(), 0);
  // 0: 40 rows (panel GEMM); 5: cached passes of 5 rows (widening kernel); 1: decoding.
  for (const int64_t chunk : {0, 5, 1})
  {
    const Outputs out = runPlan(*plan, tokens, chunk);
    // The bound every fp32 path of the engine meets against llama.cpp (nn_golden_test.cpp).
    for (int64_t l = 0; l < 4; ++l)
      EXPECT_LT(maxAbs(out.taps.at(l), ref.taps.at(l)[0]), 1e-3) << "chunk " << chunk << " layer " << l;
    EXPECT_LT(maxAbs(out.hidden, ref.hidden[0]), 1e-3) << "chunk " << chunk;
    EXPECT_LT(maxAbs(out.logits, ref.logits[0]), 1e-3) << "chunk " << chunk;
  }
}

TEST(NnInt8Golden, ErrorAgainstF32IsWithinTheQuantizationNoise)
{
  torch::NoGradGuard no_grad;
  const std::vector<int64_t> tokens = goldenTokens();
  // The predicted noise: rounding W to a step s makes an error uniform in [-s/2, s/2] per
  // weight (variance s^2 / 12), so one output of a row r of a matrix has a relative error of
  // variance (s_r^2 / 12) / mean_j(W_rj^2) for inputs unrelated to the errors. Matrices in a
  // chain add their (independent) errors in quadrature: eps^2 = sum over matrices of the mean
  // relative variance of their rows, the tied embedding counted twice (lookup and head).
  const Qwen2Weights w = Qwen2Weights::fromPretrained(kDir);
  double eps2 = 0.0;
  for (const auto& [name, t] : w.named(".*"))
    if (t.dim() == 2)
    {
      const Int8Matrix q = quantizeRows(t, name);
      const torch::Tensor var = q.scale.to(torch::kFloat64).pow(2) / 12.0;
      const torch::Tensor power = t.to(torch::kFloat64).pow(2).mean(1);
      eps2 += (var / power).mean().item<double>() * (name == "model.embed_tokens.weight" ? 2.0 : 1.0);
    }
  const double eps = std::sqrt(eps2);

  const Outputs f32 = runPlan(*Qwen2Plan::fromPretrained(kDir, ComputeOptions()), tokens, 0);
  const auto int8_plan = Qwen2Plan::fromPretrained(kDir, int8Options());
  for (const int64_t chunk : {0, 1})
  {
    const Outputs q = runPlan(*int8_plan, tokens, chunk);
    const double rel_logits = rms(q.logits - f32.logits) / rms(f32.logits);
    const double rel_hidden = rms(q.hidden - f32.hidden) / rms(f32.hidden);
    const double max_logits = maxAbs(q.logits, f32.logits) / rms(f32.logits);
    const double max_hidden = maxAbs(q.hidden, f32.hidden) / rms(f32.hidden);
    const double top1 = q.logits.argmax(-1).eq(f32.logits.argmax(-1)).to(torch::kFloat64).mean().item<double>();
    std::cout << "[ int8 ] chunk " << chunk << ": predicted relative noise " << eps << "; logits rms " << rel_logits
              << ", max " << max_logits << " (max |diff| " << maxAbs(q.logits, f32.logits) << "); hidden rms "
              << rel_hidden << ", max " << max_hidden << " (max |diff| " << maxAbs(q.hidden, f32.hidden)
              << "); top-1 agreement " << top1 << "\n";
    // Within three standard deviations of the predicted noise (rms), and the largest of the
    // 82k logits within six (a Gaussian's maximum over 82k draws is about 4.4 sigma); above a
    // tenth of it, so that a path that silently ran fp32 weights fails.
    EXPECT_LT(rel_logits, 3.0 * eps);
    EXPECT_LT(rel_hidden, 3.0 * eps);
    EXPECT_LT(max_logits, 6.0 * eps);
    EXPECT_LT(max_hidden, 6.0 * eps);
    EXPECT_GT(rel_logits, 0.1 * eps);
  }
}

TEST(NnInt8Golden, NonFiniteWeightIsAnErrorNamingTheTensor)
{
  Qwen2Weights w = Qwen2Weights::fromPretrained(kDir);
  {
    torch::NoGradGuard no_grad;
    w.named("model\\.layers\\.1\\.self_attn\\.k_proj\\.weight").at(0).second[3][5] =
        std::numeric_limits<float>::quiet_NaN();
  }
  try
  {
    Qwen2Plan plan(w, int8Options());
    FAIL() << "no error for a NaN weight";
  }
  catch (const dh_vlm::Error& e)
  {
    EXPECT_EQ(e.field(), "model.layers.1.self_attn.k_proj.weight");
    EXPECT_NE(std::string(e.what()).find("row 3"), std::string::npos) << e.what();
  }
}

TEST(NnInt8Golden, Int8IsAPlanStorageOnly)
{
  // The weights hold fp32 for an int8 plan (the golden checkpoint is fp32), and cannot be
  // converted to int8 themselves.
  const Qwen2Weights w = Qwen2Weights::fromPretrained(kDir, torch::kInt8);
  EXPECT_EQ(w.storage(), torch::kFloat32);
  EXPECT_EQ(w.embedding().scalar_type(), torch::kFloat32);
  EXPECT_THROW(w.withStorage(torch::kInt8), dh_vlm::Error);
  // The int8 plan's token lookups are the dequantized rows.
  const auto plan = Qwen2Plan::fromPretrained(kDir, int8Options());
  const torch::Tensor ids = torch::tensor({0, 7, 2047}, torch::kInt64);
  torch::NoGradGuard no_grad;
  const torch::Tensor expected = dequantizeRows(quantizeRows(w.embedding(), "e")).index_select(0, ids);
  EXPECT_TRUE(torch::equal(plan->embed(ids), expected));
  EXPECT_THROW(plan->embed(torch::tensor({2048}, torch::kInt64)), dh_vlm::Error);
}
