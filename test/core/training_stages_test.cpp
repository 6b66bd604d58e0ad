// The training stages on a small synthetic sample set with shrunken models: a few steps lower
// each stage's loss on a fixed batch, each stage changes exactly its own parameters, and a run
// stopped and resumed ends bit-identical to one run straight through.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/qa.h"
#include "dh_vlm/sim/synthesize.h"
#include "dh_vlm/training/scene_inputs.h"
#include "dh_vlm/training/stages.h"

namespace dh_vlm
{
namespace training
{
namespace
{
namespace fs = std::filesystem;

std::string tmp(const std::string& name)
{
  return (fs::temp_directory_path() / ("dh_vlm_train_" + name + "_" + std::to_string(::getpid()))).string();
}

model::DhVlmConfig smallConfig(model::Role role)
{
  const std::string dir = std::string(DH_VLM_TEST_DATA_DIR) + "/../../config/models/";
  model::DhVlmConfig c =
      model::loadDhVlmConfig(dir + (role == model::Role::kEgo ? "dhvlm-ego-tiny.yaml" : "dhvlm-infra-tiny.yaml"));
  c.llm.hidden_size = 32;
  c.llm.num_hidden_layers = 3;
  c.llm.num_attention_heads = 2;
  c.llm.num_key_value_heads = 1;
  c.llm.intermediate_size = 64;
  c.hla.layers = model::defaultLayerSet(3);
  c.idle.infra_hidden = 32;
  c.idle.num_heads = 2;
  c.activation.channels = 4;
  c.finalize("smallConfig");
  return c;
}

// Every tensor of a model by name (copies), to compare before and after.
std::map<std::string, torch::Tensor> snapshot(const model::DhVlmModel& m)
{
  std::map<std::string, torch::Tensor> out;
  for (const auto& kv : m.weights().named(".*"))
    out["backbone." + kv.first] = kv.second.detach().clone();
  for (const auto& kv : m.heads().named(".*"))
    out["heads." + kv.first] = kv.second.detach().clone();
  return out;
}

// Names whose tensors differ between two snapshots.
std::set<std::string> changed(const std::map<std::string, torch::Tensor>& a,
                              const std::map<std::string, torch::Tensor>& b)
{
  std::set<std::string> out;
  for (const auto& kv : a)
    if (!torch::equal(kv.second, b.at(kv.first)))
      out.insert(kv.first);
  return out;
}

bool allMatch(const std::set<std::string>& names, const std::string& regex)
{
  const std::regex re(regex);
  for (const auto& n : names)
    if (!std::regex_match(n, re))
    {
      ADD_FAILURE() << n << " changed but is not in " << regex;
      return false;
    }
  return true;
}

StageConfig quickConfig(int stage, int64_t steps)
{
  StageConfig c;
  c.stage = stage;
  c.learning_rate = 3e-3;
  c.warmup_steps = 1;
  c.steps = steps;
  c.batch_size = 4;
  c.checkpoint_every = 100;
  c.log_every = 1;
  c.val_samples = 4;
  c.max_answer_tokens = 24;
  c.seed = 7;
  return c;
}

class StagesTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    root_ = tmp("spd");
    fs::remove_all(root_);
    sim::SynthesisOptions so;
    so.out_dir = root_;
    so.sequences = 1;
    so.frames = 30;
    so.seed = 5;
    so.threads = false;
    sim::synthesizeSpd(so);
    samples_ = tmp("samples");
    fs::remove_all(samples_);
    dataset::BuildOptions o;
    o.root = root_;
    o.out_dir = samples_;
    o.queries = dataset::QueryMode::kLabels;
    o.label_point_stats = false;
    dataset::buildDataset(o);
    dataset::QaOptions qo;
    qo.stride = 3;
    dataset::writeQaSet(dataset::SampleSet(samples_), samples_ + "/qa.jsonl", qo);
    store_ = new SampleStore(loadSampleStore(samples_));
    qa_ = new std::vector<QaItem>(loadQa(samples_ + "/qa.jsonl", *store_));
  }
  static void TearDownTestSuite()
  {
    delete store_;
    delete qa_;
    fs::remove_all(root_);
    fs::remove_all(samples_);
  }

  static std::unique_ptr<model::InfraModel> infra()
  {
    return model::newInfraModel(smallConfig(model::Role::kInfrastructure), "", 3);
  }
  static std::unique_ptr<model::EgoModel> ego()
  {
    return model::newEgoModel(smallConfig(model::Role::kEgo), "", 4);
  }
  static std::vector<std::pair<size_t, size_t>> fixedItems()
  {
    return {store_->all[2], store_->all[9], store_->all[15], store_->all[22]};
  }
  static double stage2Loss(const model::EgoModel& e)
  {
    torch::NoGradGuard ng;
    std::vector<model::ScenePrompt> prompts;
    std::vector<const dataset::Sample*> s;
    for (const auto& i : fixedItems())
    {
      prompts.push_back(e.buildPrompt(egoScene(store_->at(i))));
      s.push_back(&store_->at(i));
    }
    const auto t = planningTargets(s, e.activation().config().cellsY(), e.activation().config().cellsX());
    const auto o = e.trainForward(prompts);
    return waypointLoss(o.ego_only.waypoints, t).item<double>();
  }

  static std::string root_, samples_;
  static SampleStore* store_;
  static std::vector<QaItem>* qa_;
};
std::string StagesTest::root_, StagesTest::samples_;
SampleStore* StagesTest::store_ = nullptr;
std::vector<QaItem>* StagesTest::qa_ = nullptr;

TEST_F(StagesTest, Stage1LowersTheAnswerLossAndTrainsOnlyTheInfrastructureBackboneAndProjectors)
{
  auto m = infra();
  std::vector<QaItem> fixed(qa_->begin(), qa_->begin() + 4);
  auto loss = [&]()
  {
    torch::NoGradGuard ng;
    std::vector<model::ScenePrompt> prompts;
    std::vector<std::vector<int64_t>> appended, answers;
    std::vector<int64_t> begin;
    for (const auto& q : fixed)
    {
      prompts.push_back(m->buildPrompt(infraScene(store_->samples[q.sequence][q.index])));
      const QaTokens t = qaTokens(m->tokenizer(), q, 24);
      std::vector<int64_t> seq = t.question;
      seq.insert(seq.end(), t.answer.begin(), t.answer.end());
      appended.push_back(seq);
      answers.push_back(t.answer);
      begin.push_back(prompts.back().layout.length + static_cast<int64_t>(t.question.size()));
    }
    return lmLoss(m->lmBatch(prompts, appended).logits, begin, answers).item<double>();
  };
  const double before = loss();
  const auto s0 = snapshot(*m);
  const std::string out = tmp("s1");
  fs::remove_all(out);
  Trainer trainer(stageParameters(model::TrainingStage::kInfrastructure, m.get(), nullptr), quickConfig(1, 8), out);
  StageInputs in;
  in.train = store_;
  in.qa = qa_;
  trainStage1(*m, trainer, in);
  EXPECT_LT(loss(), before);
  const auto diff = changed(s0, snapshot(*m));
  EXPECT_TRUE(diff.count("backbone.model.embed_tokens.weight"));
  EXPECT_TRUE(allMatch(diff, "backbone\\..*|heads\\.(agent|lane)_projector\\..*"));
  EXPECT_TRUE(fs::exists(out + "/log.csv"));
  EXPECT_TRUE(fs::exists(out + "/loss.png"));
  EXPECT_TRUE(fs::exists(out + "/checkpoint/state.json"));
  fs::remove_all(out);
}

TEST(QaPool, RepeatsTheListedTypesInFileOrder)
{
  std::vector<QaItem> qa(4);
  qa[0].type = "counting";
  qa[1].type = "recommendation";
  qa[2].type = "presence";
  qa[3].type = "recommendation";
  EXPECT_EQ(qaPool(qa, {}), (std::vector<size_t>{0, 1, 2, 3}));
  EXPECT_EQ(qaPool(qa, {{"recommendation", 3}}), (std::vector<size_t>{0, 1, 1, 1, 2, 3, 3, 3}));
}

TEST_F(StagesTest, RoadsideOnlyCellsAreOccupiedCellsOfRoadsideOnlyAgents)
{
  // One occluded_pedestrian sequence: the roadside labels agents the vehicle does not.
  std::vector<const dataset::Sample*> all;
  for (const auto& i : store_->all)
    all.push_back(&store_->at(i));
  const auto e = ego();
  const int64_t cy = e->activation().config().cellsY(), cx = e->activation().config().cellsX();
  const PlanningTargets t = planningTargets(all, cy, cx);
  // A subset of the occupancy, never empty over the sequence, and empty in the frames without
  // a roadside-only agent.
  EXPECT_EQ((t.roadside_only > t.occupancy).sum().item<int64_t>(), 0);
  EXPECT_GT(t.roadside_only.sum().item<double>(), 0.0);
  for (size_t b = 0; b < all.size(); ++b)
  {
    bool any = false;
    for (const auto& a : all[b]->agents)
      any = any || a.seen_by == dataset::kSeenByInfrastructure;
    if (!any)
    {
      EXPECT_EQ(t.roadside_only[static_cast<int64_t>(b)].sum().item<double>(), 0.0) << b;
    }
  }
}

TEST_F(StagesTest, SomeOccludedPedestrianFramesHaveARoadsideOnlyAgentOnTheEgosRoad)
{
  // In this short sequence the hidden pedestrian, still on the kerb, comes within 4-6 m of
  // where the ego would drive: at 6 m some frames, not all, are flagged; a wider radius flags
  // a superset; and the targets carry the flag.
  std::vector<const dataset::Sample*> all;
  size_t flagged = 0;
  for (const auto& i : store_->all)
  {
    const dataset::Sample& s = store_->at(i);
    all.push_back(&s);
    const bool near = roadsideOnPath(s, 6.0);
    flagged += near ? 1 : 0;
    if (near)
    {
      EXPECT_TRUE(roadsideOnPath(s, 12.0)) << s.vehicle_frame;
    }
  }
  EXPECT_GT(flagged, 0u);
  EXPECT_LT(flagged, all.size());
  const auto e = ego();
  const int64_t cy = e->activation().config().cellsY(), cx = e->activation().config().cellsX();
  EXPECT_EQ(planningTargets(all, cy, cx, 6.0).roadside_on_path.sum().item<double>(), static_cast<double>(flagged));
  EXPECT_EQ(planningTargets(all, cy, cx).roadside_on_path.sum().item<double>(), 0.0);  // radius 0: off
}

TEST_F(StagesTest, Stage2LowersThePlanningLossAndLeavesTheLatentPathAlone)
{
  auto m = ego();
  const double before = stage2Loss(*m);
  const auto s0 = snapshot(*m);
  const std::string out = tmp("s2");
  fs::remove_all(out);
  Trainer trainer(stageParameters(model::TrainingStage::kEgo, nullptr, m.get()), quickConfig(2, 10), out);
  StageInputs in;
  in.train = store_;
  trainStage2(*m, trainer, in);
  EXPECT_LT(stage2Loss(*m), before);
  const auto diff = changed(s0, snapshot(*m));
  EXPECT_TRUE(diff.count("heads.planner.fc2.weight"));
  EXPECT_TRUE(allMatch(diff, "backbone\\..*|heads\\.((agent|lane)_projector|planner|activation)\\..*"));
  fs::remove_all(out);
}

TEST_F(StagesTest, Stage3TrainsHlaTemporalIdleAndTheQueryWithBothBackbonesFrozen)
{
  auto i = infra();
  auto e = ego();
  initPlanningQuery(*e);
  const auto si = snapshot(*i), se = snapshot(*e);
  StageConfig c = quickConfig(3, 10);
  const InfraTapCache cache(*i, *store_, c.ratio);
  ASSERT_GT(cache.size(), 0u);
  const auto items = cooperativeItems(*store_, cache, c.ratio, c.max_guidance_age_s);
  ASSERT_GE(items.size(), 4u);
  const std::vector<std::pair<size_t, size_t>> fixed(items.begin(), items.begin() + 4);
  auto loss = [&]()
  {
    torch::NoGradGuard ng;
    std::vector<model::ScenePrompt> prompts;
    std::vector<const dataset::Sample*> s;
    for (const auto& it : fixed)
    {
      prompts.push_back(e->buildPrompt(egoScene(store_->at(it))));
      s.push_back(&store_->at(it));
    }
    const auto t = planningTargets(s, e->activation().config().cellsY(), e->activation().config().cellsX());
    const torch::Tensor z = guidanceLatents(*i, cache, *store_, fixed, c.ratio, c.max_guidance_age_s);
    return waypointLoss(e->trainForward(prompts, z).cooperative.waypoints, t).item<double>();
  };
  const double before = loss();
  const std::string out = tmp("s3");
  fs::remove_all(out);
  Trainer trainer(stageParameters(model::TrainingStage::kLatent, i.get(), e.get()), c, out);
  StageInputs in;
  in.train = store_;
  trainStage3(*i, *e, trainer, in);
  EXPECT_LT(loss(), before);
  const auto di = changed(si, snapshot(*i));
  const auto de = changed(se, snapshot(*e));
  EXPECT_TRUE(allMatch(di, "heads\\.(hla|temporal)\\..*"));
  EXPECT_TRUE(allMatch(de, "heads\\.(idle|plan_query|coop_residual)\\..*"));
  EXPECT_TRUE(de.count("heads.coop_residual.plan.weight"));
  EXPECT_TRUE(de.count("heads.plan_query.embedding"));
  EXPECT_FALSE(de.empty());
  fs::remove_all(out);
}

TEST_F(StagesTest, Stage3PlannerFineTuningIsOptInAndOnlyInStage3)
{
  auto i = infra();
  auto e = ego();
  auto names = [](const std::vector<NamedTensor>& p)
  {
    std::set<std::string> out;
    for (const auto& t : p)
      out.insert(t.name);
    return out;
  };
  const auto paper = names(stageParameters(model::TrainingStage::kLatent, i.get(), e.get()));
  const auto tuned = names(stageParameters(model::TrainingStage::kLatent, i.get(), e.get(), true));
  EXPECT_FALSE(paper.count("ego.heads.planner.fc2.weight"));
  EXPECT_TRUE(tuned.count("ego.heads.planner.fc2.weight"));
  EXPECT_TRUE(tuned.count("ego.heads.idle.veh_mlp.fc1.weight"));
  EXPECT_GT(tuned.size(), paper.size());
  EXPECT_FALSE(tuned.count("ego.backbone.model.embed_tokens.weight"));
  EXPECT_THROW(stageParameters(model::TrainingStage::kEgo, nullptr, e.get(), true), Error);
}

TEST_F(StagesTest, ResumeContinuesBitIdentically)
{
  const std::string a = tmp("resume_a"), b = tmp("resume_b");
  fs::remove_all(a);
  fs::remove_all(b);
  const StageConfig c = quickConfig(2, 6);
  StageInputs in;
  in.train = store_;
  auto straight = ego();
  {
    Trainer t(stageParameters(model::TrainingStage::kEgo, nullptr, straight.get()), c, a);
    trainStage2(*straight, t, in);
  }
  auto resumed = ego();
  {
    Trainer t(stageParameters(model::TrainingStage::kEgo, nullptr, resumed.get()), c, b);
    t.stopAt(3);
    trainStage2(*resumed, t, in);
    EXPECT_EQ(t.step(), 3);
    EXPECT_FALSE(t.complete());
  }
  auto again = ego();  // a new process: fresh model, state from the checkpoint only
  {
    Trainer t(stageParameters(model::TrainingStage::kEgo, nullptr, again.get()), c, b);
    t.resume();
    EXPECT_EQ(t.step(), 3);
    trainStage2(*again, t, in);
    EXPECT_TRUE(t.complete());
  }
  EXPECT_TRUE(changed(snapshot(*straight), snapshot(*again)).empty());
  EXPECT_FALSE(changed(snapshot(*straight), snapshot(*ego())).empty());  // it did train
  // The logs agree too, step and loss column for column.
  auto losses = [](const std::string& dir)
  {
    std::ifstream in(dir + "/log.csv");
    std::vector<std::string> rows;
    std::string line;
    while (std::getline(in, line))
      rows.push_back(line.substr(0, line.find(",grad_norm") == std::string::npos ? line.size() : line.find(",grad")));
    return rows;
  };
  const auto la = losses(a), lb = losses(b);
  ASSERT_EQ(la.size(), lb.size());
  for (size_t r = 1; r < la.size(); ++r)
  {
    // step,items,lr,loss,...: compare the first four fields.
    auto head = [](const std::string& s)
    {
      size_t p = 0;
      for (int k = 0; k < 4; ++k)
        p = s.find(',', p + 1);
      return s.substr(0, p);
    };
    EXPECT_EQ(head(la[r]), head(lb[r]));
  }
  // A checkpoint of another run shape is refused.
  StageConfig other = c;
  other.batch_size = 2;
  auto m = ego();
  Trainer t(stageParameters(model::TrainingStage::kEgo, nullptr, m.get()), other, b);
  EXPECT_THROW(t.resume(), Error);
  fs::remove_all(a);
  fs::remove_all(b);
}

}  // namespace
}  // namespace training
}  // namespace dh_vlm
