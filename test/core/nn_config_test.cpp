// Model configs: the golden HF config.json, our YAML files with the real Qwen2.5 shapes
// (parameter counts as published: 494,032,768 and 7,615,616,512), and error paths.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/model_config.h"

using namespace dh_vlm::nn;
namespace fs = std::filesystem;

namespace
{
const std::string kData = DH_VLM_TEST_DATA_DIR;
const std::string kModels = kData + "/../../config/models";

std::string errorOf(const std::string& path)
{
  try
  {
    loadModelConfig(path);
  }
  catch (const dh_vlm::Error& e)
  {
    return e.what();
  }
  return "";
}

fs::path writeTemp(const std::string& name, const std::string& text)
{
  const fs::path p = fs::temp_directory_path() / ("dh_vlm_nn_cfg_" + std::to_string(::getpid()) + "_" + name);
  std::ofstream(p) << text;
  return p;
}
}  // namespace

TEST(NnConfig, ReadsGoldenHfConfig)
{
  const ModelConfig c = loadHfConfig(kData + "/golden/qwen2-tiny");
  EXPECT_EQ(c.hidden_size, 128);
  EXPECT_EQ(c.num_hidden_layers, 4);
  EXPECT_EQ(c.num_attention_heads, 4);
  EXPECT_EQ(c.num_key_value_heads, 2);
  EXPECT_EQ(c.intermediate_size, 384);
  EXPECT_EQ(c.vocab_size, 2048);
  EXPECT_TRUE(c.tie_word_embeddings);
  EXPECT_DOUBLE_EQ(c.rope_theta, 1e6);
  EXPECT_DOUBLE_EQ(c.rms_norm_eps, 1e-6);
  EXPECT_EQ(c.max_position_embeddings, 32768);
  EXPECT_EQ(c.headDim(), 32);
}

TEST(NnConfig, YamlShapesMatchPublishedQwen25)
{
  const ModelConfig small = loadModelConfig(kModels + "/qwen2.5-0.5b.yaml");
  EXPECT_EQ(small.name, "qwen2.5-0.5b");
  EXPECT_EQ(small.parameterCount(), 494032768);
  EXPECT_TRUE(small.tie_word_embeddings);
  const ModelConfig big = loadModelConfig(kModels + "/qwen2.5-7b.yaml");
  EXPECT_EQ(big.parameterCount(), 7615616512);
  EXPECT_FALSE(big.tie_word_embeddings);
  EXPECT_EQ(big.headDim(), 128);
  const ModelConfig tiny = loadModelConfig(kModels + "/tiny.yaml");
  EXPECT_EQ(tiny.hidden_size, loadHfConfig(kData + "/golden/qwen2-tiny").hidden_size);
}

TEST(NnConfig, RoundTripThroughHfJson)
{
  ModelConfig c = loadModelConfig(kModels + "/qwen2.5-7b.yaml");
  const fs::path p = writeTemp("rt.json", "");
  saveHfConfig(c, p.string());
  const ModelConfig r = loadHfConfig(p.string());
  EXPECT_EQ(r.parameterCount(), c.parameterCount());
  EXPECT_EQ(r.num_key_value_heads, 4);
  EXPECT_FALSE(r.tie_word_embeddings);
  fs::remove(p);
}

TEST(NnConfig, YamlWeightsResolveRelativeToFile)
{
  const fs::path p = writeTemp("w.yaml",
                               "hidden_size: 8\nnum_hidden_layers: 1\nnum_attention_heads: 2\n"
                               "intermediate_size: 16\nvocab_size: 10\nweights: sub/dir\n");
  EXPECT_EQ(loadYamlConfig(p.string()).weights, (p.parent_path() / "sub/dir").string());
  fs::remove(p);
}

TEST(NnConfig, ErrorsNameFileAndField)
{
  const fs::path missing = writeTemp("m.json", R"({"hidden_size": 8, "num_hidden_layers": 1})");
  EXPECT_NE(errorOf(missing.string()).find("m.json: num_attention_heads: missing"), std::string::npos);
  const fs::path type = writeTemp("t.yaml", "hidden_size: eight\n");
  EXPECT_NE(errorOf(type.string()).find("t.yaml: hidden_size: wrong type"), std::string::npos);
  const fs::path heads = writeTemp("h.yaml",
                                   "hidden_size: 16\nnum_hidden_layers: 1\nnum_attention_heads: 4\n"
                                   "num_key_value_heads: 3\nintermediate_size: 16\nvocab_size: 10\n");
  EXPECT_NE(errorOf(heads.string()).find("h.yaml: num_key_value_heads:"), std::string::npos);
  const fs::path neg = writeTemp("n.json", R"({"hidden_size": -8, "num_hidden_layers": 1, "num_attention_heads": 2,
                                               "intermediate_size": 4, "vocab_size": 5})");
  EXPECT_NE(errorOf(neg.string()).find("n.json: hidden_size: must be a positive integer"), std::string::npos);
  const fs::path bad = writeTemp("b.yaml", "a: [1, 2\n");
  EXPECT_NE(errorOf(bad.string()).find("not valid YAML"), std::string::npos);
  EXPECT_NE(errorOf("/nonexistent/config.json").find("cannot open"), std::string::npos);
  for (const auto& p : {missing, type, heads, neg, bad})
    fs::remove(p);
}
