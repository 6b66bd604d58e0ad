// Boosted-tree cluster classifier: inference, the model file and training (cluster_classifier.h).
#include "dh_vlm/perception/cluster_classifier.h"

#include "dh_vlm/common/error.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

namespace dh_vlm
{
namespace perception
{
namespace
{
using Json = nlohmann::json;

constexpr const char* kFormat = "dh_vlm cluster classifier";
constexpr int kVersion = 1;
constexpr int kMaxDepth = 10;

int splitNodes(int depth)
{
  return (1 << depth) - 1;
}

void checkTree(const ClassifierTree& t, int depth, const std::string& file, const std::string& field)
{
  const std::size_t nodes = static_cast<std::size_t>(splitNodes(depth));
  if (t.output < 0 || t.output >= kNumClusterOutputs)
  {
    throw Error(file, field + ".output",
                "expected 0.." + std::to_string(kNumClusterOutputs - 1) + ", got " + std::to_string(t.output));
  }
  if (t.feature.size() != nodes)
  {
    throw Error(file, field + ".feature",
                "expected " + std::to_string(nodes) + " entries (depth " + std::to_string(depth) + "), got " +
                    std::to_string(t.feature.size()));
  }
  if (t.threshold.size() != nodes)
  {
    throw Error(file, field + ".threshold",
                "expected " + std::to_string(nodes) + " entries, got " + std::to_string(t.threshold.size()));
  }
  if (t.leaf.size() != nodes + 1)
  {
    throw Error(file, field + ".leaf",
                "expected " + std::to_string(nodes + 1) + " entries, got " + std::to_string(t.leaf.size()));
  }
  for (std::size_t i = 0; i < nodes; ++i)
  {
    if (t.feature[i] < -1 || t.feature[i] >= kNumClusterFeatures)
    {
      throw Error(file, field + ".feature[" + std::to_string(i) + "]",
                  "expected -1.." + std::to_string(kNumClusterFeatures - 1) + ", got " + std::to_string(t.feature[i]));
    }
    if (!std::isfinite(t.threshold[i]))
    {
      throw Error(file, field + ".threshold[" + std::to_string(i) + "]", "not a finite number");
    }
  }
  for (std::size_t i = 0; i < t.leaf.size(); ++i)
  {
    if (!std::isfinite(t.leaf[i]))
    {
      throw Error(file, field + ".leaf[" + std::to_string(i) + "]", "not a finite number");
    }
  }
}

const Json& member(const Json& j, const char* key, const std::string& file, const std::string& field)
{
  if (!j.is_object() || !j.contains(key))
  {
    throw Error(file, field.empty() ? key : field + "." + key, "missing");
  }
  return j.at(key);
}

template <typename T>
std::vector<T> numberArray(const Json& j, const std::string& file, const std::string& field, bool integer)
{
  if (!j.is_array())
  {
    throw Error(file, field, "expected a list of numbers");
  }
  std::vector<T> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i)
  {
    const Json& v = j[i];
    if (integer ? !v.is_number_integer() : !v.is_number())
    {
      throw Error(file, field + "[" + std::to_string(i) + "]", integer ? "expected an integer" : "expected a number");
    }
    out.push_back(v.get<T>());
  }
  return out;
}

std::vector<std::string> stringArray(const Json& j, const std::string& file, const std::string& field)
{
  if (!j.is_array())
  {
    throw Error(file, field, "expected a list of strings");
  }
  std::vector<std::string> out;
  for (std::size_t i = 0; i < j.size(); ++i)
  {
    if (!j[i].is_string())
    {
      throw Error(file, field + "[" + std::to_string(i) + "]", "expected a string");
    }
    out.push_back(j[i].get<std::string>());
  }
  return out;
}

// Softmax in place, shifted by the maximum so that exp() cannot overflow.
void softmax(ClusterScores& s)
{
  const float m = *std::max_element(s.begin(), s.end());
  float total = 0.0f;
  for (float& v : s)
  {
    v = std::exp(v - m);
    total += v;
  }
  for (float& v : s)
  {
    v /= total;
  }
}

// splitmix64: a portable deterministic stream for the row subsampling.
std::uint64_t splitmix(std::uint64_t& state)
{
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

}  // namespace

const std::vector<std::string>& clusterOutputNames()
{
  static const std::vector<std::string> names = []
  {
    std::vector<std::string> n = {"clutter"};
    for (int i = 0; i < kNumClasses; ++i)
    {
      n.push_back(data::objectClassName(classAt(i)));
    }
    return n;
  }();
  return names;
}

ClusterClassifier::ClusterClassifier(int depth, const ClusterScores& base, std::vector<ClassifierTree> trees,
                                     std::string training_json)
    : depth_(depth), base_(base), trees_(std::move(trees)), training_json_(std::move(training_json))
{
  if (depth_ < 1 || depth_ > kMaxDepth)
  {
    throw Error("", "depth", "expected 1.." + std::to_string(kMaxDepth) + ", got " + std::to_string(depth_));
  }
  for (std::size_t i = 0; i < base_.size(); ++i)
  {
    if (!std::isfinite(base_[i]))
    {
      throw Error("", "base[" + std::to_string(i) + "]", "not a finite number");
    }
  }
  for (std::size_t i = 0; i < trees_.size(); ++i)
  {
    checkTree(trees_[i], depth_, "", "trees[" + std::to_string(i) + "]");
  }
  pack();
}

void ClusterClassifier::pack()
{
  const std::size_t nodes = static_cast<std::size_t>(splitNodes(depth_));
  packed_feature_.clear();
  packed_threshold_.clear();
  packed_leaf_.clear();
  packed_output_.clear();
  packed_feature_.reserve(trees_.size() * nodes);
  packed_threshold_.reserve(trees_.size() * nodes);
  packed_leaf_.reserve(trees_.size() * (nodes + 1));
  for (const ClassifierTree& t : trees_)
  {
    for (std::size_t i = 0; i < nodes; ++i)
    {
      // A node that does not split sends everything left: an infinite threshold on feature 0.
      packed_feature_.push_back(static_cast<std::int16_t>(std::max(t.feature[i], 0)));
      packed_threshold_.push_back(t.feature[i] >= 0 ? t.threshold[i] : INFINITY);
    }
    packed_leaf_.insert(packed_leaf_.end(), t.leaf.begin(), t.leaf.end());
    packed_output_.push_back(static_cast<std::uint8_t>(t.output));
  }
}

ClusterClassifier ClusterClassifier::load(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
  {
    throw Error(path, "", "cluster classifier model file not found or not readable");
  }
  std::ostringstream text;
  text << in.rdbuf();
  return parse(text.str(), path);
}

ClusterClassifier ClusterClassifier::parse(const std::string& text, const std::string& file)
{
  Json j;
  try
  {
    j = Json::parse(text);
  }
  catch (const Json::exception& e)
  {
    throw Error(file, "", std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object())
  {
    throw Error(file, "", "expected a JSON object");
  }
  const Json& format = member(j, "format", file, "");
  if (!format.is_string() || format.get<std::string>() != kFormat)
  {
    throw Error(file, "format", std::string("expected \"") + kFormat + "\"");
  }
  const Json& version = member(j, "version", file, "");
  if (!version.is_number_integer() || version.get<int>() != kVersion)
  {
    throw Error(file, "version", "expected " + std::to_string(kVersion));
  }
  const std::vector<std::string> features = stringArray(member(j, "features", file, ""), file, "features");
  if (features != clusterFeatureNames())
  {
    throw Error(file, "features",
                "the model's features differ from this build's (" + std::to_string(features.size()) + " vs " +
                    std::to_string(kNumClusterFeatures) + " names, or another order): retrain it");
  }
  if (stringArray(member(j, "outputs", file, ""), file, "outputs") != clusterOutputNames())
  {
    throw Error(file, "outputs", "expected clutter then the ten DAIR-V2X classes in order");
  }
  const Json& depth_j = member(j, "depth", file, "");
  if (!depth_j.is_number_integer() || depth_j.get<int>() < 1 || depth_j.get<int>() > kMaxDepth)
  {
    throw Error(file, "depth", "expected an integer 1.." + std::to_string(kMaxDepth));
  }
  const int depth = depth_j.get<int>();
  const std::vector<float> base_v = numberArray<float>(member(j, "base", file, ""), file, "base", false);
  if (base_v.size() != static_cast<std::size_t>(kNumClusterOutputs))
  {
    throw Error(file, "base", "expected " + std::to_string(kNumClusterOutputs) + " numbers");
  }
  ClusterScores base{};
  std::copy(base_v.begin(), base_v.end(), base.begin());
  const Json& trees_j = member(j, "trees", file, "");
  if (!trees_j.is_array())
  {
    throw Error(file, "trees", "expected a list");
  }
  std::vector<ClassifierTree> trees;
  trees.reserve(trees_j.size());
  for (std::size_t i = 0; i < trees_j.size(); ++i)
  {
    const std::string field = "trees[" + std::to_string(i) + "]";
    const Json& t = trees_j[i];
    ClassifierTree tree;
    const Json& out = member(t, "output", file, field);
    if (!out.is_number_integer())
    {
      throw Error(file, field + ".output", "expected an integer");
    }
    tree.output = out.get<int>();
    tree.feature = numberArray<int>(member(t, "feature", file, field), file, field + ".feature", true);
    tree.threshold = numberArray<float>(member(t, "threshold", file, field), file, field + ".threshold", false);
    tree.leaf = numberArray<float>(member(t, "leaf", file, field), file, field + ".leaf", false);
    checkTree(tree, depth, file, field);
    trees.push_back(std::move(tree));
  }
  std::string training = "{}";
  if (j.contains("training"))
  {
    training = j.at("training").dump();
  }
  for (std::size_t i = 0; i < base.size(); ++i)
  {
    if (!std::isfinite(base[i]))
    {
      throw Error(file, "base[" + std::to_string(i) + "]", "not a finite number");
    }
  }
  return ClusterClassifier(depth, base, std::move(trees), training);
}

std::string ClusterClassifier::toJsonText() const
{
  Json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  j["features"] = clusterFeatureNames();
  j["outputs"] = clusterOutputNames();
  j["depth"] = depth_;
  j["base"] = std::vector<float>(base_.begin(), base_.end());
  Json trees = Json::array();
  for (const ClassifierTree& t : trees_)
  {
    trees.push_back({{"output", t.output}, {"feature", t.feature}, {"threshold", t.threshold}, {"leaf", t.leaf}});
  }
  j["trees"] = std::move(trees);
  j["training"] = Json::parse(training_json_.empty() ? "{}" : training_json_);
  // One tree per line keeps the file diffable and small.
  std::string out = "{\n";
  const char* keys[] = {"format", "version", "features", "outputs", "depth", "base", "training"};
  for (const char* k : keys)
  {
    out += "  \"" + std::string(k) + "\": " + j[k].dump() + ",\n";
  }
  out += "  \"trees\": [\n";
  for (std::size_t i = 0; i < j["trees"].size(); ++i)
  {
    out += "    " + j["trees"][i].dump() + (i + 1 < j["trees"].size() ? ",\n" : "\n");
  }
  out += "  ]\n}\n";
  return out;
}

void ClusterClassifier::save(const std::string& path) const
{
  const std::string text = toJsonText();
  std::ofstream out(path, std::ios::binary);
  if (!out)
  {
    throw Error(path, "", "cannot open for writing");
  }
  out << text;
  if (!out)
  {
    throw Error(path, "", "write failed");
  }
}

ClusterScores ClusterClassifier::rawScores(const ClusterFeatureVector& x) const
{
  ClusterScores s = base_;
  const int nodes = splitNodes(depth_);
  const std::int16_t* feature = packed_feature_.data();
  const float* threshold = packed_threshold_.data();
  const float* leaf = packed_leaf_.data();
  for (const std::uint8_t output : packed_output_)
  {
    int i = 0;
    while (i < nodes)
    {
      // NaN features compare false and go left, as in training.
      i = 2 * i + 1 + (x[feature[i]] > threshold[i] ? 1 : 0);
    }
    s[output] += leaf[i - nodes];
    feature += nodes;
    threshold += nodes;
    leaf += nodes + 1;
  }
  return s;
}

void ClusterClassifier::rawScores(const ClusterFeatureVector* x, std::size_t n, ClusterScores* out) const
{
  constexpr std::size_t kBlock = 16;
  const int nodes = splitNodes(depth_);
  for (std::size_t first = 0; first < n; first += kBlock)
  {
    const std::size_t b = std::min(kBlock, n - first);
    const ClusterFeatureVector* xb = x + first;
    ClusterScores* sb = out + first;
    for (std::size_t k = 0; k < b; ++k)
    {
      sb[k] = base_;
    }
    const std::int16_t* feature = packed_feature_.data();
    const float* threshold = packed_threshold_.data();
    const float* leaf = packed_leaf_.data();
    for (const std::uint8_t output : packed_output_)
    {
      int idx[kBlock] = {};
      for (int level = 0; level < depth_; ++level)
      {
        for (std::size_t k = 0; k < b; ++k)
        {
          // As rawScores: NaN features compare false and go left.
          idx[k] = 2 * idx[k] + 1 + (xb[k][feature[idx[k]]] > threshold[idx[k]] ? 1 : 0);
        }
      }
      for (std::size_t k = 0; k < b; ++k)
      {
        sb[k][output] += leaf[idx[k] - nodes];
      }
      feature += nodes;
      threshold += nodes;
      leaf += nodes + 1;
    }
  }
}

ClusterScores ClusterClassifier::probabilities(const ClusterFeatureVector& x) const
{
  ClusterScores s = rawScores(x);
  softmax(s);
  return s;
}

void ClusterClassifier::classify(Detection& d, const ClusterFeatureVector& x) const
{
  classifyFromRawScores(d, rawScores(x));
}

void ClusterClassifier::classifyFromRawScores(Detection& d, ClusterScores raw)
{
  softmax(raw);
  const ClusterScores& p = raw;
  float objects = 0.0f;
  int best = 0;
  for (int i = 0; i < kNumClasses; ++i)
  {
    objects += p[i + 1];
    if (p[i + 1] > p[best + 1])
    {
      best = i;
    }
  }
  for (int i = 0; i < kNumClasses; ++i)
  {
    d.class_probs[i] = objects > 0.0f ? p[i + 1] / objects : 0.0f;
  }
  d.cls = classAt(best);
  d.score = std::clamp(1.0 - static_cast<double>(p[0]), 0.0, 1.0);
}

int clusterTarget(const std::vector<Eigen::Vector3f>& points, const std::vector<data::Label>& labels, double margin,
                  double min_fraction)
{
  if (points.empty())
  {
    return 0;
  }
  int best_count = 0, best_target = 0;
  for (const data::Label& l : labels)
  {
    const int idx = classIndex(l.type);
    if (idx < 0 || !l.box.center.allFinite() || !std::isfinite(l.box.yaw))
    {
      continue;
    }
    const double c = std::cos(l.box.yaw), s = std::sin(l.box.yaw);
    const double hl = l.box.l / 2 + margin, hw = l.box.w / 2 + margin, hh = l.box.h / 2 + margin;
    int count = 0;
    for (const Eigen::Vector3f& p : points)
    {
      const double dx = p.x() - l.box.center.x(), dy = p.y() - l.box.center.y();
      if (std::abs(c * dx + s * dy) <= hl && std::abs(-s * dx + c * dy) <= hw &&
          std::abs(p.z() - l.box.center.z()) <= hh)
      {
        ++count;
      }
    }
    if (count > best_count)
    {
      best_count = count;
      best_target = 1 + idx;
    }
  }
  return best_count >= min_fraction * static_cast<double>(points.size()) ? best_target : 0;
}

namespace
{
// Checks the training set and the configuration; the total sample weight and the weight per
// output, for the base scores.
void checkTrainingSet(const std::vector<ClassifierSample>& samples, const ClassifierTrainConfig& config,
                      double& total_w, std::array<double, kNumClusterOutputs>& class_w)
{
  if (samples.empty())
  {
    throw Error("", "samples", "no training sample");
  }
  if (config.rounds < 0 || config.depth < 1 || config.depth > kMaxDepth || !(config.learning_rate > 0.0) ||
      !(config.l2 >= 0.0) || !(config.min_child_weight >= 0.0) || config.bins < 2 || config.bins > 255 ||
      !(config.subsample > 0.0 && config.subsample <= 1.0))
  {
    throw Error("", "config",
                "rounds >= 0, depth 1.." + std::to_string(kMaxDepth) +
                    ", learning_rate > 0, l2 >= 0, min_child_weight >= 0, bins 2..255, subsample in (0, 1]");
  }
  const std::size_t n = samples.size();
  const int nf = kNumClusterFeatures;
  const int ko = kNumClusterOutputs;
  total_w = 0.0;
  class_w.fill(0.0);
  for (std::size_t i = 0; i < n; ++i)
  {
    const ClassifierSample& s = samples[i];
    if (s.target < 0 || s.target >= ko)
    {
      throw Error("", "samples[" + std::to_string(i) + "].target", "out of range");
    }
    if (!(std::isfinite(s.weight) && s.weight >= 0.0f))
    {
      throw Error("", "samples[" + std::to_string(i) + "].weight", "negative or not finite");
    }
    for (int f = 0; f < nf; ++f)
    {
      if (!std::isfinite(s.x[f]))
      {
        throw Error("", "samples[" + std::to_string(i) + "].x[" + clusterFeatureNames()[f] + "]", "not finite");
      }
    }
    total_w += s.weight;
    class_w[s.target] += s.weight;
  }
  if (!(total_w > 0.0))
  {
    throw Error("", "samples", "all weights are zero");
  }
}

// Quantile bin edges per feature (bin b holds edges[b - 1] < x <= edges[b]) and every sample's
// bin per feature, [n][features].
void quantileBins(const std::vector<ClassifierSample>& samples, int bin_count, std::vector<std::vector<float>>& edges,
                  std::vector<std::uint8_t>& bins)
{
  const std::size_t n = samples.size();
  const int nf = kNumClusterFeatures;
  edges.assign(nf, {});
  bins.assign(n * nf, 0);
  std::vector<float> values(n);
  for (int f = 0; f < nf; ++f)
  {
    for (std::size_t i = 0; i < n; ++i)
    {
      values[i] = samples[i].x[f];
    }
    std::sort(values.begin(), values.end());
    std::vector<float>& e = edges[f];
    for (int b = 1; b < bin_count; ++b)
    {
      const float v = values[std::min(n - 1, static_cast<std::size_t>(static_cast<double>(b) * n / bin_count))];
      // An edge at the largest value would leave its right side empty.
      if (v < values.back() && (e.empty() || v > e.back()))
      {
        e.push_back(v);
      }
    }
    for (std::size_t i = 0; i < n; ++i)
    {
      bins[i * nf + f] = static_cast<std::uint8_t>(std::lower_bound(e.begin(), e.end(), samples[i].x[f]) - e.begin());
    }
  }
}

// Newton leaf values of one tree from the gradients of the samples of this round that end in
// each leaf (node_of: their leaf node, numbered after the `nodes` split nodes).
void fitLeaves(ClassifierTree& tree, const std::vector<int>& node_of, const std::vector<std::uint8_t>& in_round,
               const std::vector<double>& grad, const std::vector<double>& hess, int nodes,
               const ClassifierTrainConfig& config)
{
  std::vector<double> leaf_g(nodes + 1, 0.0), leaf_h(nodes + 1, 0.0);
  for (std::size_t i = 0; i < node_of.size(); ++i)
  {
    if (in_round[i])
    {
      leaf_g[node_of[i] - nodes] += grad[i];
      leaf_h[node_of[i] - nodes] += hess[i];
    }
  }
  for (int l = 0; l <= nodes; ++l)
  {
    tree.leaf[l] = static_cast<float>(-config.learning_rate * leaf_g[l] / (leaf_h[l] + config.l2));
  }
}
}  // namespace

ClusterClassifier trainClusterClassifier(const std::vector<ClassifierSample>& samples,
                                         const ClassifierTrainConfig& config, const std::string& training_json,
                                         ClassifierTrainLog* log)
{
  double total_w = 0.0;
  std::array<double, kNumClusterOutputs> class_w{};
  checkTrainingSet(samples, config, total_w, class_w);
  const std::size_t n = samples.size();
  const int nf = kNumClusterFeatures;
  const int ko = kNumClusterOutputs;
  std::vector<std::vector<float>> edges;
  std::vector<std::uint8_t> bins;
  quantileBins(samples, config.bins, edges, bins);

  ClusterScores base{};
  for (int k = 0; k < ko; ++k)
  {
    base[k] = static_cast<float>(std::log(std::max(class_w[k] / total_w, 1e-4)));
  }
  std::vector<float> raw(n * ko);
  for (std::size_t i = 0; i < n; ++i)
  {
    std::copy(base.begin(), base.end(), raw.begin() + i * ko);
  }

  const int depth = config.depth;
  const int nodes = splitNodes(depth);
  const int max_bins = config.bins;
  std::vector<ClassifierTree> trees;
  std::vector<float> prob(n * ko);
  std::vector<double> grad(n), hess(n);
  std::vector<std::uint8_t> in_round(n);
  std::vector<int> node_of(n);
  std::uint64_t rng = config.seed;
  // Histograms of one level: [node][feature][bin] -> (sum g, sum h).
  std::vector<double> hist_g, hist_h;
  for (int round = 0; round < config.rounds; ++round)
  {
    double loss = 0.0;
    for (std::size_t i = 0; i < n; ++i)
    {
      ClusterScores s;
      std::copy(raw.begin() + i * ko, raw.begin() + (i + 1) * ko, s.begin());
      softmax(s);
      std::copy(s.begin(), s.end(), prob.begin() + i * ko);
      loss -= samples[i].weight * std::log(std::max(s[samples[i].target], 1e-12f));
      in_round[i] = config.subsample >= 1.0 || static_cast<double>(splitmix(rng) >> 11) * 0x1.0p-53 < config.subsample;
    }
    if (log)
    {
      log->loss.push_back(loss / total_w);
    }
    for (int k = 0; k < ko; ++k)
    {
      ClassifierTree tree;
      tree.output = k;
      tree.feature.assign(nodes, -1);
      tree.threshold.assign(nodes, 0.0f);
      tree.leaf.assign(nodes + 1, 0.0f);
      for (std::size_t i = 0; i < n; ++i)
      {
        const double p = prob[i * ko + k];
        const double w = samples[i].weight;
        grad[i] = w * (p - (samples[i].target == k ? 1.0 : 0.0));
        hess[i] = w * std::max(p * (1.0 - p), 1e-6);
        node_of[i] = 0;
      }
      for (int level = 0; level < depth; ++level)
      {
        const int first = splitNodes(level);
        const int count = 1 << level;
        hist_g.assign(static_cast<std::size_t>(count) * nf * max_bins, 0.0);
        hist_h.assign(hist_g.size(), 0.0);
        for (std::size_t i = 0; i < n; ++i)
        {
          if (!in_round[i])
          {
            continue;
          }
          const std::size_t off = static_cast<std::size_t>(node_of[i] - first) * nf * max_bins;
          const std::uint8_t* b = &bins[i * nf];
          for (int f = 0; f < nf; ++f)
          {
            hist_g[off + f * max_bins + b[f]] += grad[i];
            hist_h[off + f * max_bins + b[f]] += hess[i];
          }
        }
        for (int c = 0; c < count; ++c)
        {
          const std::size_t off = static_cast<std::size_t>(c) * nf * max_bins;
          double g_all = 0.0, h_all = 0.0;
          for (int b = 0; b < max_bins; ++b)
          {
            g_all += hist_g[off + b];
            h_all += hist_h[off + b];
          }
          const double parent = g_all * g_all / (h_all + config.l2);
          double best_gain = 1e-9;
          int best_f = -1, best_b = 0;
          for (int f = 0; f < nf; ++f)
          {
            const int nb = static_cast<int>(edges[f].size());
            double gl = 0.0, hl = 0.0;
            for (int b = 0; b < nb; ++b)
            {
              gl += hist_g[off + f * max_bins + b];
              hl += hist_h[off + f * max_bins + b];
              const double gr = g_all - gl, hr = h_all - hl;
              if (hl < config.min_child_weight || hr < config.min_child_weight)
              {
                continue;
              }
              const double gain = gl * gl / (hl + config.l2) + gr * gr / (hr + config.l2) - parent;
              if (gain > best_gain)
              {
                best_gain = gain;
                best_f = f;
                best_b = b;
              }
            }
          }
          tree.feature[first + c] = best_f;
          tree.threshold[first + c] = best_f >= 0 ? edges[best_f][best_b] : 0.0f;
        }
        for (std::size_t i = 0; i < n; ++i)
        {
          const int node = node_of[i];
          const int f = tree.feature[node];
          node_of[i] = 2 * node + 1 + (f >= 0 && samples[i].x[f] > tree.threshold[node] ? 1 : 0);
        }
      }
      fitLeaves(tree, node_of, in_round, grad, hess, nodes, config);
      for (std::size_t i = 0; i < n; ++i)
      {
        raw[i * ko + k] += tree.leaf[node_of[i] - nodes];
      }
      trees.push_back(std::move(tree));
    }
  }
  return ClusterClassifier(depth, base, std::move(trees), training_json);
}

}  // namespace perception
}  // namespace dh_vlm
