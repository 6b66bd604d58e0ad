// runBenchDhvlm (the bench_dhvlm tool's run) on the tiny architectures with random weights, a
// small scene and one repetition: the report's counts are the options', the guidance sizes per
// encoding those of the codec's wire layout, every part's parameters counted; and the
// refusals of incomplete options.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/bench_dhvlm_run.h"
#include "dh_vlm/model/guidance_codec.h"

namespace dh_vlm
{
namespace model
{
namespace
{
BenchDhvlmOptions tinyOptions()
{
  BenchDhvlmOptions o;
  o.infra_arch = "tiny";
  o.ego_arch = "tiny";
  o.random_weights = true;
  o.agents = 4;
  o.lanes = 2;
  o.gen_tokens = 2;
  o.repeat = 1;
  o.threads = 1;
  return o;
}

std::string fieldOf(const BenchDhvlmOptions& o)
{
  try
  {
    runBenchDhvlm(o);
  }
  catch (const Error& e)
  {
    return e.field();
  }
  return "(no error)";
}

TEST(BenchDhvlmRun, ReportsTheSceneAskedAndTheCodecsSizes)
{
  const nlohmann::json j = runBenchDhvlm(tinyOptions());
  EXPECT_EQ(j.at("agents").get<int>(), 4);
  EXPECT_EQ(j.at("lanes").get<int>(), 2);
  EXPECT_EQ(j.at("threads").get<int>(), 1);
  EXPECT_EQ(j.at("repeat").at("ego").get<int>(), 1);
  EXPECT_EQ(j.at("repeat").at("infra").get<int>(), 1);
  EXPECT_EQ(j.at("dtype").get<std::string>(), "f32");
  EXPECT_EQ(j.at("infra_storage").get<std::string>(), "f32");  // tiny: below 2B parameters
  EXPECT_LE(j.at("advice_tokens").get<int>(), 2);
  EXPECT_GT(j.at("infra_prompt_tokens").get<int>(), 0);
  EXPECT_GT(j.at("ego_prompt_tokens").get<int>(), 0);
  const int64_t dim = j.at("guidance_dim").get<int64_t>();
  ASSERT_GT(dim, 0);
  // float32 and float16 payloads are the values themselves (guidance_codec.h wire layout).
  EXPECT_EQ(j.at("guidance_bytes").at("float32").at("payload").get<int64_t>(), 4 * dim);
  EXPECT_EQ(j.at("guidance_bytes").at("float16").at("payload").get<int64_t>(), 2 * dim);
  EXPECT_LT(j.at("guidance_bytes").at("int8").at("payload").get<int64_t>(), 2 * dim);
  for (const char* enc : {"float32", "float16", "int8"})
    EXPECT_GT(j.at("guidance_bytes").at(enc).at("message").get<int64_t>(),
              j.at("guidance_bytes").at(enc).at("payload").get<int64_t>())
        << enc;
  for (const auto& part : j.at("params").items())
    EXPECT_GT(part.value().get<int64_t>(), 0) << part.key();
  for (const char* key : {"infra_frame_ms", "advice_ms", "ego_frame_ms", "ego_pass1_ms", "ego_idle_ms", "ego_pass2_ms",
                          "ego_heads_ms", "ego_only_frame_ms", "guidance_sign_ms", "guidance_verify_ms"})
  {
    const double v = j.at(key).get<double>();
    EXPECT_TRUE(std::isfinite(v) && v > 0.0) << key << " = " << v;
  }
  EXPECT_NEAR(
      j.at("ego_idle_pass2_over_pass1").get<double>(),
      (j.at("ego_idle_ms").get<double>() + j.at("ego_pass2_ms").get<double>()) / j.at("ego_pass1_ms").get<double>(),
      1e-9);
  ASSERT_EQ(j.at("coop_waypoint_10").size(), 2u);
  EXPECT_TRUE(std::isfinite(j.at("coop_waypoint_10")[0].get<double>()));
}

TEST(BenchDhvlmRun, RefusesIncompleteOptionsNamingWhatIsWrong)
{
  BenchDhvlmOptions o = tinyOptions();
  o.infra_model = "/no/such/model";  // and an architecture
  EXPECT_EQ(fieldOf(o), "infrastructure model");
  o = tinyOptions();
  o.ego_arch.clear();
  EXPECT_EQ(fieldOf(o), "ego model");
  o = tinyOptions();
  o.random_weights = false;
  EXPECT_EQ(fieldOf(o), "weights");
  o = tinyOptions();
  o.dtype = "f8";
  EXPECT_EQ(fieldOf(o), "compute dtype");
  o = tinyOptions();
  o.gen_tokens = 0;
  EXPECT_EQ(fieldOf(o), "scene");
}

}  // namespace
}  // namespace model
}  // namespace dh_vlm
