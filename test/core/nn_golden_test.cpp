// The engine against golden outputs of an independent implementation (llama.cpp) on a
// seeded tiny Qwen2 folder: logits, per-layer residual streams and the final norm, through
// every inference path: the plain reference forward, row-major kernels, packed panels (the
// rule's default on AVX-512), the one-team forward after a cached prefix, bf16 weights with
// fp32 compute, bf16 compute, and token-by-token decoding through the KV cache. A path this
// CPU cannot run is reported as skipped.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/qwen2_plan.h"
#include "dh_vlm/nn/tensor_dump.h"

namespace
{
const std::string kDir = std::string(DH_VLM_TEST_DATA_DIR) + "/golden/qwen2-tiny";

torch::Tensor readF32(const std::string& name, int64_t rows, int64_t cols)
{
  std::ifstream in(kDir + "/" + name + ".f32", std::ios::binary);
  EXPECT_TRUE(in.good()) << name;
  std::vector<float> data(static_cast<size_t>(rows * cols));
  in.read(reinterpret_cast<char*>(data.data()), static_cast<std::streamsize>(data.size() * sizeof(float)));
  EXPECT_EQ(in.gcount(), static_cast<std::streamsize>(data.size() * sizeof(float))) << name;
  return torch::from_blob(data.data(), {rows, cols}, torch::kFloat32).clone();
}

struct Golden
{
  std::vector<int64_t> tokens;
  nlohmann::json shapes;
};

Golden readIndex()
{
  std::ifstream in(kDir + "/index.json");
  nlohmann::json j;
  in >> j;
  return {j["tokens"].get<std::vector<int64_t>>(), j["tensors"]};
}

double maxAbsDiff(const torch::Tensor& a, const torch::Tensor& b)
{
  return (a - b).abs().max().item<double>();
}

// How a golden pass is run: all tokens at once, a cached prefix then the rest in one pass,
// or the prefix then one token per pass.
enum class Feed
{
  Whole,
  PrefixThenRest,
  TokenByToken,
};
constexpr int64_t kPrefix = 12;  // 40 golden tokens: 12 cached, then 28 (<= kFewRows) new ones

struct Result
{
  torch::Tensor logits, hidden;
  std::map<int64_t, torch::Tensor> taps;  // [T, 128] each
};

Result runPlan(const dh_vlm::nn::Qwen2Plan& plan, const std::vector<int64_t>& tokens, Feed feed)
{
  using namespace dh_vlm::nn;
  ForwardOptions fo;
  fo.taps = {0, 1, 2, 3};
  fo.logits = LogitsMode::All;
  RunState state = plan.newState();
  std::vector<ForwardOutput> parts;
  if (feed == Feed::Whole)
  {
    parts.push_back(plan.forward({Segment::fromTokens(tokens)}, state, fo));
  }
  else
  {
    parts.push_back(plan.forward({Segment::fromTokens({tokens.begin(), tokens.begin() + kPrefix})}, state, fo));
    if (feed == Feed::PrefixThenRest)
      parts.push_back(plan.forward({Segment::fromTokens({tokens.begin() + kPrefix, tokens.end()})}, state, fo));
    else
      for (size_t i = kPrefix; i < tokens.size(); ++i)
        parts.push_back(plan.forward({Segment::fromTokens({tokens[i]})}, state, fo));
  }
  EXPECT_EQ(state.cache.length(), static_cast<int64_t>(tokens.size()));
  Result r;
  std::vector<torch::Tensor> logits, hidden;
  std::map<int64_t, std::vector<torch::Tensor>> taps;
  for (const auto& p : parts)
  {
    logits.push_back(p.logits[0]);
    hidden.push_back(p.hidden[0]);
    for (const auto& [l, t] : p.taps)
      taps[l].push_back(t[0]);
  }
  r.logits = torch::cat(logits, 0);
  r.hidden = torch::cat(hidden, 0);
  for (auto& [l, list] : taps)
    r.taps[l] = torch::cat(list, 0);
  return r;
}

void compareGolden(const Result& out, const std::string& label, double tol_hidden, double tol_logits)
{
  const Golden g = readIndex();
  const int64_t t = static_cast<int64_t>(g.tokens.size());
  for (int i = 0; i < 4; ++i)
  {
    const std::string name = "l_out_" + std::to_string(i);
    const double diff = maxAbsDiff(out.taps.at(i), readF32(name, t, 128));
    EXPECT_LT(diff, tol_hidden) << label << " " << name;
  }
  const double dn = maxAbsDiff(out.hidden, readF32("result_norm", t, 128));
  const double dl = maxAbsDiff(out.logits, readF32("logits", t, 2048));
  std::cout << "[ golden ] " << label << ": result_norm max |diff| " << dn << ", logits max |diff| " << dl << "\n";
  EXPECT_LT(dn, tol_hidden) << label;
  EXPECT_LT(dl, tol_logits) << label;
}

void checkGolden(const dh_vlm::nn::ComputeOptions& options, Feed feed, double tol_hidden, double tol_logits,
                 int64_t expect_packed = -1, bool expect_team = false)
{
  const Golden g = readIndex();
  const auto plan = dh_vlm::nn::Qwen2Plan::fromPretrained(kDir, options);
  if (expect_packed >= 0)
  {
    ASSERT_EQ(plan->packedMatrices(), expect_packed);
  }
  if (expect_team)
  {
    ASSERT_TRUE(plan->runsInTeam(1, static_cast<int64_t>(g.tokens.size()) - kPrefix));
  }
  const std::string label = dh_vlm::nn::dtypeName(options.storage) + " storage, " +
                            dh_vlm::nn::dtypeName(plan->compute()) + " compute, " +
                            (plan->packedMatrices() > 0 ? "packed" : "row-major") +
                            (feed == Feed::Whole            ? ""
                             : feed == Feed::PrefixThenRest ? ", prefix + rest"
                                                            : ", decoding");
  compareGolden(runPlan(*plan, g.tokens, feed), label, tol_hidden, tol_logits);
}

// A path this CPU cannot run reports the test as skipped (a macro: GTEST_SKIP returns from
// the test body itself).
#define SKIP_WITHOUT_PACKED(storage, compute)                                                                     \
  if (!dh_vlm::nn::packedAvailable(storage, compute))                                                             \
  GTEST_SKIP() << "packed " << dh_vlm::nn::dtypeName(storage) << " panels for " << dh_vlm::nn::dtypeName(compute) \
               << " compute need " << (compute == torch::kBFloat16 ? "AVX512-BF16" : "AVX-512F")                  \
               << ", which this CPU lacks"
}  // namespace

TEST(NnGolden, ReferenceForwardMatchesLlamaCpp)
{
  torch::NoGradGuard no_grad;
  const Golden g = readIndex();
  const auto w = dh_vlm::nn::Qwen2Weights::fromPretrained(kDir);
  dh_vlm::nn::ForwardOptions fo;
  fo.taps = {0, 1, 2, 3};
  fo.logits = dh_vlm::nn::LogitsMode::All;
  const auto out = w.forward({dh_vlm::nn::Segment::fromTokens(g.tokens)}, fo);
  Result r{out.logits[0], out.hidden[0], {}};
  for (const auto& [l, t] : out.taps)
    r.taps[l] = t[0];
  compareGolden(r, "reference forward", 1e-3, 1e-3);
}

TEST(NnGolden, Fp32RowMajorMatchesLlamaCpp)
{
  dh_vlm::nn::ComputeOptions o;
  o.packing = dh_vlm::nn::Packing::Never;
  checkGolden(o, Feed::Whole, 1e-3, 1e-3, 0);
}

TEST(NnGolden, Fp32RowMajorDecodingThroughCache)
{
  dh_vlm::nn::ComputeOptions o;
  o.packing = dh_vlm::nn::Packing::Never;
  checkGolden(o, Feed::TokenByToken, 1e-3, 1e-3, 0);
}

TEST(NnGolden, Fp32PackedMatchesLlamaCpp)
{
  SKIP_WITHOUT_PACKED(torch::kFloat32, torch::kFloat32);
  checkGolden(dh_vlm::nn::ComputeOptions(), Feed::Whole, 1e-3, 1e-3, 4 * 4);
}

TEST(NnGolden, Fp32PackedDecodingThroughCache)
{
  SKIP_WITHOUT_PACKED(torch::kFloat32, torch::kFloat32);
  checkGolden(dh_vlm::nn::ComputeOptions(), Feed::TokenByToken, 1e-3, 1e-3, 4 * 4);
}

TEST(NnGolden, Fp32TeamForwardAfterCachedPrefix)
{
  SKIP_WITHOUT_PACKED(torch::kFloat32, torch::kFloat32);
  dh_vlm::nn::ComputeOptions o;
  o.team_forward = dh_vlm::nn::TeamForward::Always;
  checkGolden(o, Feed::PrefixThenRest, 1e-3, 1e-3, 4 * 4, /*expect_team=*/true);
}

TEST(NnGolden, Bf16StorageFp32ComputeStaysClose)
{
  // bf16 weights carry ~3 significant digits: the bound is loose by design, but a wrong
  // conversion (e.g. reinterpreting bits) would be off by orders of magnitude. Row-major
  // here (converted per call); packed (widened in registers) below.
  dh_vlm::nn::ComputeOptions o;
  o.storage = torch::kBFloat16;
  o.packing = dh_vlm::nn::Packing::Never;
  checkGolden(o, Feed::Whole, 5e-2, 5e-2, 0);
}

TEST(NnGolden, Bf16StorageFp32ComputePackedTeamAndDecoding)
{
  SKIP_WITHOUT_PACKED(torch::kBFloat16, torch::kFloat32);
  dh_vlm::nn::ComputeOptions o;
  o.storage = torch::kBFloat16;
  checkGolden(o, Feed::Whole, 5e-2, 5e-2, 4 * 4);
  checkGolden(o, Feed::TokenByToken, 5e-2, 5e-2, 4 * 4);
  o.team_forward = dh_vlm::nn::TeamForward::Always;
  checkGolden(o, Feed::PrefixThenRest, 5e-2, 5e-2, 4 * 4, /*expect_team=*/true);
}

TEST(NnGolden, Bf16ComputeStaysClose)
{
  if (!dh_vlm::nn::cpuHasBf16())
    GTEST_SKIP() << "bf16 compute needs AVX512-BF16, which this CPU lacks (it would run in fp32)";
  dh_vlm::nn::ComputeOptions o;
  o.storage = torch::kBFloat16;
  o.compute = torch::kBFloat16;
  checkGolden(o, Feed::Whole, 1e-1, 1e-1);
  o.team_forward = dh_vlm::nn::TeamForward::Always;
  checkGolden(o, Feed::PrefixThenRest, 1e-1, 1e-1, 4 * 4, /*expect_team=*/true);
}

TEST(NnGolden, TunedKernelsMatchLlamaCpp)
{
  dh_vlm::nn::ComputeOptions o;
  o.tune = true;
  checkGolden(o, Feed::Whole, 1e-3, 1e-3);
}

TEST(NnGolden, DumpFolderReproducesGoldenFiles)
{
  // The path llm_forward takes: forward, write a dump folder, read it back.
  const Golden g = readIndex();
  auto model = dh_vlm::nn::Qwen2Plan::fromPretrained(kDir, dh_vlm::nn::ComputeOptions());
  const std::string out =
      (std::filesystem::temp_directory_path() / ("dh_vlm_dump_" + std::to_string(::getpid()))).string();
  dh_vlm::nn::writeTensorDump(out, g.tokens, dh_vlm::nn::forwardForDump(*model, g.tokens, {1, 3}));
  for (const std::string name : {"logits", "l_out_1", "l_out_3", "result_norm"})
  {
    const torch::Tensor mine = dh_vlm::nn::readTensorDump(out, name);
    const torch::Tensor ref = dh_vlm::nn::readTensorDump(kDir, name);
    EXPECT_EQ(mine.sizes(), ref.sizes()) << name;
    EXPECT_LT(maxAbsDiff(mine, ref), 1e-3) << name;
  }
  EXPECT_THROW(dh_vlm::nn::readTensorDump(out, "l_out_0"), dh_vlm::Error);  // not requested
  std::filesystem::remove_all(out);
}
