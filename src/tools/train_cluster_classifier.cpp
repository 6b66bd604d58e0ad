// train_cluster_classifier: trains the detector's object-versus-clutter and class model
// (cluster_classifier.h) on labelled clusters. Every sweep of the given data sets runs the
// detector's front end (crop, voxel grid, ground, clusters, box fit, features: the same code
// as at run time); a cluster is a positive of class C when most of its points lie in a label
// box of class C (grown by --margin), else clutter. Sources: generated V2X-Seq-SPD roots
// (synthesize_spd; both sides, each against its own LiDAR labels) and DAIR-V2X-C roots (each
// side's sweeps against its own labels; only clusters inside the labelled camera view count,
// the labels cover nothing else). Deterministic for a seed. Links dh_vlm_perception; no ROS.
#include "cli.h"
#include "dair_parts.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/dair_v2x_c_sides.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/perception/cluster_classifier.h"
#include "dh_vlm/perception/side_perception.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

namespace
{
using dh_vlm::perception::ClassifierSample;
using dh_vlm::perception::kNumClusterOutputs;

struct SourceCounts
{
  std::string name;
  int frames = 0;
  std::array<int, kNumClusterOutputs> per_target{};
  int outside_view = 0;
};

// Weight of a sample from real data relative to a generated one, set from --real-weight.
struct Collector
{
  double margin = 0.3;
  double min_fraction = 0.5;
  std::vector<ClassifierSample> samples;
  std::vector<bool> real;

  void addFrame(const dh_vlm::perception::LidarDetector& detector, const dh_vlm::data::PointCloud& cloud,
                const std::vector<dh_vlm::data::Label>& labels, const dh_vlm::data::CameraView* view, bool is_real,
                SourceCounts& counts)
  {
    for (const dh_vlm::perception::ClusterCandidate& c : detector.candidates(cloud))
    {
      if (view)
      {
        Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
        for (const Eigen::Vector3f& p : c.points)
        {
          centroid += p.cast<double>();
        }
        centroid /= static_cast<double>(c.points.size());
        if (!view->sees(centroid))
        {
          ++counts.outside_view;
          continue;
        }
      }
      ClassifierSample s;
      s.x = c.features;
      s.target = dh_vlm::perception::clusterTarget(c.points, labels, margin, min_fraction);
      samples.push_back(s);
      real.push_back(is_real);
      ++counts.per_target[s.target];
    }
    ++counts.frames;
  }
};

dh_vlm::perception::LidarDetector frontEnd(dh_vlm::perception::Side side)
{
  dh_vlm::perception::DetectorConfig d = dh_vlm::perception::SidePerceptionConfig::defaults(side).detector;
  // candidates() does not classify: no model needed to collect its input.
  d.classifier = dh_vlm::perception::ClusterClassifierKind::kSizeRules;
  return dh_vlm::perception::LidarDetector(d);
}

void collectSpd(const std::string& root, int stride, Collector& col, std::vector<SourceCounts>& sources)
{
  using namespace dh_vlm;
  data::DatasetOptions options;
  options.skip_missing = true;
  const data::SpdDataset ds(root, options);
  const perception::LidarDetector veh = frontEnd(perception::Side::kVehicle);
  const perception::LidarDetector inf = frontEnd(perception::Side::kInfrastructure);
  SourceCounts vc{root + " (generated, vehicle side)"}, ic{root + " (generated, infrastructure side)"};
  for (std::size_t i = 0; i < ds.vehicleFrames().size(); i += stride)
  {
    const data::SpdVehicleFrame& f = ds.vehicleFrames()[i];
    col.addFrame(veh, ds.loadVehicleCloud(f), ds.loadVehicleLidarLabels(f), nullptr, false, vc);
  }
  for (std::size_t i = 0; i < ds.infrastructureFrames().size(); i += stride)
  {
    const data::SpdInfraFrame& f = ds.infrastructureFrames()[i];
    col.addFrame(inf, ds.loadInfrastructureCloud(f), ds.loadInfrastructureLidarLabels(f), nullptr, false, ic);
  }
  sources.push_back(vc);
  sources.push_back(ic);
}

void collectDair(const std::string& root, const std::string& part, Collector& col, std::vector<SourceCounts>& sources)
{
  using namespace dh_vlm;
  const std::int64_t cut = tools::dairPartCut(root);
  for (const data::DairSide side : {data::DairSide::kVehicle, data::DairSide::kInfrastructure})
  {
    const bool vehicle = side == data::DairSide::kVehicle;
    const perception::LidarDetector det =
        frontEnd(vehicle ? perception::Side::kVehicle : perception::Side::kInfrastructure);
    SourceCounts counts{root + " (real, " + (vehicle ? "vehicle" : "infrastructure") + " side, " + part + ")"};
    for (const data::DairSideSweep& f : data::readDairV2xCSideFrames(root, side))
    {
      if (!tools::inDairPart(f.pointcloud_timestamp_us, part, cut))
      {
        continue;
      }
      const std::optional<data::CameraView> view = data::dairSideCameraView(f);
      std::vector<data::Label> labels;
      for (const data::Label& l : data::readLabels(f.label_path))
      {
        // Zero-size boxes are 2-D-only annotations (at the origin): no cluster can be one.
        if (l.box.l > 0.0 && l.box.w > 0.0 && l.box.h > 0.0)
        {
          labels.push_back(l);
        }
      }
      col.addFrame(det, data::readPcd(f.pointcloud_path), labels, view ? &*view : nullptr, true, counts);
    }
    sources.push_back(counts);
  }
}

}  // namespace

int main(int argc, char** argv)
{
  using dh_vlm::tools::integerIn;
  std::vector<std::string> spd_roots, dair_roots;
  std::string out;
  std::string dair_part = "all";
  int spd_stride = 1;
  double real_weight = 4.0;
  double balance_power = 0.5;
  double max_class_weight = 20.0;
  Collector col;
  dh_vlm::perception::ClassifierTrainConfig tc;
  CLI::App app{
      "Trains the LiDAR detector's cluster classifier (object vs clutter and class) on labelled clusters "
      "of generated V2X-Seq-SPD and real DAIR-V2X-C data and writes the model file.",
      "train_cluster_classifier"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--out", out, "model file to write (JSON), e.g. models/perception/cluster_classifier.json")
      ->required();
  app.add_option("--spd", spd_roots, "generated V2X-Seq-SPD root (synthesize_spd --out); repeatable");
  app.add_option("--dair", dair_roots,
                 "DAIR-V2X-C root (vehicle-side/, infrastructure-side/, cooperative/); repeatable");
  app.add_option("--dair-part", dair_part,
                 "DAIR-V2X-C sweeps used: all, or the early / late half (cut at the median cooperative pair time)")
      ->check(CLI::IsMember(dh_vlm::tools::dairPartChoices()))
      ->capture_default_str();
  app.add_option("--spd-stride", spd_stride, "use every k-th generated frame of each side")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--real-weight", real_weight, "weight of a real cluster relative to a generated one")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--balance-power", balance_power,
                 "object classes weigh (clutter count / class count)^p, at least 1 and at most --max-class-weight")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option("--max-class-weight", max_class_weight, "cap of the class weight")
      ->check(CLI::Range(1.0, 1000.0))
      ->capture_default_str();
  app.add_option("--margin", col.margin, "label boxes grow by this (m) when counting a cluster's points in them")
      ->check(CLI::Range(0.0, 2.0))
      ->capture_default_str();
  app.add_option("--min-fraction", col.min_fraction,
                 "share of a cluster's points in a label box that makes it positive")
      ->check(CLI::Range(0.01, 1.0))
      ->capture_default_str();
  app.add_option("--rounds", tc.rounds, "boosting rounds (one tree per output each)")
      ->check(integerIn(1))
      ->capture_default_str();
  app.add_option("--depth", tc.depth, "tree depth")->check(integerIn(1, 8))->capture_default_str();
  app.add_option("--learning-rate", tc.learning_rate, "shrinkage of each tree")
      ->check(CLI::Range(1e-4, 1.0))
      ->capture_default_str();
  app.add_option("--l2", tc.l2, "L2 penalty of the leaf values")->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--bins", tc.bins, "histogram bins per feature")->check(integerIn(2, 255))->capture_default_str();
  app.add_option("--subsample", tc.subsample, "share of the samples each round sees")
      ->check(CLI::Range(0.01, 1.0))
      ->capture_default_str();
  app.add_option("--seed", tc.seed, "seed of the row subsampling")->capture_default_str();
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  try
  {
    if (spd_roots.empty() && dair_roots.empty())
    {
      throw dh_vlm::Error("", "", "no data: give at least one --spd or --dair root");
    }
    std::vector<SourceCounts> sources;
    for (const std::string& r : spd_roots)
    {
      collectSpd(r, spd_stride, col, sources);
    }
    for (const std::string& r : dair_roots)
    {
      collectDair(r, dair_part, col, sources);
    }
    std::array<double, kNumClusterOutputs> count{};
    for (const ClassifierSample& s : col.samples)
    {
      count[s.target] += 1.0;
    }
    std::array<double, kNumClusterOutputs> class_weight{};
    for (int k = 0; k < kNumClusterOutputs; ++k)
    {
      class_weight[k] = k == 0 || count[k] == 0.0
                            ? 1.0
                            : std::clamp(std::pow(count[0] / count[k], balance_power), 1.0, max_class_weight);
    }
    for (std::size_t i = 0; i < col.samples.size(); ++i)
    {
      ClassifierSample& s = col.samples[i];
      s.weight = static_cast<float>(class_weight[s.target] * (col.real[i] ? real_weight : 1.0));
    }
    const auto& names = dh_vlm::perception::clusterOutputNames();
    nlohmann::json info;
    info["tool"] = "train_cluster_classifier";
    info["spd_roots"] = spd_roots;
    info["dair_roots"] = dair_roots;
    info["dair_part"] = dair_part;
    info["spd_stride"] = spd_stride;
    info["real_weight"] = real_weight;
    info["balance_power"] = balance_power;
    info["max_class_weight"] = max_class_weight;
    info["margin"] = col.margin;
    info["min_fraction"] = col.min_fraction;
    info["rounds"] = tc.rounds;
    info["depth"] = tc.depth;
    info["learning_rate"] = tc.learning_rate;
    info["l2"] = tc.l2;
    info["bins"] = tc.bins;
    info["subsample"] = tc.subsample;
    info["seed"] = tc.seed;
    nlohmann::json src = nlohmann::json::array();
    for (const SourceCounts& s : sources)
    {
      nlohmann::json per = nlohmann::json::object();
      for (int k = 0; k < kNumClusterOutputs; ++k)
      {
        if (s.per_target[k] > 0)
        {
          per[names[k]] = s.per_target[k];
        }
      }
      src.push_back({{"source", s.name}, {"frames", s.frames}, {"clusters", per}, {"outside_view", s.outside_view}});
      std::fprintf(stderr, "train_cluster_classifier: %s: %d frames, %s, %d clusters outside the camera view\n",
                   s.name.c_str(), s.frames, per.dump().c_str(), s.outside_view);
    }
    info["sources"] = src;
    dh_vlm::perception::ClassifierTrainLog log;
    const dh_vlm::perception::ClusterClassifier model =
        dh_vlm::perception::trainClusterClassifier(col.samples, tc, info.dump(), &log);
    for (std::size_t r = 0; r < log.loss.size(); ++r)
    {
      if (r % 20 == 0 || r + 1 == log.loss.size())
      {
        std::fprintf(stderr, "round %zu: weighted log loss %.4f\n", r, log.loss[r]);
      }
    }
    // Training-set confusion of object vs clutter at 0.5 (a sanity check, not a score).
    int tp = 0, fp = 0, fn = 0, correct_class = 0;
    for (const ClassifierSample& s : col.samples)
    {
      dh_vlm::perception::Detection d;
      model.classify(d, s.x);
      const bool pos = d.score >= 0.5;
      tp += pos && s.target > 0;
      fp += pos && s.target == 0;
      fn += !pos && s.target > 0;
      correct_class += pos && s.target > 0 && 1 + dh_vlm::perception::classIndex(d.cls) == s.target;
    }
    std::fprintf(stderr,
                 "training set at score 0.5: %d objects found, %d missed, %d clutter kept, %d with the right class "
                 "(%zu samples)\n",
                 tp, fn, fp, correct_class, col.samples.size());
    model.save(out);
    nlohmann::json result = {{"out", out},
                             {"samples", col.samples.size()},
                             {"trees", model.trees().size()},
                             {"final_loss", log.loss.empty() ? 0.0 : log.loss.back()},
                             {"training", info}};
    std::printf("%s\n", result.dump(2).c_str());
  }
  catch (const std::exception& e)
  {
    std::cerr << "train_cluster_classifier: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
