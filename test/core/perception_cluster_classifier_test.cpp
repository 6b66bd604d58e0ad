// Cluster classifier: inference of hand-built trees against values computed by hand, the model
// file's round trip and its errors (file and field named), training on a separable toy problem
// (learned, deterministic for a seed), the training target of a cluster against labels, and
// the detector with a model (everything clutter: no detection).
#include "dh_vlm/common/error.h"
#include "dh_vlm/perception/cluster_classifier.h"
#include "dh_vlm/perception/lidar_detector.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include <unistd.h>

namespace dh_vlm
{
namespace perception
{
namespace
{
// Depth 1: clutter + 2 when height <= 1 m else - 1; Car + 3 when length > 3 m.
ClusterClassifier tinyModel()
{
  ClusterScores base{};
  ClassifierTree a{0, {kFeatHeight}, {1.0f}, {2.0f, -1.0f}};
  ClassifierTree b{1, {kFeatLength}, {3.0f}, {0.0f, 3.0f}};
  return ClusterClassifier(1, base, {a, b});
}

TEST(ClusterClassifier, TinyModelByHand)
{
  const ClusterClassifier m = tinyModel();
  ClusterFeatureVector x{};
  x[kFeatHeight] = 1.5f;
  x[kFeatLength] = 4.0f;
  const ClusterScores raw = m.rawScores(x);
  EXPECT_FLOAT_EQ(raw[0], -1.0f);
  EXPECT_FLOAT_EQ(raw[1], 3.0f);
  for (int k = 2; k < kNumClusterOutputs; ++k)
  {
    EXPECT_FLOAT_EQ(raw[k], 0.0f);
  }
  const double total = std::exp(-1.0) + std::exp(3.0) + 9.0;
  const ClusterScores p = m.probabilities(x);
  EXPECT_NEAR(p[0], std::exp(-1.0) / total, 1e-6);
  EXPECT_NEAR(p[1], std::exp(3.0) / total, 1e-6);
  EXPECT_NEAR(p[5], 1.0 / total, 1e-6);
  Detection d;
  m.classify(d, x);
  EXPECT_EQ(d.cls, data::ObjectClass::kCar);
  EXPECT_NEAR(d.score, 1.0 - std::exp(-1.0) / total, 1e-6);
  EXPECT_NEAR(d.class_probs[0], std::exp(3.0) / (std::exp(3.0) + 9.0), 1e-6);
  // Low and short: clutter wins, the classes share the rest evenly (ties: the first class).
  x[kFeatHeight] = 0.5f;
  x[kFeatLength] = 1.0f;
  m.classify(d, x);
  EXPECT_NEAR(d.score, 1.0 - std::exp(2.0) / (std::exp(2.0) + 10.0), 1e-6);
  EXPECT_NEAR(d.class_probs[3], 0.1, 1e-6);
}

TEST(ClusterClassifier, DepthTwoChildIndexing)
{
  // Root splits on range at 20; its left child on width at 1; its right child does not split
  // (feature -1: everything goes left). Leaves 10, 20, 30, 40.
  ClassifierTree t{2, {kFeatRange, kFeatWidth, -1}, {20.0f, 1.0f, 0.0f}, {10.0f, 20.0f, 30.0f, 40.0f}};
  const ClusterClassifier m(2, ClusterScores{}, {t});
  ClusterFeatureVector x{};
  x[kFeatRange] = 10.0f;
  x[kFeatWidth] = 0.5f;
  EXPECT_FLOAT_EQ(m.rawScores(x)[2], 10.0f);
  x[kFeatWidth] = 1.5f;
  EXPECT_FLOAT_EQ(m.rawScores(x)[2], 20.0f);
  x[kFeatRange] = 25.0f;
  EXPECT_FLOAT_EQ(m.rawScores(x)[2], 30.0f);
  // At the threshold a value goes left.
  x[kFeatRange] = 20.0f;
  x[kFeatWidth] = 1.0f;
  EXPECT_FLOAT_EQ(m.rawScores(x)[2], 10.0f);
}

std::string tempPath(const std::string& name)
{
  return (std::filesystem::temp_directory_path() / ("dh_vlm_cc_" + std::to_string(::getpid()) + "_" + name)).string();
}

void writeText(const std::string& path, const std::string& text)
{
  std::ofstream(path) << text;
}

TEST(ClusterClassifier, BatchScoresEqualSingleScores)
{
  // The shipped-size model shape (depth 4, 11 outputs x 20 rounds) with random splits, scored
  // on random features (NaN among them) one by one and in batches of every length around the
  // block size: bit-identical raw scores.
  std::mt19937 rng(23);
  std::uniform_real_distribution<float> u(-2.0f, 2.0f);
  const int depth = 4, nodes = 15;
  std::vector<ClassifierTree> trees;
  for (int round = 0; round < 20; ++round)
  {
    for (int out = 0; out < kNumClusterOutputs; ++out)
    {
      ClassifierTree t;
      t.output = out;
      for (int i = 0; i < nodes; ++i)
      {
        t.feature.push_back(static_cast<int>(rng() % (kNumClusterFeatures + 1)) - 1);
        t.threshold.push_back(u(rng));
      }
      for (int i = 0; i <= nodes; ++i)
      {
        t.leaf.push_back(0.3f * u(rng));
      }
      trees.push_back(t);
    }
  }
  ClusterScores base{};
  base[0] = 0.5f;
  const ClusterClassifier m(depth, base, trees);
  std::vector<ClusterFeatureVector> xs(37);  // block size 16: partial, whole and several blocks
  for (std::size_t k = 0; k < xs.size(); ++k)
  {
    for (float& v : xs[k])
    {
      v = u(rng);
    }
    if (k % 5 == 0)
    {
      xs[k][k % kNumClusterFeatures] = std::nanf("");
    }
  }
  for (const std::size_t n : {0, 1, 7, 15, 16, 17, 33, 37})
  {
    std::vector<ClusterScores> batch(n);
    m.rawScores(xs.data(), n, batch.data());
    for (std::size_t k = 0; k < n; ++k)
    {
      ASSERT_EQ(batch[k], m.rawScores(xs[k])) << "n " << n << " cluster " << k;
      Detection one, two;
      m.classify(one, xs[k]);
      ClusterClassifier::classifyFromRawScores(two, batch[k]);
      EXPECT_EQ(one.cls, two.cls);
      EXPECT_EQ(one.score, two.score);
      EXPECT_EQ(one.class_probs, two.class_probs);
    }
  }
}

TEST(ClusterClassifier, SaveLoadRoundTrip)
{
  const ClusterClassifier m(1, ClusterScores{0.5f, -0.25f}, tinyModel().trees(), "{\"note\":\"hand\"}");
  const std::string path = tempPath("round.json");
  m.save(path);
  const ClusterClassifier back = ClusterClassifier::load(path);
  EXPECT_EQ(back.toJsonText(), m.toJsonText());
  EXPECT_EQ(back.depth(), 1);
  EXPECT_EQ(back.trees().size(), 2u);
  EXPECT_NE(back.trainingJson().find("hand"), std::string::npos);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0.0f, 6.0f);
  for (int i = 0; i < 50; ++i)
  {
    ClusterFeatureVector x;
    for (float& v : x)
    {
      v = u(rng);
    }
    EXPECT_EQ(back.probabilities(x), m.probabilities(x));
  }
  std::filesystem::remove(path);
}

void expectLoadError(const std::string& text, const std::string& field)
{
  SCOPED_TRACE(field);
  const std::string path = tempPath("bad.json");
  writeText(path, text);
  try
  {
    ClusterClassifier::load(path);
    ADD_FAILURE() << "no error";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), path);
    EXPECT_EQ(e.field(), field) << e.what();
  }
  std::filesystem::remove(path);
}

// The text of a valid model with `key` replaced by `value` (a JSON fragment).
std::string withField(const std::string& key, const std::string& value)
{
  std::string text = tinyModel().toJsonText();
  const std::string tag = "\"" + key + "\": ";
  const std::size_t at = text.find(tag);
  const std::size_t end = text.find(",\n", at);
  return text.substr(0, at + tag.size()) + value + text.substr(end);
}

TEST(ClusterClassifier, MalformedFilesNameFileAndField)
{
  try
  {
    ClusterClassifier::load(tempPath("missing.json"));
    ADD_FAILURE() << "no error";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), tempPath("missing.json"));
  }
  expectLoadError("{ not json", "");
  expectLoadError("[1, 2]", "");
  expectLoadError(withField("format", "\"something else\""), "format");
  expectLoadError(withField("version", "2"), "version");
  expectLoadError(withField("features", "[\"length\"]"), "features");
  expectLoadError(withField("outputs", "[\"clutter\"]"), "outputs");
  expectLoadError(withField("depth", "0"), "depth");
  expectLoadError(withField("base", "[1, 2, 3]"), "base");
  expectLoadError(withField("base", "[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, \"x\"]"), "base[10]");
  const std::string good = tinyModel().toJsonText();
  auto replaced = [&](const std::string& from, const std::string& to)
  {
    std::string t = good;
    const std::size_t at = t.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return t.replace(at, from.size(), to);
  };
  expectLoadError(replaced("\"leaf\":[2.0,-1.0]", "\"leaf\":[2.0]"), "trees[0].leaf");
  expectLoadError(replaced("\"feature\":[2]", "\"feature\":[99]"), "trees[0].feature[0]");
  expectLoadError(replaced("\"feature\":[2]", "\"feature\":[1.5]"), "trees[0].feature[0]");
  expectLoadError(replaced("\"output\":1", "\"output\":11"), "trees[1].output");
  expectLoadError(replaced("\"threshold\":[1.0]", "\"threshold\":[\"a\"]"), "trees[0].threshold[0]");
  expectLoadError(replaced(",\"output\":0", ""), "trees[0].output");
  expectLoadError(replaced("\"trees\": [", "\"trees\": {\"x\": ["), "");
}

TEST(ClusterClassifier, ConstructorChecksSizes)
{
  EXPECT_THROW(ClusterClassifier(2, ClusterScores{}, tinyModel().trees()), Error);
  EXPECT_THROW(ClusterClassifier(0, ClusterScores{}, {}), Error);
}

// Toy data: clutter when length <= 3 and height <= 2; Car when length > 3; Pedestrian
// (output 5) when height > 2 and length <= 3. Other features are noise.
std::vector<ClassifierSample> toySamples(unsigned seed, int n)
{
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 6.0f);
  std::vector<ClassifierSample> out;
  for (int i = 0; i < n; ++i)
  {
    ClassifierSample s;
    for (float& v : s.x)
    {
      v = u(rng);
    }
    const float l = s.x[kFeatLength], h = s.x[kFeatHeight];
    s.target = l > 3.0f ? 1 : (h > 2.0f ? 5 : 0);
    out.push_back(s);
  }
  return out;
}

TEST(TrainClusterClassifier, LearnsASeparableToyProblemDeterministically)
{
  const std::vector<ClassifierSample> train = toySamples(1, 2000);
  ClassifierTrainConfig tc;
  tc.rounds = 40;
  tc.depth = 2;
  tc.learning_rate = 0.3;
  ClassifierTrainLog log;
  const ClusterClassifier m = trainClusterClassifier(train, tc, "{}", &log);
  ASSERT_EQ(log.loss.size(), 40u);
  EXPECT_LT(log.loss.back(), 0.25 * log.loss.front());
  EXPECT_EQ(m.trees().size(), 40u * kNumClusterOutputs);
  int wrong = 0;
  for (const ClassifierSample& s : toySamples(2, 1000))
  {
    const ClusterScores p = m.probabilities(s.x);
    const int arg = static_cast<int>(std::max_element(p.begin(), p.end()) - p.begin());
    wrong += arg != s.target;
  }
  // Held-out points: only those within a bin of a boundary may go wrong.
  EXPECT_LE(wrong, 25);
  EXPECT_EQ(trainClusterClassifier(train, tc).toJsonText(), m.toJsonText());
  tc.seed = 7;
  EXPECT_NE(trainClusterClassifier(train, tc).toJsonText(), m.toJsonText());
}

TEST(SuppressDuplicateVehicles, FragmentBesideItsVehicleGoesNeighboursStay)
{
  // A car 40 m ahead along x (yaw 0, 4.55 x 1.85 m), a second Car box 1.6 m to its side whose
  // points (seen centre) lie on the car's far side: a fragment (its completed centre is
  // outside the car's box grown by 0.3 m, so only the seen centre tells). A car in the next
  // lane (3.5 m to the side, seen there too) and a pedestrian inside the car's box stay.
  auto det = [](data::ObjectClass cls, double x, double y, double score)
  {
    Detection d;
    d.cls = cls;
    d.score = score;
    d.box.center = Eigen::Vector3d(x, y, -1.0);
    d.box.l = 4.55;
    d.box.w = 1.85;
    d.box.h = 1.5;
    d.box.yaw = 0.0;
    return d;
  };
  std::vector<Detection> d = {
      det(data::ObjectClass::kCar, 40.0, 1.6, 0.8), det(data::ObjectClass::kCar, 40.0, 0.0, 0.95),
      det(data::ObjectClass::kCar, 40.0, 3.5, 0.9), det(data::ObjectClass::kPedestrian, 40.5, 0.2, 0.7)};
  const std::vector<Eigen::Vector2d> seen = {{40.0, 0.7}, {40.0, -0.6}, {40.0, 3.0}, {40.5, 0.2}};
  std::vector<Detection> without_seen = d;
  EXPECT_EQ(suppressDuplicateVehicles(without_seen, {}, 0.3), 0);  // the boxes alone keep the fragment
  EXPECT_EQ(suppressDuplicateVehicles(d, seen, 0.3), 1);
  ASSERT_EQ(d.size(), 3u);
  EXPECT_EQ(d[0].score, 0.95);
  EXPECT_EQ(d[1].box.center.y(), 3.5);
  EXPECT_EQ(d[2].cls, data::ObjectClass::kPedestrian);
}

TEST(TrainClusterClassifier, RejectsBadInput)
{
  ClassifierTrainConfig tc;
  EXPECT_THROW(trainClusterClassifier({}, tc), Error);
  std::vector<ClassifierSample> s = toySamples(1, 10);
  s[3].target = kNumClusterOutputs;
  EXPECT_THROW(trainClusterClassifier(s, tc), Error);
  s = toySamples(1, 10);
  s[2].x[kFeatWidth] = std::nanf("");
  EXPECT_THROW(trainClusterClassifier(s, tc), Error);
  s = toySamples(1, 10);
  s[1].weight = -1.0f;
  EXPECT_THROW(trainClusterClassifier(s, tc), Error);
  tc.bins = 300;
  EXPECT_THROW(trainClusterClassifier(toySamples(1, 10), tc), Error);
}

TEST(ClusterTarget, MostPointsInAGrownLabelBox)
{
  data::Label car;
  car.type = data::ObjectClass::kCar;
  car.box.center = Eigen::Vector3d(10.0, 0.0, 0.0);
  car.box.l = 4.0;
  car.box.w = 2.0;
  car.box.h = 1.5;
  car.box.yaw = M_PI / 2;  // length along y
  data::Label ped;
  ped.type = data::ObjectClass::kPedestrian;
  ped.box.center = Eigen::Vector3d(0.0, 5.0, 0.0);
  ped.box.l = ped.box.w = 0.6;
  ped.box.h = 1.7;
  const std::vector<data::Label> labels = {ped, car};
  // Inside the car (y within +-2.3 with the margin, x within +-1.3), one outside.
  std::vector<Eigen::Vector3f> pts = {
      {10.0f, 2.2f, 0.0f}, {11.2f, -1.0f, 0.5f}, {9.0f, 0.0f, -0.9f}, {13.0f, 0.0f, 0.0f}};
  EXPECT_EQ(clusterTarget(pts, labels, 0.3, 0.5), 1);
  // Two of four: still half.
  pts[2] = {9.0f, 0.0f, -1.2f};  // below the grown box (z -1.05)
  EXPECT_EQ(clusterTarget(pts, labels, 0.3, 0.5), 1);
  EXPECT_EQ(clusterTarget(pts, labels, 0.3, 0.6), 0);
  // Without the margin the point at y 2.2 is out too.
  EXPECT_EQ(clusterTarget(pts, labels, 0.0, 0.5), 0);
  EXPECT_EQ(clusterTarget({{0.1f, 5.1f, 0.5f}}, labels), 1 + classIndex(data::ObjectClass::kPedestrian));
  EXPECT_EQ(clusterTarget({}, labels), 0);
}

TEST(LidarDetector, ModelScoresGateTheDetections)
{
  // A wall of points 10 m ahead on a flat ground: one cluster.
  data::PointCloud cloud;
  for (int i = -40; i <= 40; ++i)
  {
    for (int j = -40; j <= 40; ++j)
    {
      cloud.points.emplace_back(0.5f * i, 0.5f * j, -1.9f);
    }
  }
  for (int i = 0; i < 10; ++i)
  {
    for (int k = 0; k < 5; ++k)
    {
      cloud.points.emplace_back(10.0f, 0.3f * i, -1.6f + 0.25f * k);
    }
  }
  DetectorConfig config;
  ClusterScores clutter{};
  clutter[0] = 10.0f;
  const auto all_clutter = std::make_shared<const ClusterClassifier>(
      1, clutter, std::vector<ClassifierTree>{{0, {kFeatLength}, {100.0f}, {0.0f, 0.0f}}});
  DetectorStats stats;
  EXPECT_TRUE(LidarDetector(config, all_clutter).detect(cloud, &stats).empty());
  EXPECT_EQ(stats.rejected_clusters, 1);
  ClusterScores truck{};
  truck[1 + classIndex(data::ObjectClass::kTruck)] = 10.0f;
  const auto all_truck = std::make_shared<const ClusterClassifier>(
      1, truck, std::vector<ClassifierTree>{{0, {kFeatLength}, {100.0f}, {0.0f, 0.0f}}});
  const std::vector<Detection> dets = LidarDetector(config, all_truck).detect(cloud, &stats);
  ASSERT_EQ(dets.size(), 1u);
  EXPECT_EQ(dets[0].cls, data::ObjectClass::kTruck);
  EXPECT_GT(dets[0].score, 0.99);
  // The candidates hold the cluster's points and the features the model saw.
  const std::vector<ClusterCandidate> cand = LidarDetector(config, all_truck).candidates(cloud);
  ASSERT_EQ(cand.size(), 1u);
  EXPECT_EQ(cand[0].points.size(), static_cast<std::size_t>(cand[0].detection.num_points));
  EXPECT_NEAR(cand[0].features[kFeatLength], 2.7, 0.35);
  // A missing model file names the file.
  config.classifier_file = "/nonexistent/cluster_classifier.json";
  try
  {
    LidarDetector detector(config);
    ADD_FAILURE() << "no error";
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.file(), config.classifier_file);
  }
  EXPECT_EQ(parseClusterClassifierKind("size_rules"), ClusterClassifierKind::kSizeRules);
  EXPECT_EQ(parseClusterClassifierKind("Model"), ClusterClassifierKind::kModel);
  EXPECT_THROW(parseClusterClassifierKind("rules"), Error);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm
