// runBenchLlm (the bench_llm tool's run) on the golden tiny Qwen2 checkpoint with one
// repetition: the report's counts are the options', its model facts those of the checkpoint's
// config, its rates finite and positive; and the refusals of incomplete options.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/bench_llm_run.h"
#include "dh_vlm/nn/model_config.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
const std::string kTinyModel = std::string(DH_VLM_TEST_DATA_DIR) + "/golden/qwen2-tiny";

BenchLlmOptions tinyOptions()
{
  BenchLlmOptions o;
  o.model_dir = kTinyModel;
  o.prompt_tokens = 4;
  o.gen_tokens = 1;
  o.repeat = 1;
  o.threads = 1;
  return o;
}

std::string fieldOf(const BenchLlmOptions& o)
{
  try
  {
    runBenchLlm(o);
  }
  catch (const Error& e)
  {
    return e.field();
  }
  return "(no error)";
}

TEST(BenchLlmRun, ReportsTheCheckpointAndTheCountsAsked)
{
  const BenchLlmResult r = runBenchLlm(tinyOptions());
  const ModelConfig c = loadModelConfig(kTinyModel + "/config.json");
  const nlohmann::json& j = r.json;
  EXPECT_EQ(r.repetitions, 1);
  EXPECT_EQ(j.at("params").get<int64_t>(), c.parameterCount());
  EXPECT_EQ(j.at("prompt_tokens").get<int64_t>(), 4);
  EXPECT_EQ(j.at("gen_tokens").get<int64_t>(), 1);
  EXPECT_EQ(j.at("threads").get<int>(), 1);
  EXPECT_EQ(j.at("dtype").get<std::string>(), "f32");
  EXPECT_EQ(j.at("storage").get<std::string>(), "f32");
  EXPECT_FALSE(j.at("tune").get<bool>());
  for (const char* key : {"prefill_tps", "decode_tps", "pass2_ms", "recompute_ms", "gflops", "decode_gflops"})
  {
    const double v = j.at(key).get<double>();
    EXPECT_TRUE(std::isfinite(v) && v > 0.0) << key << " = " << v;
  }
  // The ratio is the two times it is made of.
  EXPECT_NEAR(j.at("pass2_ratio").get<double>(), j.at("pass2_ms").get<double>() / j.at("recompute_ms").get<double>(),
              1e-9);
  EXPECT_GE(j.at("peak_rss_mb").get<double>(), j.at("load_peak_rss_mb").get<double>());
  EXPECT_GT(j.at("loaded_rss_mb").get<double>(), 0.0);
  EXPECT_FALSE(r.kernel_report.empty());
}

TEST(BenchLlmRun, NoDecodeGivesZeroDecodeRates)
{
  BenchLlmOptions o = tinyOptions();
  o.gen_tokens = 0;
  const BenchLlmResult r = runBenchLlm(o);
  EXPECT_EQ(r.json.at("decode_tps").get<double>(), 0.0);
  EXPECT_EQ(r.json.at("decode_gflops").get<double>(), 0.0);
}

TEST(BenchLlmRun, RefusesIncompleteOptionsNamingWhatIsWrong)
{
  BenchLlmOptions o = tinyOptions();
  o.model_dir.clear();
  EXPECT_EQ(fieldOf(o), "architecture");
  o = tinyOptions();
  o.random_weights = true;  // and a model folder
  EXPECT_EQ(fieldOf(o), "weights");
  o = tinyOptions();
  o.team = o.no_team = true;
  EXPECT_EQ(fieldOf(o), "team forward");
  o = tinyOptions();
  o.dtype = "f8";
  EXPECT_EQ(fieldOf(o), "compute dtype");
  o = tinyOptions();
  o.prompt_tokens = 0;
  EXPECT_EQ(fieldOf(o), "tokens");
}

}  // namespace
}  // namespace nn
}  // namespace dh_vlm
