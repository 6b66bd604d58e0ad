// runTrainDhvlm (the train_dhvlm tool's run) on a small synthetic sample set: stage 2 of the
// tiny ego for two steps, stopped after one with a checkpoint and resumed to the end (the model
// folder written only then); the tokenizer corpus with its line counts; and the refusals,
// each naming the field that is wrong.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/qa.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/sim/synthesize.h"
#include "dh_vlm/training/train_dhvlm_run.h"

namespace dh_vlm
{
namespace training
{
namespace
{
namespace fs = std::filesystem;

std::string tmp(const std::string& name)
{
  return (fs::temp_directory_path() / ("dh_vlm_trainrun_" + name + "_" + std::to_string(::getpid()))).string();
}

class TrainDhvlmRunTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    root_ = tmp("spd");
    sim::SynthesisOptions so;
    so.out_dir = root_;
    so.sequences = 1;
    so.frames = 20;
    so.seed = 3;
    so.threads = false;
    sim::synthesizeSpd(so);
    samples_ = tmp("samples");
    dataset::BuildOptions b;
    b.root = root_;
    b.out_dir = samples_;
    b.queries = dataset::QueryMode::kLabels;
    b.label_point_stats = false;
    dataset::buildDataset(b);
    dataset::QaOptions qo;
    qo.stride = 5;
    qa_stats_ = dataset::writeQaSet(dataset::SampleSet(samples_), samples_ + "/qa.jsonl", qo);
    config_ = tmp("stage.yaml");
    std::ofstream(config_) << "stage2:\n  steps: 2\n  warmup_steps: 1\n  batch_size: 2\n  checkpoint_every: 1\n"
                              "  log_every: 1\n  validate_every: 100\n  val_samples: 2\n";
  }
  static void TearDownTestSuite()
  {
    fs::remove_all(root_);
    fs::remove_all(samples_);
    fs::remove(config_);
  }

  static std::string fieldOf(const TrainDhvlmOptions& o)
  {
    std::ostringstream out, log;
    try
    {
      runTrainDhvlm(o, out, log);
    }
    catch (const Error& e)
    {
      return e.field();
    }
    return "(no error)";
  }

  static std::string root_, samples_, config_;
  static dataset::QaStats qa_stats_;
};
std::string TrainDhvlmRunTest::root_, TrainDhvlmRunTest::samples_, TrainDhvlmRunTest::config_;
dataset::QaStats TrainDhvlmRunTest::qa_stats_;

TEST_F(TrainDhvlmRunTest, Stage2StopsWithACheckpointAndResumesToTheEnd)
{
  TrainDhvlmOptions o;
  o.stage = 2;
  o.config = config_;
  o.data = samples_;
  o.out = tmp("out");
  o.seed = 4;
  o.stop_after = 1;
  std::ostringstream out, log;
  const TrainDhvlmResult first = runTrainDhvlm(o, out, log);
  EXPECT_FALSE(first.complete);
  EXPECT_EQ(first.first_step, 0);
  EXPECT_EQ(first.last_step, 1);
  EXPECT_EQ(first.total_steps, 2);
  EXPECT_GT(first.trainable_parameters, 0);
  EXPECT_TRUE(fs::exists(o.out + "/checkpoint"));
  EXPECT_FALSE(fs::exists(o.out + "/model"));
  EXPECT_NE(out.str().find("stopped at step 1 of 2"), std::string::npos) << out.str();
  EXPECT_NE(log.str().find("steps 0 -> 2"), std::string::npos) << log.str();

  o.stop_after = 0;
  o.resume = true;
  const TrainDhvlmResult second = runTrainDhvlm(o, out, log);
  EXPECT_TRUE(second.complete);
  EXPECT_EQ(second.first_step, 1);
  EXPECT_EQ(second.last_step, 2);
  EXPECT_EQ(second.trainable_parameters, first.trainable_parameters);
  EXPECT_TRUE(std::isfinite(second.recent_loss));
  EXPECT_TRUE(fs::exists(o.out + "/model/dhvlm.yaml"));
  fs::remove_all(o.out);
}

TEST_F(TrainDhvlmRunTest, CorpusHasEveryPromptAndQaPair)
{
  TrainDhvlmOptions o;
  o.data = samples_;
  o.qa = samples_ + "/qa.jsonl";
  o.corpus = tmp("corpus.txt");
  std::ostringstream out, log;
  const TrainDhvlmResult r = runTrainDhvlm(o, out, log);
  // One ego prompt per sample, one infrastructure prompt per sample paired with a roadside sweep.
  const dataset::SampleSet set(samples_);
  std::size_t want = 0;
  std::map<std::string, std::vector<dataset::Sample>> by_sequence;
  for (std::size_t q = 0; q < set.header().sequences.size(); ++q)
  {
    by_sequence[set.header().sequences[q].sequence_id] = set.readSequence(q);
    for (const dataset::Sample& s : by_sequence[set.header().sequences[q].sequence_id])
      want += s.infrastructure_frame_index >= 0 ? 2 : 1;
  }
  EXPECT_EQ(r.corpus_prompts, want);
  // QA pairs of samples with a roadside sweep (the others have no infrastructure prompt).
  std::size_t want_qa = 0;
  std::ifstream qa(o.qa);
  for (std::string line; std::getline(qa, line);)
  {
    const nlohmann::json j = nlohmann::json::parse(line);
    const auto& samples = by_sequence.at(j.at("sequence_id").get<std::string>());
    want_qa += samples.at(j.at("sample_index").get<std::size_t>()).infrastructure_frame_index >= 0 ? 1 : 0;
  }
  EXPECT_GT(want_qa, 0u);
  EXPECT_EQ(r.corpus_qa, want_qa);
  EXPECT_LE(r.corpus_qa, qa_stats_.records);
  EXPECT_GT(fs::file_size(o.corpus), 0u);
  EXPECT_NE(out.str().find(std::to_string(want) + " prompts"), std::string::npos) << out.str();
  fs::remove(o.corpus);
}

TEST_F(TrainDhvlmRunTest, RefusalsNameTheField)
{
  TrainDhvlmOptions o;
  o.data = samples_;
  EXPECT_EQ(fieldOf(o), "stage, config and output folder");
  o.stage = 1;
  o.config = config_;
  o.out = tmp("refused");
  EXPECT_EQ(fieldOf(o), "QA set");
  o.stage = 3;
  EXPECT_EQ(fieldOf(o), "stage 3 models");
  o.stage = 2;
  o.tokenizer = tmp("no_tokenizer.json");
  EXPECT_EQ(fieldOf(o), "tokenizer");
  fs::remove_all(o.out);
}

}  // namespace
}  // namespace training
}  // namespace dh_vlm
