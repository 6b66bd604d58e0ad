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
// The flags fill training::TrainDhvlmOptions; the run is runTrainDhvlm
// (include/dh_vlm/training/train_dhvlm_run.h).
#include <unistd.h>

#include <cstdlib>
#include <iostream>
#include <string>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/runtime.h"
#include "dh_vlm/training/train_dhvlm_run.h"

namespace training = dh_vlm::training;

int main(int argc, char** argv)
{
  CLI::App app(
      "Trains DH-VLM: stage 1 infrastructure LM on the QA set, stage 2 ego planning, stage 3 HLA + G + "
      "IDLE with both backbones frozen. Checkpoints every N steps; --resume continues bit-identically.",
      "train_dhvlm");
  dh_vlm::tools::configureApp(app);
  training::TrainDhvlmOptions o;
  int stage = 0;
  unsigned long long seed = 0;
  long long steps = 0;
  int threads = 2;
  app.add_option("--stage", stage, "1, 2 or 3")->check(CLI::Range(1, 3));
  app.add_option("--config", o.config, "training config (config/training/*.yaml)");
  app.add_option("--data", o.data, "training sample set (build_dataset output)")->required();
  app.add_option("--val-data", o.val_data, "validation sample set");
  app.add_option("--qa", o.qa, "stage 1: QA set of --data (make_qa output)");
  app.add_option("--val-qa", o.val_qa, "stage 1: QA set of --val-data");
  app.add_option("--out", o.out, "output folder (model, checkpoint, logs)");
  app.add_option("--model-config", o.model_config,
                 "stages 1, 2: our model YAML of a fresh model (default: config/models/dhvlm-infra-tiny.yaml or "
                 "dhvlm-ego-tiny.yaml)");
  app.add_option("--init", o.init, "stages 1, 2: start from this model folder instead of a fresh model");
  app.add_option("--llm", o.llm, "stages 1, 2: Hugging Face Qwen2 folder as the fresh model's backbone");
  app.add_option("--tokenizer", o.tokenizer, "tokenizer.json replacing the model config's");
  app.add_option("--infra", o.infra_dir, "stage 3: infrastructure model folder (stage 1 output)");
  app.add_option("--ego", o.ego_dir, "stage 3: ego model folder (stage 2 output)");
  app.add_option("--seed", seed, "seed of a fresh model's weights");
  app.add_option("--steps", steps, "override the config's step count")->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "compute threads")->check(CLI::Range(1, 256));
  app.add_flag("--resume", o.resume, "continue from OUT/checkpoint");
  long long stop_after = 0;
  app.add_option("--stop-after", stop_after,
                 "end this run after N more steps with a checkpoint (resume later with --resume)")
      ->check(CLI::PositiveNumber);
  app.add_option("--write-corpus", o.corpus, "write the tokenizer corpus of --data (and --qa) to FILE and exit");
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
  o.stage = stage;
  o.seed = seed;
  o.steps = steps;
  o.stop_after = stop_after;
  try
  {
    training::runTrainDhvlm(o, std::cout, std::cerr);
  }
  catch (const std::exception& e)
  {
    std::cerr << "train_dhvlm: "
              << dh_vlm::tools::flagMessage(e, {{"stage, config and output folder", "--stage/--config/--out"},
                                                {"QA set", "--qa"},
                                                {"stage 3 models", "--infra/--ego"},
                                                {"tokenizer", "--tokenizer"}})
              << "\n";
    return 1;
  }
  return 0;
}
