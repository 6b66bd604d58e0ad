// The train_dhvlm tool's run (train_dhvlm_run.h).
#include "dh_vlm/training/train_dhvlm_run.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <regex>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/training/scene_inputs.h"
#include "dh_vlm/training/stages.h"

namespace dh_vlm
{
namespace training
{
namespace
{
namespace fs = std::filesystem;

// The prompt text with the "<agents:N>" / "<lanes:N>" markers taken out.
std::string promptText(const model::ScenePrompt& p)
{
  return std::regex_replace(p.text, std::regex("<(agents|lanes):[0-9]+>"), "");
}

void writeCorpus(const std::string& path, const SampleStore& store, const std::string& qa_path,
                 const model::DhVlmConfig& infra_cfg, const model::DhVlmConfig& ego_cfg, TrainDhvlmResult& result)
{
  const text::Tokenizer tok = text::Tokenizer::fromFile(ego_cfg.tokenizer);
  const model::PromptBuilder infra(model::Role::kInfrastructure, tok, infra_cfg.prompt);
  const model::PromptBuilder ego(model::Role::kEgo, tok, ego_cfg.prompt);
  std::ofstream out(path);
  if (!out)
    throw Error(path, "", "cannot write");
  for (const auto& i : store.all)
  {
    const auto& s = store.at(i);
    out << promptText(ego.build(egoScene(s))) << "\n";
    ++result.corpus_prompts;
    if (s.infrastructure_frame_index >= 0)
    {
      out << promptText(infra.build(infraScene(s))) << "\n";
      ++result.corpus_prompts;
    }
  }
  if (!qa_path.empty())
    for (const auto& q : loadQa(qa_path, store))
    {
      out << q.question << "\n" << q.answer << "<|im_end|>\n";
      ++result.corpus_qa;
    }
}

model::DhVlmConfig configFor(const std::string& path, const std::string& tokenizer, const std::string& fallback)
{
  model::DhVlmConfig c = model::loadDhVlmConfig(path.empty() ? findPackagePath(fallback, "") : path);
  if (!tokenizer.empty())
  {
    if (!fs::exists(tokenizer))
      throw Error(tokenizer, "tokenizer", "no such file");
    c.tokenizer = fs::absolute(tokenizer).string();
  }
  return c;
}

// The QA pairs of a stage-1 level (model::qaTypeInLevel).
std::vector<QaItem> qaOfLevel(std::vector<QaItem> items, model::QaLevel level)
{
  items.erase(
      std::remove_if(items.begin(), items.end(), [&](const QaItem& q) { return !model::qaTypeInLevel(q.type, level); }),
      items.end());
  return items;
}

// The models a stage trains: fresh, from a folder, or (stage 3) both stages' outputs.
struct StageModels
{
  std::unique_ptr<model::InfraModel> infra;
  std::unique_ptr<model::EgoModel> ego;
};

// A fresh model of the recipe's variant.
model::DhVlmConfig freshConfig(const TrainDhvlmOptions& o, const RecipeVariant& v, const std::string& recipe_config,
                               const std::string& fallback)
{
  model::DhVlmConfig c = configFor(o.model_config.empty() ? recipe_config : o.model_config, o.tokenizer, fallback);
  applyRecipeVariant(v, c, o.config);
  return c;
}

StageModels stageModels(const TrainDhvlmOptions& o, const RecipeVariant& v)
{
  StageModels m;
  if (o.stage == 1)
    m.infra = o.init.empty()
                  ? model::newInfraModel(freshConfig(o, v, v.infra_model_config, "config/models/dhvlm-infra-tiny.yaml"),
                                         o.llm, o.seed)
                  : model::loadInfraModel(o.init);
  else if (o.stage == 2)
    m.ego = o.init.empty()
                ? model::newEgoModel(freshConfig(o, v, v.ego_model_config, "config/models/dhvlm-ego-tiny.yaml"), o.llm,
                                     o.seed)
                : model::loadEgoModel(o.init);
  else
  {
    if (o.infra_dir.empty() || o.ego_dir.empty())
      throw Error("", "stage 3 models", "stage 3 needs both model folders");
    m.infra = model::loadInfraModel(o.infra_dir);
    m.ego = model::loadEgoModel(o.ego_dir);
    // The modules stage 3 trains (HLA or its MLP, IDLE or its MLP) are made here as the recipe
    // says, over the stage-1 / stage-2 backbones and their trained heads: one pair of stage-1 and
    // stage-2 models serves every latent and integration variant.
    model::DhVlmConfig ic = m.infra->config();
    applyRecipeVariant(v, ic, o.config);
    ic.variant.qa_level = m.infra->config().variant.qa_level;  // what stage 1 trained on
    if (ic.hla.kind != m.infra->config().hla.kind || ic.hla.layers != m.infra->config().hla.layers)
      m.infra = model::reheadInfraModel(std::move(m.infra), ic, o.seed);
    model::DhVlmConfig ec = m.ego->config();
    applyRecipeVariant(v, ec, o.config);
    if (ec.idle.kind != m.ego->config().idle.kind)
      m.ego = model::reheadEgoModel(std::move(m.ego), ec, o.seed);
    initPlanningQuery(*m.ego);
  }
  return m;
}

// The trained models' folders under OUT.
void saveModels(const TrainDhvlmOptions& o, const StageModels& m, const StageConfig& sc)
{
  if (o.stage == 3)
  {
    m.ego->setGuidanceSource(m.infra->fingerprint(), m.infra->config().hla.layers);
    m.ego->setTrainedVariant(m.infra->config().variant.latent, sc.ratio);
    model::saveModelFolder(*m.infra, o.out + "/infra");
    model::saveModelFolder(*m.ego, o.out + "/ego");
  }
  else
    model::saveModelFolder(o.stage == 1 ? static_cast<const model::DhVlmModel&>(*m.infra) : *m.ego, o.out + "/model");
}
}  // namespace

TrainDhvlmResult runTrainDhvlm(const TrainDhvlmOptions& o, std::ostream& out, std::ostream& log)
{
  TrainDhvlmResult result;
  const SampleStore train = loadSampleStore(o.data);
  if (!o.corpus.empty())
  {
    writeCorpus(o.corpus, train, o.qa, configFor("", o.tokenizer, "config/models/dhvlm-infra-tiny.yaml"),
                configFor("", o.tokenizer, "config/models/dhvlm-ego-tiny.yaml"), result);
    out << "train_dhvlm: wrote " << o.corpus << " (" << result.corpus_prompts << " prompts, " << result.corpus_qa
        << " QA pairs)\n";
    return result;
  }
  if (o.stage < 1 || o.stage > 3 || o.config.empty() || o.out.empty())
    throw Error("", "stage, config and output folder", "required for training");
  StageConfig sc = loadStageConfig(o.config, o.stage);
  const RecipeVariant variant = loadRecipeVariant(o.config);
  if (o.steps > 0)
  {
    sc.steps = o.steps;
    sc.warmup_steps = std::min(sc.warmup_steps, sc.steps);
  }
  std::unique_ptr<SampleStore> val;
  if (!o.val_data.empty())
    val = std::make_unique<SampleStore>(loadSampleStore(o.val_data));
  std::vector<QaItem> qa_items, val_qa_items;
  StageInputs in;
  in.train = &train;
  in.val = val.get();
  if (o.stage == 1 && variant.qa_level != model::QaLevel::kNone)
  {
    if (o.qa.empty())
      throw Error("", "QA set", "stage 1 needs the QA set");
    qa_items = qaOfLevel(loadQa(o.qa, train), variant.qa_level);
    if (!o.val_qa.empty() && val)
      val_qa_items = qaOfLevel(loadQa(o.val_qa, *val), variant.qa_level);
    if (variant.qa_level != model::QaLevel::kNone && qa_items.empty())
      throw Error(o.qa, "QA set", std::string("no pair of level ") + model::qaLevelName(variant.qa_level));
    in.qa = &qa_items;
    in.val_qa = &val_qa_items;
  }
  const StageModels m = stageModels(o, variant);
  if (o.stage == 1 && variant.qa_level == model::QaLevel::kNone)
  {
    // Table 3's "no QA": the infrastructure model goes to stage 3 as made, without stage 1.
    saveModels(o, m, sc);
    result.complete = true;
    out << "train_dhvlm: stage 1 with qa_level none trains nothing; wrote the fresh model to " << o.out << "/model\n";
    return result;
  }
  std::vector<NamedTensor> params =
      stageParameters(static_cast<model::TrainingStage>(o.stage), m.infra.get(), m.ego.get(), sc.train_planner);
  for (const auto& p : params)
    result.trainable_parameters += p.tensor.numel();
  Trainer trainer(std::move(params), sc, o.out);
  if (o.resume)
    trainer.resume();
  if (o.stop_after > 0)
    trainer.stopAt(trainer.step() + o.stop_after);
  result.first_step = trainer.step();
  result.total_steps = sc.steps;
  log << "train_dhvlm: stage " << o.stage << ", " << result.trainable_parameters << " trainable parameters, steps "
      << trainer.step() << " -> " << sc.steps << ", batch " << sc.batch_size << ", " << train.all.size()
      << " samples\n";
  const auto t0 = std::chrono::steady_clock::now();
  if (o.stage == 1)
    trainStage1(*m.infra, trainer, in);
  else if (o.stage == 2)
    trainStage2(*m.ego, trainer, in);
  else
    trainStage3(*m.infra, *m.ego, trainer, in);
  result.last_step = trainer.step();
  result.complete = trainer.complete();
  result.recent_loss = trainer.recentLoss();
  if (!result.complete)
  {
    trainer.writeLossCurve();
    out << "train_dhvlm: stage " << o.stage << " stopped at step " << trainer.step() << " of " << sc.steps
        << " with a checkpoint in " << o.out << "/checkpoint (continue with --resume)\n";
    return result;
  }
  saveModels(o, m, sc);
  trainer.writeLossCurve();
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  out << "train_dhvlm: stage " << o.stage << " done at step " << trainer.step() << " in " << result.seconds
      << " s; last loss " << trainer.recentLoss() << "; wrote " << o.out << "\n";
  return result;
}

}  // namespace training
}  // namespace dh_vlm
