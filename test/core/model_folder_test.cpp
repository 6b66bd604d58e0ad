// Model folders: exact save/load round trip for both roles, a fresh model on the golden tiny
// Qwen2 folder as backbone (--llm DIR), the default tiny configs, and the error paths.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "dh_vlm/common/error.h"
#include "model_scene_fixtures.h"
#include "model_test_util.h"

namespace fs = std::filesystem;

namespace dh_vlm
{
namespace model
{
namespace
{
struct TempDir
{
  fs::path path;
  TempDir()
  {
    path = fs::temp_directory_path() /
           ("dhvlm_folder_" + std::to_string(::getpid()) + "_" + std::to_string(reinterpret_cast<uintptr_t>(this)));
    fs::create_directories(path);
  }
  ~TempDir()
  {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

void expectSameTensors(const std::map<std::string, torch::Tensor>& a, const std::map<std::string, torch::Tensor>& b)
{
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, t] : a)
  {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_TRUE(torch::equal(t, b.at(name))) << name;
  }
}

std::map<std::string, torch::Tensor> backboneTensors(const DhVlmModel& m)
{
  std::map<std::string, torch::Tensor> out;
  for (const auto& [name, t] : m.weights().named(".*"))
    out[name] = t;
  return out;
}

TEST(ModelFolder, EgoRoundTripIsExact)
{
  TempDir dir;
  auto ego = newEgoModel(test::smallEgoConfig(), "", 3);
  ego->setGuidanceSource(std::string(64, 'c'), {1, 2, 3});
  saveModelFolder(*ego, dir.path.string());
  for (const char* f : {"config.json", "model.safetensors", "tokenizer.json", "dhvlm.yaml", "heads.safetensors"})
    EXPECT_TRUE(fs::exists(dir.path / f)) << f;
  EXPECT_EQ(modelFolderRole(dir.path.string()), Role::kEgo);
  auto back = loadEgoModel(dir.path.string());
  expectSameTensors(ego->heads().tensors(), back->heads().tensors());
  expectSameTensors(backboneTensors(*ego), backboneTensors(*back));
  const DhVlmConfig &a = ego->config(), &b = back->config();
  EXPECT_EQ(b.name, a.name);
  EXPECT_EQ(b.guidance_fingerprint, a.guidance_fingerprint);
  EXPECT_EQ(b.guidance_layers, a.guidance_layers);
  EXPECT_EQ(b.idle.infra_hidden, a.idle.infra_hidden);
  EXPECT_EQ(b.idle.num_heads, a.idle.num_heads);
  EXPECT_EQ(b.prompt.max_agents, a.prompt.max_agents);
  EXPECT_EQ(b.activation.cellsX(), a.activation.cellsX());
  EXPECT_EQ(b.activation.channels, a.activation.channels);
  EXPECT_EQ(b.planner.waypoints, a.planner.waypoints);
  // Same outputs.
  ego->buildPlan(nn::ComputeOptions());
  back->buildPlan(nn::ComputeOptions());
  const SceneInput s = test::scene(3, 2, perception::kAgentFeatureDim, false, 5);
  nn::RunState s1 = ego->plan().newState(), s2 = back->plan().newState();
  const torch::Tensor z = torch::randn({1, 64});
  EXPECT_TRUE(
      torch::equal(ego->runCooperative(s, z, s1).plan.waypoints, back->runCooperative(s, z, s2).plan.waypoints));
  // The role is checked.
  EXPECT_THROW(loadInfraModel(dir.path.string()), Error);
}

TEST(ModelFolder, InfraRoundTripKeepsTheFingerprint)
{
  TempDir dir;
  auto infra = newInfraModel(test::smallInfraConfig(), "", 4);
  saveModelFolder(*infra, dir.path.string());
  auto back = loadInfraModel(dir.path.string());
  expectSameTensors(infra->heads().tensors(), back->heads().tensors());
  expectSameTensors(backboneTensors(*infra), backboneTensors(*back));
  EXPECT_EQ(back->config().hla.layers, infra->config().hla.layers);
  EXPECT_EQ(back->config().temporal.window, infra->config().temporal.window);
  EXPECT_EQ(back->fingerprint(), infra->fingerprint());
  // Other HLA weights give another fingerprint.
  torch::NoGradGuard ng;
  back->heads().at("hla.layer_logits")[0] += 1.0;
  EXPECT_NE(back->fingerprint(), infra->fingerprint());
}

TEST(ModelFolder, InferenceStorageKeyRoundTripsAndBuildsAnInt8Plan)
{
  TempDir dir;
  DhVlmConfig c = test::smallEgoConfig();
  EXPECT_EQ(newEgoModel(c, "", 3)->inferenceOptions().storage, torch::kFloat32);  // absent: f32
  c.inference_storage = "int8";
  auto ego = newEgoModel(c, "", 3);
  saveModelFolder(*ego, dir.path.string());
  auto back = loadEgoModel(dir.path.string());
  EXPECT_EQ(back->config().inference_storage, "int8");
  EXPECT_EQ(back->weights().storage(), torch::kFloat32);  // the plan quantizes
  back->buildPlan(back->inferenceOptions());
  EXPECT_EQ(back->plan().storage(), torch::kInt8);
  ego->buildPlan(nn::ComputeOptions());  // f32
  const SceneInput s = test::scene(3, 2, perception::kAgentFeatureDim, false, 5);
  nn::RunState s1 = ego->plan().newState(), s2 = back->plan().newState();
  const torch::Tensor z = torch::randn({1, 64});
  const torch::Tensor a = ego->runCooperative(s, z, s1).plan.waypoints;
  const torch::Tensor b = back->runCooperative(s, z, s2).plan.waypoints;
  EXPECT_TRUE(b.isfinite().all().item<bool>());
  EXPECT_FALSE(torch::equal(a, b));  // int8 weights ran
  // A value outside f32 | bf16 | int8 is an error naming the key.
  {
    std::ifstream in(dir.path / "dhvlm.yaml");
    std::string yaml((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const size_t at = yaml.find("inference_storage: int8");
    ASSERT_NE(at, std::string::npos) << yaml;
    yaml.replace(at, 23, "inference_storage: int4");
    std::ofstream(dir.path / "dhvlm.yaml") << yaml;
  }
  const std::string e = model_test::errorOf([&] { loadEgoModel(dir.path.string()); });
  EXPECT_NE(e.find("inference_storage"), std::string::npos) << e;
}

TEST(ModelFolder, HfFolderAsBackboneOfAFreshModel)
{
  const std::string golden = std::string(DH_VLM_TEST_DATA_DIR) + "/golden/qwen2-tiny";
  DhVlmConfig c = test::smallEgoConfig();  // 2 layers x 32: replaced by the folder's shapes
  auto ego = newEgoModel(c, golden, 9);
  EXPECT_EQ(ego->config().llm.hidden_size, 128);
  EXPECT_EQ(ego->config().llm.num_hidden_layers, 4);
  EXPECT_EQ(ego->heads().at("planner.fc1.weight").size(1), 128);
  const nn::Qwen2Weights ref = nn::Qwen2Weights::fromPretrained(golden);
  std::map<std::string, torch::Tensor> expected;
  for (const auto& [name, t] : ref.named(".*"))
    expected[name] = t;
  expectSameTensors(backboneTensors(*ego), expected);
  // Heads are initialised (random, not zero) and the model runs.
  EXPECT_GT(ego->heads().at("agent_projector.fc1.weight").abs().sum().item<double>(), 0.0);
  ego->buildPlan(nn::ComputeOptions());
  nn::RunState st = ego->plan().newState();
  const EgoOutput o =
      ego->runCooperative(test::scene(2, 1, perception::kAgentFeatureDim, false, 1), torch::randn({1, 64}), st);
  EXPECT_TRUE(o.plan.waypoints.isfinite().all().item<bool>());
  // The infrastructure model keeps a layer set that fits the new depth.
  auto infra = newInfraModel(test::smallInfraConfig(5, {1, 2, 4}), golden, 9);
  EXPECT_EQ(infra->config().hla.layers, defaultLayerSet(4));
  EXPECT_THROW(newEgoModel(c, golden + "/missing", 1), Error);
}

TEST(ModelFolder, DefaultTinyConfigsBuildWithRandomWeights)
{
  const DhVlmConfig ic = loadDhVlmConfig(test::configDir() + "/dhvlm-infra-tiny.yaml");
  EXPECT_EQ(ic.role, Role::kInfrastructure);
  EXPECT_EQ(ic.llm.num_hidden_layers, 9);  // 8 intermediate layers for HLA
  EXPECT_EQ(ic.hla.layers.size(), 8u);
  EXPECT_EQ(ic.prompt.agent_feature_dim, fusion::kFusedFeatureDim);
  const DhVlmConfig ec = loadDhVlmConfig(test::configDir() + "/dhvlm-ego-tiny.yaml");
  EXPECT_EQ(ec.role, Role::kEgo);
  EXPECT_EQ(ec.idle.infra_hidden, ic.llm.hidden_size);
  EXPECT_EQ(ec.prompt.agent_feature_dim, perception::kAgentFeatureDim);
  auto infra = newInfraModel(ic, "", 1);
  auto ego = newEgoModel(ec, "", 2);
  EXPECT_GE(infra->tokenizer().vocabSize(), 256);
  EXPECT_LE(infra->tokenizer().vocabSize(), ic.llm.vocab_size);
  // The prompt text is what the tokenizer was trained on: few tokens per prompt.
  const ScenePrompt p = ego->buildPrompt(test::scene(0, 0, perception::kAgentFeatureDim, false, 1));
  EXPECT_LT(p.layout.length, 60);
}

TEST(ModelFolder, ShippedDefaultModelsLoadAndPair)
{
  // models/infra-tiny and models/ego-tiny (scripts/train_default_models.sh): they load, the ego
  // accepts exactly this infrastructure model's guidance, and one cooperative frame runs.
  const std::string root = std::string(DH_VLM_TEST_DATA_DIR) + "/../../models";
  auto infra = loadInfraModel(root + "/infra-tiny");
  auto ego = loadEgoModel(root + "/ego-tiny");
  EXPECT_EQ(infra->config().llm.num_hidden_layers, 9);
  EXPECT_EQ(ego->guidanceExpectation().model_fingerprint, infra->fingerprint());
  EXPECT_EQ(ego->guidanceExpectation().dim, infra->config().llm.hidden_size);
  infra->buildPlan(nn::ComputeOptions{});
  ego->buildPlan(nn::ComputeOptions{});
  nn::RunState is = infra->plan().newState(), es = ego->plan().newState();
  TemporalWindow w = infra->newWindow();
  SceneInput s = test::scene(3, 2, fusion::kFusedFeatureDim, true, 1);
  const InfraStep step = infra->step(s, 0, is, w);
  ASSERT_EQ(step.z_inf.dim(), 2);
  const EgoOutput out = ego->runCooperative(test::scene(3, 2, perception::kAgentFeatureDim, false, 1), step.z_inf, es);
  EXPECT_TRUE(out.cooperative);
  EXPECT_TRUE(torch::isfinite(out.plan.waypoints).all().item<bool>());
}

TEST(ModelFolder, ConfigErrorsNameTheField)
{
  TempDir dir;
  const fs::path yaml = dir.path / "bad.yaml";
  auto write = [&](const std::string& text) { std::ofstream(yaml) << text; };
  const std::string base =
      "backbone: " + test::configDir() + "/dhvlm-ego-tiny-llm.yaml\ntokenizer: " + test::testTokenizer() + "\n";
  write(base);
  try
  {
    loadDhVlmConfig(yaml.string());
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "role");
  }
  write("role: infrastructure\n" + base + "hla: {layers: [1, 99]}\n");
  EXPECT_THROW(loadDhVlmConfig(yaml.string()), Error);
  write("role: ego\n" + base + "idle: {guidance_dim: 0}\n");
  EXPECT_THROW(loadDhVlmConfig(yaml.string()), Error);
  write("role: pilot\n" + base);
  EXPECT_THROW(loadDhVlmConfig(yaml.string()), Error);
  write("role: infrastructure\n" + base + "hla: {layers: final}\n");
  EXPECT_EQ(loadDhVlmConfig(yaml.string()).hla.layers, (std::vector<int64_t>{3}));  // 4 layers: tap 3
  EXPECT_THROW(loadEgoModel((dir.path / "nothing").string()), Error);
  // A heads file of another model is refused by the loader (shapes differ).
  auto ego = newEgoModel(test::smallEgoConfig(), "", 1);
  saveModelFolder(*ego, (dir.path / "m").string());
  DhVlmConfig other = test::smallEgoConfig(32);
  auto ego2 = newEgoModel(other, "", 1);
  saveModelFolder(*ego2, (dir.path / "m2").string());
  fs::copy_file(dir.path / "m2" / "heads.safetensors", dir.path / "m" / "heads.safetensors",
                fs::copy_options::overwrite_existing);
  EXPECT_THROW(loadEgoModel((dir.path / "m").string()), Error);
}

}  // namespace
}  // namespace model
}  // namespace dh_vlm
