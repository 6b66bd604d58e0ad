// The engine against golden outputs of an independent implementation (llama.cpp) on a
// seeded tiny Qwen2 folder: logits, per-layer residual streams and the final norm.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/qwen2_model.h"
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

void checkGolden(const dh_vlm::nn::ComputeOptions& options, double tol_hidden, double tol_logits)
{
  torch::NoGradGuard no_grad;
  const Golden g = readIndex();
  auto model = dh_vlm::nn::Qwen2Model::fromPretrained(kDir, options);
  dh_vlm::nn::ForwardOptions fo;
  fo.taps = {0, 1, 2, 3};
  fo.logits = dh_vlm::nn::LogitsMode::All;
  const auto out = model->forward({dh_vlm::nn::Segment::fromTokens(g.tokens)}, nullptr, fo);
  const int64_t t = static_cast<int64_t>(g.tokens.size());
  for (int i = 0; i < 4; ++i)
  {
    const std::string name = "l_out_" + std::to_string(i);
    const double diff = maxAbsDiff(out.taps.at(i)[0], readF32(name, t, 128));
    EXPECT_LT(diff, tol_hidden) << name;
    std::cout << "[ golden ] " << dh_vlm::nn::dtypeName(options.compute) << " " << name << " max |diff| " << diff
              << "\n";
  }
  const double dn = maxAbsDiff(out.hidden[0], readF32("result_norm", t, 128));
  const double dl = maxAbsDiff(out.logits[0], readF32("logits", t, 2048));
  std::cout << "[ golden ] result_norm max |diff| " << dn << ", logits max |diff| " << dl << "\n";
  EXPECT_LT(dn, tol_hidden);
  EXPECT_LT(dl, tol_logits);
}
}  // namespace

TEST(NnGolden, Fp32MatchesLlamaCpp)
{
  dh_vlm::nn::ComputeOptions o;
  checkGolden(o, 1e-3, 1e-3);
}

TEST(NnGolden, Fp32UntimedKernelsMatch)
{
  dh_vlm::nn::ComputeOptions o;
  o.measure = false;
  checkGolden(o, 1e-3, 1e-3);
}

TEST(NnGolden, Bf16StorageFp32ComputeStaysClose)
{
  // bf16 weights carry ~3 significant digits: the bound is loose by design, but a wrong
  // conversion (e.g. reinterpreting bits) would be off by orders of magnitude.
  dh_vlm::nn::ComputeOptions o;
  o.storage = torch::kBFloat16;
  checkGolden(o, 5e-2, 5e-2);
}

TEST(NnGolden, Bf16ComputeStaysClose)
{
  dh_vlm::nn::ComputeOptions o;
  o.storage = torch::kBFloat16;
  o.compute = torch::kBFloat16;
  checkGolden(o, 1e-1, 1e-1);
}

TEST(NnGolden, DumpFolderReproducesGoldenFiles)
{
  // The path llm_forward takes: forward, write a dump folder, read it back.
  const Golden g = readIndex();
  dh_vlm::nn::ComputeOptions o;
  o.measure = false;
  auto model = dh_vlm::nn::Qwen2Model::fromPretrained(kDir, o);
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
