// train_dhvlm: the three training stages of DH-VLM (include/dh_vlm/training/stages.h) over
// build_dataset sample sets and make_qa's QA set, with checkpoints and --resume.
//
//   stage 1 (infrastructure LM on the QA set):
//     rosrun dh_vlm train_dhvlm --stage 1 --config config/training/tiny.yaml --data SAMPLES
//         --qa qa.jsonl [--val-data VAL --val-qa val.jsonl] --out OUT1
//         [--model-config config/models/dhvlm-infra-tiny.yaml | --init MODEL_DIR] [--llm QWEN_DIR]
//         [--tokenizer tokenizer.json] [--resume]
//   stage 2 (ego planning):  --stage 2 ... --out OUT2 [--model-config ...dhvlm-ego-tiny.yaml | --init DIR]
//   stage 3 (latent path):   --stage 3 ... --infra OUT1/model --ego OUT2/model --out OUT3
// Outputs: OUT/model (stages 1, 2) or OUT/infra + OUT/ego (stage 3), model folders
// (model_folder.h); OUT/checkpoint, OUT/log.csv, OUT/val.csv, OUT/loss.png (trainer.h).
//   --write-corpus FILE: writes the tokenizer corpus instead (the prompts' text of every sample
//   in both roles and the QA questions and answers) and exits.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <regex>
#include <string>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/training/scene_inputs.h"
#include "dh_vlm/training/stages.h"

namespace fs = std::filesystem;
namespace model = dh_vlm::model;
namespace training = dh_vlm::training;

namespace
{
// The prompt text with the "<agents:N>" / "<lanes:N>" markers taken out.
std::string promptText(const model::ScenePrompt& p)
{
  return std::regex_replace(p.text, std::regex("<(agents|lanes):[0-9]+>"), "");
}

void writeCorpus(const std::string& path, const training::SampleStore& store, const std::string& qa_path,
                 const model::DhVlmConfig& infra_cfg, const model::DhVlmConfig& ego_cfg)
{
  const dh_vlm::text::Tokenizer tok = dh_vlm::text::Tokenizer::fromFile(ego_cfg.tokenizer);
  const model::PromptBuilder infra(model::Role::kInfrastructure, tok, infra_cfg.prompt);
  const model::PromptBuilder ego(model::Role::kEgo, tok, ego_cfg.prompt);
  std::ofstream out(path);
  if (!out)
    throw dh_vlm::Error(path, "", "cannot write");
  size_t prompts = 0, qa = 0;
  for (const auto& i : store.all)
  {
    const auto& s = store.at(i);
    out << promptText(ego.build(training::egoScene(s))) << "\n";
    ++prompts;
    if (s.infrastructure_frame_index >= 0)
    {
      out << promptText(infra.build(training::infraScene(s))) << "\n";
      ++prompts;
    }
  }
  if (!qa_path.empty())
    for (const auto& q : training::loadQa(qa_path, store))
    {
      out << q.question << "\n" << q.answer << "<|im_end|>\n";
      ++qa;
    }
  std::cout << "train_dhvlm: wrote " << path << " (" << prompts << " prompts, " << qa << " QA pairs)\n";
}

model::DhVlmConfig configFor(const std::string& path, const std::string& tokenizer, const std::string& fallback)
{
  model::DhVlmConfig c = model::loadDhVlmConfig(path.empty() ? dh_vlm::findPackagePath(fallback, "") : path);
  if (!tokenizer.empty())
  {
    if (!fs::exists(tokenizer))
      throw dh_vlm::Error(tokenizer, "--tokenizer", "no such file");
    c.tokenizer = fs::absolute(tokenizer).string();
  }
  return c;
}
}  // namespace

int main(int argc, char** argv)
{
  CLI::App app(
      "Trains DH-VLM: stage 1 infrastructure LM on the QA set, stage 2 ego planning, stage 3 HLA + G + "
      "IDLE with both backbones frozen. Checkpoints every N steps; --resume continues bit-identically.",
      "train_dhvlm");
  dh_vlm::tools::configureApp(app);
  int stage = 0;
  std::string config, data, val_data, qa, val_qa, out, model_config, init, llm, tokenizer, infra_dir, ego_dir, corpus;
  bool resume = false;
  unsigned long long seed = 0;
  long long steps = 0;
  int threads = 2;
  app.add_option("--stage", stage, "1, 2 or 3")->check(CLI::Range(1, 3));
  app.add_option("--config", config, "training config (config/training/*.yaml)");
  app.add_option("--data", data, "training sample set (build_dataset output)")->required();
  app.add_option("--val-data", val_data, "validation sample set");
  app.add_option("--qa", qa, "stage 1: QA set of --data (make_qa output)");
  app.add_option("--val-qa", val_qa, "stage 1: QA set of --val-data");
  app.add_option("--out", out, "output folder (model, checkpoint, logs)");
  app.add_option("--model-config", model_config,
                 "stages 1, 2: our model YAML of a fresh model (default: config/models/dhvlm-infra-tiny.yaml or "
                 "dhvlm-ego-tiny.yaml)");
  app.add_option("--init", init, "stages 1, 2: start from this model folder instead of a fresh model");
  app.add_option("--llm", llm, "stages 1, 2: Hugging Face Qwen2 folder as the fresh model's backbone");
  app.add_option("--tokenizer", tokenizer, "tokenizer.json replacing the model config's");
  app.add_option("--infra", infra_dir, "stage 3: infrastructure model folder (stage 1 output)");
  app.add_option("--ego", ego_dir, "stage 3: ego model folder (stage 2 output)");
  app.add_option("--seed", seed, "seed of a fresh model's weights");
  app.add_option("--steps", steps, "override the config's step count")->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "compute threads")->check(CLI::Range(1, 256));
  app.add_flag("--resume", resume, "continue from OUT/checkpoint");
  long long stop_after = 0;
  app.add_option("--stop-after", stop_after,
                 "end this run after N more steps with a checkpoint (resume later with --resume)")
      ->check(CLI::PositiveNumber);
  app.add_option("--write-corpus", corpus, "write the tokenizer corpus of --data (and --qa) to FILE and exit");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  // libgomp spins in its barriers by default; on a loaded 2-core host a spinning thread steals
  // the core its partner needs (75 % of a stage-2 profile was spin-waiting, 6x slower). The
  // policy is read when libgomp loads, so set it and start again.
  if (std::getenv("OMP_WAIT_POLICY") == nullptr)
  {
    setenv("OMP_WAIT_POLICY", "PASSIVE", 1);
    execv("/proc/self/exe", argv);
  }
  // Training's matrix products run in libtorch's BLAS: keep its threads (no single-threaded
  // OpenBLAS re-exec as the inference tools do).
  dh_vlm::nn::setComputeThreads(threads);
  try
  {
    const training::SampleStore train = training::loadSampleStore(data);
    if (!corpus.empty())
    {
      writeCorpus(corpus, train, qa, configFor("", tokenizer, "config/models/dhvlm-infra-tiny.yaml"),
                  configFor("", tokenizer, "config/models/dhvlm-ego-tiny.yaml"));
      return 0;
    }
    if (stage == 0 || config.empty() || out.empty())
      throw dh_vlm::Error("", "--stage/--config/--out", "required for training");
    training::StageConfig sc = training::loadStageConfig(config, stage);
    if (steps > 0)
    {
      sc.steps = steps;
      sc.warmup_steps = std::min(sc.warmup_steps, sc.steps);
    }
    std::unique_ptr<training::SampleStore> val;
    if (!val_data.empty())
      val = std::make_unique<training::SampleStore>(training::loadSampleStore(val_data));
    std::vector<training::QaItem> qa_items, val_qa_items;
    training::StageInputs in;
    in.train = &train;
    in.val = val.get();
    std::unique_ptr<model::InfraModel> infra;
    std::unique_ptr<model::EgoModel> ego;
    if (stage == 1)
    {
      if (qa.empty())
        throw dh_vlm::Error("", "--qa", "stage 1 needs the QA set");
      qa_items = training::loadQa(qa, train);
      if (!val_qa.empty() && val)
        val_qa_items = training::loadQa(val_qa, *val);
      in.qa = &qa_items;
      in.val_qa = &val_qa_items;
      infra = init.empty() ? model::newInfraModel(
                                 configFor(model_config, tokenizer, "config/models/dhvlm-infra-tiny.yaml"), llm, seed)
                           : model::loadInfraModel(init);
    }
    else if (stage == 2)
    {
      ego = init.empty()
                ? model::newEgoModel(configFor(model_config, tokenizer, "config/models/dhvlm-ego-tiny.yaml"), llm, seed)
                : model::loadEgoModel(init);
    }
    else
    {
      if (infra_dir.empty() || ego_dir.empty())
        throw dh_vlm::Error("", "--infra/--ego", "stage 3 needs both model folders");
      infra = model::loadInfraModel(infra_dir);
      ego = model::loadEgoModel(ego_dir);
      training::initPlanningQuery(*ego);
    }
    const auto stage_enum = static_cast<model::TrainingStage>(stage);
    std::vector<training::NamedTensor> params =
        training::stageParameters(stage_enum, infra.get(), ego.get(), sc.train_planner);
    int64_t trained = 0;
    for (const auto& p : params)
      trained += p.tensor.numel();
    training::Trainer trainer(std::move(params), sc, out);
    if (resume)
      trainer.resume();
    if (stop_after > 0)
      trainer.stopAt(trainer.step() + stop_after);
    std::cerr << "train_dhvlm: stage " << stage << ", " << trained << " trainable parameters, steps " << trainer.step()
              << " -> " << sc.steps << ", batch " << sc.batch_size << ", " << train.all.size() << " samples\n";
    const auto t0 = std::chrono::steady_clock::now();
    if (stage == 1)
      training::trainStage1(*infra, trainer, in);
    else if (stage == 2)
      training::trainStage2(*ego, trainer, in);
    else
      training::trainStage3(*infra, *ego, trainer, in);
    if (!trainer.complete())
    {
      trainer.writeLossCurve();
      std::cout << "train_dhvlm: stage " << stage << " stopped at step " << trainer.step() << " of " << sc.steps
                << " with a checkpoint in " << out << "/checkpoint (continue with --resume)\n";
      return 0;
    }
    if (stage == 3)
    {
      ego->setGuidanceSource(infra->fingerprint(), infra->config().hla.layers);
      model::saveModelFolder(*infra, out + "/infra");
      model::saveModelFolder(*ego, out + "/ego");
    }
    else
      model::saveModelFolder(stage == 1 ? static_cast<const model::DhVlmModel&>(*infra) : *ego, out + "/model");
    trainer.writeLossCurve();
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << "train_dhvlm: stage " << stage << " done at step " << trainer.step() << " in " << s << " s; last loss "
              << trainer.recentLoss() << "; wrote " << out << "\n";
  }
  catch (const std::exception& e)
  {
    std::cerr << "train_dhvlm: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
