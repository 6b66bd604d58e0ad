// runEvaluatePlanning (the evaluate_planning tool's run) in constant-velocity mode on a small
// synthetic data set: from the SPD root (samples built in a temporary folder) and from a
// sample folder, against PlanningEvaluator run directly on the same samples (the frame logs
// equal, record by record); the per-sequence sample limit; and the refusals, each naming the
// field that is wrong.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/evaluation/evaluate_planning_run.h"
#include "dh_vlm/sim/synthesize.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
namespace fs = std::filesystem;

std::string tmp(const std::string& name)
{
  return (fs::temp_directory_path() / ("dh_vlm_evalrun_" + name + "_" + std::to_string(::getpid()))).string();
}

std::string readFile(const std::string& path)
{
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class EvaluatePlanningRunTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    root_ = tmp("spd");
    sim::SynthesisOptions so;
    so.out_dir = root_;
    so.sequences = 2;
    so.frames = 30;
    so.seed = 9;
    so.threads = false;
    sim::synthesizeSpd(so);
    samples_ = tmp("samples");
    dataset::BuildOptions b;
    b.root = root_;
    b.out_dir = samples_;
    b.queries = dataset::QueryMode::kLabels;
    dataset::buildDataset(b);
  }
  static void TearDownTestSuite()
  {
    fs::remove_all(root_);
    fs::remove_all(samples_);
  }

  // PlanningEvaluator on the sample folder, constant velocity, with the frame log.
  static EvaluationReport direct(std::size_t max_samples = 0)
  {
    EvaluatorOptions eo;
    eo.modes = {Mode::kConstantVelocity};
    eo.keep_frames = true;
    PlanningEvaluator ev(eo, nullptr, nullptr);
    const dataset::SampleSet set(samples_);
    for (std::size_t q = 0; q < set.header().sequences.size(); ++q)
    {
      std::vector<dataset::Sample> s = set.readSequence(q);
      if (max_samples > 0 && s.size() > max_samples)
        s.resize(max_samples);
      ev.addSequence(s, set.header().sequences[q]);
    }
    return ev.report();
  }

  static EvaluatePlanningOptions cvOptions()
  {
    EvaluatePlanningOptions o;
    o.split = "all";
    o.modes = {Mode::kConstantVelocity};
    o.progress = false;
    return o;
  }

  static std::string fieldOf(const EvaluatePlanningOptions& o)
  {
    try
    {
      runEvaluatePlanning(o);
    }
    catch (const Error& e)
    {
      return e.field();
    }
    return "(no error)";
  }

  static std::string root_, samples_;
};
std::string EvaluatePlanningRunTest::root_, EvaluatePlanningRunTest::samples_;

TEST_F(EvaluatePlanningRunTest, FromTheSampleFolderAsThePlanningEvaluatorItself)
{
  const EvaluationReport want = direct();
  ASSERT_GT(want.samples, 0u);
  EvaluatePlanningOptions o = cvOptions();
  o.sample_dir = samples_;
  o.frames_csv = tmp("frames.csv");
  const EvaluatePlanningResult got = runEvaluatePlanning(o);
  EXPECT_EQ(got.report.sequences, want.sequences);
  EXPECT_EQ(got.report.samples, want.samples);
  ASSERT_EQ(got.report.modes.size(), 1u);
  EXPECT_EQ(got.report.modes[0].frames, want.modes[0].frames);
  EXPECT_EQ(readFile(o.frames_csv), frameLogCsv(want.modes));
  EXPECT_EQ(got.info.source, samples_);
  EXPECT_EQ(got.info.split, "all");
  EXPECT_EQ(got.info.queries, "labels");
  EXPECT_TRUE(got.info.infra_model.empty() && got.info.ego_model.empty());  // no model loaded
  EXPECT_TRUE(got.info.params.empty());
  fs::remove(o.frames_csv);
}

TEST_F(EvaluatePlanningRunTest, FromTheRootBuildsTheSameSamples)
{
  EvaluatePlanningOptions o = cvOptions();
  o.root = root_;
  o.queries = "labels";
  o.frames_csv = tmp("root_frames.csv");
  const EvaluatePlanningResult got = runEvaluatePlanning(o);
  EXPECT_EQ(readFile(o.frames_csv), frameLogCsv(direct().modes));
  EXPECT_EQ(got.info.source, root_);
  EXPECT_GT(got.info.build_seconds, 0.0);
  EXPECT_GE(got.info.seconds, got.info.build_seconds);
  fs::remove(o.frames_csv);
}

TEST_F(EvaluatePlanningRunTest, MaxSamplesKeepsTheFirstOfEachSequence)
{
  EvaluatePlanningOptions o = cvOptions();
  o.sample_dir = samples_;
  o.max_samples = 3;
  const EvaluatePlanningResult got = runEvaluatePlanning(o);
  const EvaluationReport want = direct(3);
  EXPECT_EQ(got.report.samples, 3 * want.sequences);
  EXPECT_EQ(got.report.samples, want.samples);
  EXPECT_EQ(got.report.modes[0].metrics.overall().l2, want.modes[0].metrics.overall().l2);
}

TEST_F(EvaluatePlanningRunTest, RefusalsNameTheField)
{
  EvaluatePlanningOptions o = cvOptions();
  EXPECT_EQ(fieldOf(o), "samples");  // neither root nor folder
  o.root = root_;
  o.sample_dir = samples_;
  EXPECT_EQ(fieldOf(o), "samples");  // both
  o = cvOptions();
  o.sample_dir = tmp("none");
  EXPECT_EQ(fieldOf(o), "sample folder");
  o = cvOptions();
  o.root = tmp("none");
  EXPECT_EQ(fieldOf(o), "SPD root");
  o = cvOptions();
  o.sample_dir = samples_;
  o.split = "test";  // the folder holds all
  EXPECT_EQ(fieldOf(o), "split");
  o = cvOptions();
  o.sample_dir = samples_;
  o.activation_png = tmp("a.png");
  EXPECT_EQ(fieldOf(o), "activation figure");  // needs cooperative mode
  o = cvOptions();
  o.sample_dir = samples_;
  o.modes.clear();
  EXPECT_EQ(fieldOf(o), "evaluation mode");
  o = cvOptions();
  o.sample_dir = samples_;
  o.ratio = -1;  // 0 is the ego folder's own ratio
  EXPECT_EQ(fieldOf(o), "ratio");
  o = cvOptions();
  o.sample_dir = samples_;
  o.modes = {Mode::kEgoOnly};
  o.ego_model = tmp("none");
  EXPECT_EQ(fieldOf(o), "ego model");
}

}  // namespace
}  // namespace evaluation
}  // namespace dh_vlm
