// Learned object-versus-clutter and class model over cluster features (cluster_features.h):
// gradient-boosted regression trees with a softmax over eleven outputs, clutter first, then the
// ten DAIR-V2X classes in data::ObjectClass order. Plain C++ (no libtorch): inference is a few
// hundred comparisons per cluster. The model is a JSON file (models/perception/
// cluster_classifier.json by default) written by train_cluster_classifier; loading checks every
// field and names the file and field of what is wrong.
//
// File format (JSON object):
//   "format": "dh_vlm cluster classifier", "version": 1,
//   "features": [names in cluster_features.h order], "outputs": ["clutter", "Car", ...],
//   "depth": D (every tree is complete: 2^D - 1 split nodes, 2^D leaves),
//   "base": [11 raw scores],
//   "trees": [{"output": k, "feature": [2^D - 1 ints, -1: all points go left],
//              "threshold": [2^D - 1 numbers], "leaf": [2^D numbers]}, ...],
//   "training": {free-form description of the data and settings}.
// A node sends x to its right child when x[feature] > threshold, else to its left child;
// children of node i are 2i + 1 and 2i + 2; leaf j is node 2^D - 1 + j.
#pragma once

#include "dh_vlm/perception/cluster_features.h"
#include "dh_vlm/perception/detection.h"

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
// Output 0 is clutter, output 1 + classIndex(c) the class c.
constexpr int kNumClusterOutputs = kNumClasses + 1;
using ClusterScores = std::array<float, kNumClusterOutputs>;

// Names of the outputs: "clutter", then data::objectClassName of each class.
const std::vector<std::string>& clusterOutputNames();

struct ClassifierTree
{
  int output = 0;
  std::vector<int> feature;
  std::vector<float> threshold;
  std::vector<float> leaf;
};

class ClusterClassifier
{
public:
  ClusterClassifier() = default;
  // A model from its parts; throws dh_vlm::Error (field named, no file) when a tree's arrays do
  // not have the sizes that depth gives or name a feature or output out of range.
  ClusterClassifier(int depth, const ClusterScores& base, std::vector<ClassifierTree> trees,
                    std::string training_json = "{}");

  // Reads a model file; dh_vlm::Error naming the file and the field when it is missing,
  // not JSON, of another format or version, or has a field of the wrong type or size.
  static ClusterClassifier load(const std::string& path);
  // The same from the file's text (`file` names it in errors).
  static ClusterClassifier parse(const std::string& text, const std::string& file);
  // Writes the file (dh_vlm::Error naming it when it cannot be written).
  void save(const std::string& path) const;
  std::string toJsonText() const;

  // Raw scores (base + the trees' leaves) and their softmax.
  ClusterScores rawScores(const ClusterFeatureVector& x) const;
  ClusterScores probabilities(const ClusterFeatureVector& x) const;
  // rawScores of n clusters at once, bit-identical to n calls: each tree is walked for a block
  // of clusters side by side, so that the blocks' independent walks overlap in the CPU (one
  // walk is a chain of dependent loads; the detector scores hundreds of clusters per sweep).
  void rawScores(const ClusterFeatureVector* x, std::size_t n, ClusterScores* out) const;

  // Fills cls (the most probable class), class_probs (the classes' probabilities over their
  // sum) and score (1 - P(clutter)) of `detection` from the features of its cluster.
  void classify(Detection& detection, const ClusterFeatureVector& x) const;
  // The same from the cluster's raw scores (rawScores).
  static void classifyFromRawScores(Detection& detection, ClusterScores raw);

  bool empty() const
  {
    return trees_.empty();
  }
  int depth() const
  {
    return depth_;
  }
  const ClusterScores& base() const
  {
    return base_;
  }
  const std::vector<ClassifierTree>& trees() const
  {
    return trees_;
  }
  // The "training" object as JSON text.
  const std::string& trainingJson() const
  {
    return training_json_;
  }

private:
  // The trees packed for inference: per tree its split nodes' features and thresholds, its
  // leaves and its output, one contiguous array each (the detector scores every cluster).
  void pack();

  int depth_ = 0;
  ClusterScores base_{};
  std::vector<ClassifierTree> trees_;
  std::string training_json_ = "{}";
  std::vector<std::int16_t> packed_feature_;
  std::vector<float> packed_threshold_;
  std::vector<float> packed_leaf_;
  std::vector<std::uint8_t> packed_output_;
};

// One labelled cluster: target 0 = clutter, 1 + classIndex(c) = class c.
struct ClassifierSample
{
  ClusterFeatureVector x{};
  int target = 0;
  float weight = 1.0f;
};

// Training target of a cluster against a frame's labels (same frame as the points): the class
// of the label holding the most of the points inside its box grown by `margin` (m, each side,
// also in z), when that is at least min_fraction of them; else clutter (0). Labels of
// kUnknown class are no target (their points count for no one).
int clusterTarget(const std::vector<Eigen::Vector3f>& points, const std::vector<data::Label>& labels,
                  double margin = 0.3, double min_fraction = 0.5);

struct ClassifierTrainConfig
{
  int rounds = 80;
  int depth = 4;
  double learning_rate = 0.15;
  // L2 penalty on leaf values and the least hessian sum in a child.
  double l2 = 1.0;
  double min_child_weight = 2.0;
  // Histogram bins per feature (quantiles of the training values), at most 255.
  int bins = 64;
  // Fraction of the samples each round's trees see (drawn with `seed`).
  double subsample = 0.8;
  std::uint64_t seed = 1;
};

// Per-round mean weighted log loss on the training samples (optional output of training).
struct ClassifierTrainLog
{
  std::vector<double> loss;
};

// Softmax gradient boosting (second-order leaves, histogram splits), deterministic for a seed.
// The base scores are the log of the weighted class frequencies (floored). Throws
// dh_vlm::Error when there is no sample, a target is out of range, a weight is negative or not
// finite, a feature is not finite, or a setting is out of range.
ClusterClassifier trainClusterClassifier(const std::vector<ClassifierSample>& samples,
                                         const ClassifierTrainConfig& config, const std::string& training_json = "{}",
                                         ClassifierTrainLog* log = nullptr);

}  // namespace perception
}  // namespace dh_vlm
