// The paper's ablation variants as configuration (Tables 3, 5, 6): each is made by train_dhvlm's
// run from a recipe, trains a step per stage and is scored by evaluate_planning's run on a tiny
// synthetic split, which reports what the folders are; the heads each variant declares have the
// shapes worked out by hand; the communication-ratio schedule gives the guidance ages of its
// definition; unknown variant keys are errors naming the file and key; a folder without a
// variant block (the shipped format) is the full method.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/qa.h"
#include "dh_vlm/dataset/sample.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/evaluation/evaluate_planning_run.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/sim/synthesize.h"
#include "dh_vlm/training/train_config.h"
#include "dh_vlm/training/train_dhvlm_run.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
namespace fs = std::filesystem;

const int64_t kWidth = 32;       // both tiny backbones' width (H_inf = H_ego)
const int64_t kInfraDepth = 17;  // 16 intermediate layers: every |S| of Table 5 fits

std::string tmp(const std::string& name)
{
  return (fs::temp_directory_path() / ("dh_vlm_variants_" + name + "_" + std::to_string(::getpid()))).string();
}

std::string packagePath(const std::string& rel)
{
  return (fs::path(DH_VLM_TEST_DATA_DIR) / ".." / ".." / rel).lexically_normal().string();
}

void write(const std::string& path, const std::string& text)
{
  std::ofstream(path) << text;
}

std::string backbone(const std::string& name, int64_t layers)
{
  return "name: " + name + "\nhidden_size: " + std::to_string(kWidth) +
         "\nnum_hidden_layers: " + std::to_string(layers) +
         "\nnum_attention_heads: 2\nnum_key_value_heads: 1\nintermediate_size: 64\nvocab_size: 1152\n"
         "rope_theta: 1000000.0\nrms_norm_eps: 1.0e-6\ntie_word_embeddings: true\nmax_position_embeddings: 4096\n";
}

std::string errorOf(const std::function<void()>& f)
{
  try
  {
    f();
  }
  catch (const Error& e)
  {
    return e.file() + " | " + e.field();
  }
  return "(no error)";
}

class VariantsTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    dir_ = tmp("work");
    fs::create_directories(dir_);
    sim::SynthesisOptions so;
    so.out_dir = dir_ + "/spd";
    so.sequences = 1;
    so.frames = 20;
    so.seed = 5;
    so.threads = false;
    sim::synthesizeSpd(so);
    samples_ = dir_ + "/samples";
    dataset::BuildOptions b;
    b.root = so.out_dir;
    b.out_dir = samples_;
    b.queries = dataset::QueryMode::kLabels;
    b.label_point_stats = false;
    dataset::buildDataset(b);
    dataset::QaOptions qo;
    qo.stride = 5;
    dataset::writeQaSet(dataset::SampleSet(samples_), samples_ + "/qa.jsonl", qo);

    const std::string tok = packagePath("config/models/dhvlm_tokenizer/tokenizer.json");
    write(dir_ + "/infra-llm.yaml", backbone("variants-infra-llm", kInfraDepth));
    write(dir_ + "/ego-llm.yaml", backbone("variants-ego-llm", 2));
    write(dir_ + "/infra.yaml",
          "name: variants-infra\nrole: infrastructure\nbackbone: infra-llm.yaml\ntokenizer: " + tok +
              "\nprompt: {max_agents: 8, max_lanes: 4}\nhla: {layers: default, latents: 1}\n"
              "temporal: {window: 5, max_age: 20}\nadvice_max_tokens: 4\n");
    write(dir_ + "/ego.yaml",
          "name: variants-ego\nrole: ego\nbackbone: ego-llm.yaml\ntokenizer: " + tok +
              "\nprompt: {max_agents: 8, max_lanes: 4}\nidle: {heads: 2, guidance_dim: " + std::to_string(kWidth) +
              ", guidance_tokens: 1}\nactivation: {channels: 4}\n");  // the samples' 100 x 100 grid
    // The base recipe: one step per stage, on the tiny configs above.
    write(dir_ + "/base.yaml",
          "variant: {infra_model_config: infra.yaml, ego_model_config: ego.yaml}\n"
          "stage1: {steps: 1, warmup_steps: 0, batch_size: 2, val_samples: 1, max_answer_tokens: 16}\n"
          "stage2: {steps: 1, warmup_steps: 0, batch_size: 2, val_samples: 1}\n"
          "stage3: {steps: 1, warmup_steps: 0, batch_size: 2, val_samples: 1}\n");
    // Stages 1 and 2 of the full method, shared by every stage-3 variant (train_dhvlm re-heads).
    stage1_ = train(1, "base.yaml", "s1");
    stage2_ = train(2, "base.yaml", "s2");
  }
  static void TearDownTestSuite()
  {
    fs::remove_all(dir_);
  }

  // train_dhvlm's run of one stage of `recipe` (relative to dir_) into dir_/out; returns the folder.
  static std::string train(int stage, const std::string& recipe, const std::string& out)
  {
    training::TrainDhvlmOptions o;
    o.stage = stage;
    o.config = dir_ + "/" + recipe;
    o.data = samples_;
    o.out = dir_ + "/" + out;
    o.seed = 7;
    if (stage == 1)
      o.qa = samples_ + "/qa.jsonl";
    if (stage == 3)
    {
      o.infra_dir = stage1_;
      o.ego_dir = stage2_;
    }
    std::ostringstream sout, log;
    const training::TrainDhvlmResult r = training::runTrainDhvlm(o, sout, log);
    EXPECT_TRUE(r.complete) << sout.str();
    return o.out + (stage == 3 ? "" : "/model");
  }

  // A recipe building on base.yaml with `extra` YAML; stage 3 trained; evaluated (cooperative and
  // ego-only) on the split.
  static EvaluatePlanningResult stage3AndEvaluate(const std::string& name, const std::string& extra)
  {
    write(dir_ + "/" + name + ".yaml", "base: base.yaml\n" + extra);
    const std::string out = train(3, name + ".yaml", name);
    EvaluatePlanningOptions o;
    o.sample_dir = samples_;
    o.split = "all";
    o.modes = {Mode::kCooperative, Mode::kEgoOnly};
    o.infra_model = out + "/infra";
    o.ego_model = out + "/ego";
    o.max_samples = 0;  // all 20: the first frames precede the roadside stream
    return runEvaluatePlanning(o);
  }

  // Every declared head has the shape declared (the folder round trip), and the named ones the
  // shapes expected; `absent` names must not be declared.
  static void expectHeads(const model::HeadWeights& h, const std::map<std::string, std::vector<int64_t>>& want,
                          const std::vector<std::string>& absent)
  {
    for (const auto& spec : h.specs())
      EXPECT_EQ(h.at(spec.name).sizes(), torch::IntArrayRef(spec.shape)) << spec.name;
    for (const auto& [name, shape] : want)
    {
      ASSERT_TRUE(h.contains(name)) << name;
      EXPECT_EQ(h.at(name).sizes(), torch::IntArrayRef(shape)) << name;
    }
    for (const auto& name : absent)
      EXPECT_FALSE(h.contains(name)) << name;
  }

  static void expectScored(const EvaluatePlanningResult& r)
  {
    ASSERT_EQ(r.report.modes.size(), 2u);
    for (const ModeResult& m : r.report.modes)
    {
      EXPECT_GT(m.frames, 0u);
      EXPECT_TRUE(std::isfinite(m.metrics.overall().l2_avg));
    }
    EXPECT_GT(r.report.modes[0].guided_frames, 0u);  // the cooperative mode did plan on guidance
  }

  static std::string dir_, samples_, stage1_, stage2_;
};
std::string VariantsTest::dir_, VariantsTest::samples_, VariantsTest::stage1_, VariantsTest::stage2_;

TEST_F(VariantsTest, FullMethodIsHlaOverEightLayersWithIdle)
{
  const EvaluatePlanningResult r = stage3AndEvaluate("full", "");
  expectScored(r);
  EXPECT_EQ(r.info.infra_variant, "infrastructure latent=hla layers=8 qa_level=fundamental+ego");
  EXPECT_EQ(r.info.ego_variant, "ego integration=idle guidance_latent=hla guidance_layers=8 ratio=5");
  EXPECT_EQ(r.info.ratio, 5);  // the folder's (the recipe's stage3 default)
  const auto infra = model::loadInfraModel(r.info.infra_model);
  const auto ego = model::loadEgoModel(r.info.ego_model);
  expectHeads(infra->heads(), {{"hla.queries", {1, kWidth}}, {"hla.layer_logits", {8}}}, {"hla.mlp.fc1.weight"});
  expectHeads(ego->heads(), {{"idle.attn.q.weight", {kWidth, kWidth}}, {"idle.veh_mlp.fc1.weight", {kWidth, kWidth}}},
              {"idle.mlp.fc1.weight"});
}

TEST_F(VariantsTest, LayerSetsOfOneFourAndSixteenLayers)
{
  for (int64_t n : {1, 4, 16})
  {
    const EvaluatePlanningResult r =
        stage3AndEvaluate("layers" + std::to_string(n), "variant: {layers: " + std::to_string(n) + "}\n");
    expectScored(r);
    const auto infra = model::loadInfraModel(r.info.infra_model);
    // defaultLayerSet over taps 0..15 of paper layers 1..16; |S| = 1 is the final layer, tap 16.
    const std::map<int64_t, std::vector<int64_t>> taps = {
        {1, {16}}, {4, {3, 7, 11, 15}}, {16, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15}}};
    EXPECT_EQ(infra->config().hla.layers, taps.at(n)) << n;
    expectHeads(infra->heads(), {{"hla.layer_logits", {n}}}, {});
    const auto ego = model::loadEgoModel(r.info.ego_model);
    EXPECT_EQ(ego->config().guidance_layers, taps.at(n));  // what the codec carries and checks
    EXPECT_NE(r.info.infra_variant.find("layers=" + std::to_string(n) + " "), std::string::npos);
  }
}

TEST_F(VariantsTest, WithoutHlaWithoutIdleAndWithoutBoth)
{
  struct Case
  {
    std::string name, extra;
    bool mlp_latent, mlp_integration;
  };
  for (const Case& c : {Case{"nohla", "variant: {latent: mlp}\n", true, false},
                        Case{"noidle", "variant: {integration: mlp}\n", false, true},
                        Case{"noboth", "variant: {latent: mlp, integration: mlp}\n", true, true}})
  {
    const EvaluatePlanningResult r = stage3AndEvaluate(c.name, c.extra);
    expectScored(r);
    const auto infra = model::loadInfraModel(r.info.infra_model);
    const auto ego = model::loadEgoModel(r.info.ego_model);
    if (c.mlp_latent)
    {
      EXPECT_EQ(infra->config().hla.layers, std::vector<int64_t>{kInfraDepth - 1}) << c.name;
      expectHeads(infra->heads(),
                  {{"hla.mlp.fc1.weight", {kWidth, kWidth}},
                   {"hla.mlp.fc1.bias", {kWidth}},
                   {"hla.mlp.fc2.weight", {kWidth, kWidth}},  // [M * H, D], M = 1
                   {"hla.mlp.fc2.bias", {kWidth}}},
                  {"hla.queries", "hla.layer_logits"});
      EXPECT_EQ(r.info.infra_variant, "infrastructure latent=mlp layers=1 qa_level=fundamental+ego");
    }
    else
      EXPECT_TRUE(infra->heads().contains("hla.queries"));
    if (c.mlp_integration)
      expectHeads(ego->heads(),
                  {{"idle.mlp.fc1.weight", {kWidth, 2 * kWidth}},  // [D, He + Hi]
                   {"idle.mlp.fc1.bias", {kWidth}},
                   {"idle.mlp.fc2.weight", {kWidth, kWidth}},
                   {"idle.mlp.fc2.bias", {kWidth}}},
                  {"idle.attn.q.weight", "idle.veh_mlp.fc1.weight", "idle.adapter.fc1.weight"});
    else
      EXPECT_TRUE(ego->heads().contains("idle.attn.q.weight"));
    EXPECT_EQ(ego->config().variant.guidance_latent, c.mlp_latent ? model::LatentKind::kMlp : model::LatentKind::kHla);
    EXPECT_NE(r.info.ego_variant.find(std::string("integration=") + (c.mlp_integration ? "mlp" : "idle")),
              std::string::npos)
        << r.info.ego_variant;
  }
}

TEST_F(VariantsTest, RatioIsRecordedAndFollowedByTheEvaluation)
{
  for (int ratio : {1, 10})
  {
    const EvaluatePlanningResult r = stage3AndEvaluate(
        "ratio" + std::to_string(ratio), "stage3: {ratio: " + std::to_string(ratio) + ", max_guidance_age_s: 1.0}\n");
    expectScored(r);
    EXPECT_EQ(r.info.ratio, ratio);
    EXPECT_NE(r.info.ego_variant.find("ratio=" + std::to_string(ratio)), std::string::npos);
  }
}

TEST_F(VariantsTest, RatioScheduleGivesTheAgesOfItsDefinition)
{
  // Ten sweeps at 10 Hz; the vehicle frame k pairs with sweep k at the same stamp.
  dataset::SequenceInfo seq;
  for (int i = 0; i < 10; ++i)
    seq.infrastructure_frames.push_back({"f" + std::to_string(i), 100.0 + 0.1 * i});
  const std::map<int, std::vector<int>> want = {
      {1, {0, 0, 0, 0, 0, 0, 0, 0, 0, 0}}, {5, {0, 1, 2, 3, 4, 0, 1, 2, 3, 4}}, {10, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9}}};
  for (const auto& [ratio, ages] : want)
    for (int k = 0; k < 10; ++k)
    {
      dataset::Sample s;
      s.infrastructure_frame_index = k;
      s.vehicle_stamp = 100.0 + 0.1 * k;
      const dataset::GuidanceSlot slot = dataset::scheduledGuidance(s, seq, ratio);
      EXPECT_EQ(k - slot.infrastructure_frame_index, ages[static_cast<size_t>(k)]) << ratio << ":1 sweep " << k;
      EXPECT_NEAR(slot.age_s, 0.1 * ages[static_cast<size_t>(k)], 1e-9) << ratio << ":1 sweep " << k;
    }
}

TEST_F(VariantsTest, QaLevelsChooseTheStageOneTypes)
{
  EXPECT_FALSE(model::qaTypeInLevel("scene_description", model::QaLevel::kNone));
  for (const std::string& t : dataset::qaTypes())
  {
    const bool fundamental = t == "scene_description" || t == "traffic_rules" || t == "presence" || t == "counting";
    EXPECT_EQ(model::qaTypeInLevel(t, model::QaLevel::kFundamental), fundamental) << t;
    EXPECT_TRUE(model::qaTypeInLevel(t, model::QaLevel::kFundamentalEgo)) << t;
  }
  write(dir_ + "/qa_none.yaml", "base: base.yaml\nvariant: {qa_level: none}\n");
  write(dir_ + "/qa_f.yaml", "base: base.yaml\nvariant: {qa_level: fundamental}\n");
  const auto none = model::loadInfraModel(train(1, "qa_none.yaml", "qa_none"));
  EXPECT_EQ(none->config().variant.qa_level, model::QaLevel::kNone);
  const auto f = model::loadInfraModel(train(1, "qa_f.yaml", "qa_f"));
  EXPECT_EQ(f->config().variant.qa_level, model::QaLevel::kFundamental);
  // Untrained (none) is the fresh model of the seed: its backbone differs from the trained one.
  EXPECT_FALSE(torch::equal(none->weights().embed(torch::tensor({5}, torch::kInt64)),
                            f->weights().embed(torch::tensor({5}, torch::kInt64))));
}

TEST_F(VariantsTest, UnknownVariantKeysAreErrorsNamingFileAndKey)
{
  // A model folder: its dhvlm.yaml with the variant line replaced.
  const std::string folder = dir_ + "/badfolder";
  fs::copy(stage1_, folder, fs::copy_options::recursive);
  auto withVariant = [&](const std::string& line)
  {
    std::ifstream in(stage1_ + "/dhvlm.yaml");
    std::ostringstream text;
    for (std::string l; std::getline(in, l);)
      if (l.rfind("variant:", 0) != 0)
        text << l << "\n";
    write(folder + "/dhvlm.yaml", text.str() + line + "\n");
  };
  withVariant("variant: {latent: hla}");
  EXPECT_EQ(errorOf([&] { model::loadInfraModel(folder); }), "(no error)");
  withVariant("variant: {flavour: spicy}");
  EXPECT_EQ(errorOf([&] { model::loadInfraModel(folder); }), folder + "/dhvlm.yaml | variant.flavour");
  // An unknown value, and an ego key in an infrastructure folder.
  withVariant("variant: {latent: transformer}");
  EXPECT_EQ(errorOf([&] { model::loadInfraModel(folder); }), folder + "/dhvlm.yaml | variant.latent");
  withVariant("variant: {integration: mlp}");
  EXPECT_EQ(errorOf([&] { model::loadInfraModel(folder); }), folder + "/dhvlm.yaml | variant.integration");
  // A recipe.
  write(dir_ + "/bad_recipe.yaml", "base: base.yaml\nvariant: {fused: 8}\n");
  EXPECT_EQ(errorOf([&] { training::loadRecipeVariant(dir_ + "/bad_recipe.yaml"); }),
            dir_ + "/bad_recipe.yaml | variant.fused");
  write(dir_ + "/bad_recipe.yaml", "variant: {latent: mlp, layers: 8}\n");
  EXPECT_EQ(errorOf([&] { training::loadRecipeVariant(dir_ + "/bad_recipe.yaml"); }),
            dir_ + "/bad_recipe.yaml | variant.layers");
}

TEST(Recipes, ShippedRecipesAreTheVariantsTheySay)
{
  // Every file of config/recipes reads (stage blocks through their base, the variant block).
  struct Want
  {
    model::LatentKind latent;
    int64_t layers;
    model::IntegrationKind integration;
    model::QaLevel qa;
    int ratio;
  };
  using L = model::LatentKind;
  using I = model::IntegrationKind;
  using Q = model::QaLevel;
  const std::map<std::string, Want> want = {{"full", {L::kHla, 0, I::kIdle, Q::kFundamentalEgo, 5}},
                                            {"hla_1layer", {L::kHla, 1, I::kIdle, Q::kFundamentalEgo, 5}},
                                            {"hla_4layers", {L::kHla, 4, I::kIdle, Q::kFundamentalEgo, 5}},
                                            {"hla_16layers", {L::kHla, 16, I::kIdle, Q::kFundamentalEgo, 5}},
                                            {"no_hla", {L::kMlp, 0, I::kIdle, Q::kFundamentalEgo, 5}},
                                            {"no_idle", {L::kHla, 0, I::kMlp, Q::kFundamentalEgo, 5}},
                                            {"no_both", {L::kMlp, 0, I::kMlp, Q::kFundamentalEgo, 5}},
                                            {"ratio_1", {L::kHla, 0, I::kIdle, Q::kFundamentalEgo, 1}},
                                            {"ratio_10", {L::kHla, 0, I::kIdle, Q::kFundamentalEgo, 10}},
                                            {"qa_none", {L::kHla, 0, I::kIdle, Q::kNone, 5}},
                                            {"qa_fundamental", {L::kHla, 0, I::kIdle, Q::kFundamental, 5}}};
  std::size_t seen = 0;
  for (const auto& e : fs::directory_iterator(packagePath("config/recipes")))
  {
    const std::string name = e.path().stem().string();
    ASSERT_TRUE(want.count(name)) << e.path();
    const Want& w = want.at(name);
    const training::RecipeVariant v = training::loadRecipeVariant(e.path().string());
    EXPECT_EQ(v.latent, w.latent) << name;
    EXPECT_EQ(v.layers, w.layers) << name;
    EXPECT_EQ(v.integration, w.integration) << name;
    EXPECT_EQ(v.qa_level, w.qa) << name;
    EXPECT_EQ(training::loadStageConfig(e.path().string(), 3).ratio, w.ratio) << name;
    // The base's blocks come through: the shipped recipe's stage-1 step count.
    EXPECT_EQ(training::loadStageConfig(e.path().string(), 1).steps, 800) << name;
    if (!v.infra_model_config.empty())
    {
      const model::DhVlmConfig c = model::loadDhVlmConfig(v.infra_model_config);
      model::DhVlmConfig made = c;
      training::applyRecipeVariant(v, made, e.path().string());
      EXPECT_EQ(static_cast<int64_t>(made.hla.layers.size()), w.layers) << name;
    }
    ++seen;
  }
  EXPECT_EQ(seen, want.size());
}

TEST_F(VariantsTest, FolderWithoutVariantIsTheFullMethod)
{
  // The shipped folders predate the variant block.
  const model::DhVlmConfig infra = model::loadDhVlmConfig(packagePath("models/infra-tiny/dhvlm.yaml"));
  const model::DhVlmConfig ego = model::loadDhVlmConfig(packagePath("models/ego-tiny/dhvlm.yaml"));
  EXPECT_EQ(infra.hla.kind, model::LatentKind::kHla);
  EXPECT_EQ(infra.variant.qa_level, model::QaLevel::kFundamentalEgo);
  EXPECT_EQ(infra.hla.layers.size(), 8u);
  EXPECT_EQ(ego.idle.kind, model::IntegrationKind::kIdle);
  EXPECT_EQ(ego.variant.guidance_latent, model::LatentKind::kHla);
  EXPECT_EQ(ego.variant.ratio, 5);
  // Saved again, the block is written and reads back the same.
  const std::string path = dir_ + "/roundtrip.yaml";
  model::saveDhVlmConfig(ego, path, packagePath("models/ego-tiny"), ego.tokenizer);
  const model::DhVlmConfig back = model::loadDhVlmConfig(path);
  EXPECT_EQ(back.variant.ratio, 5);
  EXPECT_EQ(back.idle.kind, model::IntegrationKind::kIdle);
}

}  // namespace
}  // namespace evaluation
}  // namespace dh_vlm
