// evaluate_perception: runs SidePerception on every sweep of each side and QueryFusion on the
// cooperative pairs of a V2X-Seq-SPD (or DAIR-V2X-C) data set, and scores them against the
// labels with detection_metrics.h: per side and for the fused set, precision / recall / AP at
// 2 m BEV centre distance per class, range-limited recall for the targets (Car within 50 m,
// Pedestrian within 30 m), id switches per 100 frames, velocity error, and the recall of the
// agents that only the roadside labels (the vehicle does not see them) after fusion.
// Links dh_vlm_fusion (perception, data); no ROS, no libtorch.
#include "cli.h"
#include "dair_parts.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/dair_v2x_c_sides.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/detection_metrics.h"
#include "dh_vlm/perception/side_perception.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace
{
using dh_vlm::data::ObjectClass;
using dh_vlm::perception::ClassMetrics;
using dh_vlm::perception::DetectionEvaluator;
using dh_vlm::perception::EvalBox;
using dh_vlm::perception::MatchConfig;

constexpr double kCarRange = 50.0;
// --dump: one JSON line per scored frame (output, frame, predictions, labels) for analysis.
std::FILE* g_dump = nullptr;
constexpr double kPedestrianRange = 30.0;

// The roadside background (background_model.h), off unless asked for: one model per
// intersection, learned online over the roadside sweeps in time order (--online-background),
// started from --background FILE for the file's intersection (a file of another intersection
// is refused).
struct BackgroundSetting
{
  bool enabled = false;
  std::string file;
  std::map<std::string, std::shared_ptr<dh_vlm::perception::BackgroundModel>> models;

  std::shared_ptr<dh_vlm::perception::BackgroundModel> modelFor(const std::string& intersection,
                                                                const Eigen::Isometry3d& sensor_to_world)
  {
    if (!enabled)
    {
      return nullptr;
    }
    auto& m = models[intersection];
    // A model is of one sensor pose: a sequence whose roadside LiDAR stands elsewhere (a
    // generated data set may move it) starts a fresh one; a file's pose is checked below.
    if (m && file.empty())
    {
      const dh_vlm::perception::PoseDifference d =
          dh_vlm::perception::poseDifference(m->identity().sensor_to_world, sensor_to_world);
      const dh_vlm::perception::BackgroundExpectation tolerance;
      if (d.translation > tolerance.translation_tolerance || d.rotation_deg > tolerance.rotation_tolerance_deg)
      {
        m.reset();
      }
    }
    else if (m)
    {
      dh_vlm::perception::BackgroundExpectation expect;
      expect.check_pose = true;
      expect.sensor_to_world = sensor_to_world;
      dh_vlm::perception::checkBackgroundIdentity(m->identity(), expect, file);
    }
    if (!m && !file.empty())
    {
      // Another intersection or a moved sensor is refused (the error names the file and field).
      dh_vlm::perception::BackgroundExpectation expect;
      expect.intersection = intersection;
      expect.check_pose = true;
      expect.sensor_to_world = sensor_to_world;
      m = std::make_shared<dh_vlm::perception::BackgroundModel>(
          dh_vlm::perception::BackgroundModel::load(file, expect));
    }
    if (!m)
    {
      m = std::make_shared<dh_vlm::perception::BackgroundModel>(
          dh_vlm::perception::BackgroundModelConfig(),
          dh_vlm::perception::BackgroundIdentity{intersection, "", sensor_to_world});
    }
    return m;
  }
};
BackgroundSetting g_background;

// The evaluators of one output (a side's detections, its tracks, or the fused set).
nlohmann::json boxesJson(const std::vector<EvalBox>& boxes)
{
  nlohmann::json out = nlohmann::json::array();
  for (const EvalBox& b : boxes)
  {
    out.push_back({{"class", dh_vlm::data::objectClassName(b.cls)},
                   {"score", b.score},
                   {"id", b.track_id},
                   {"xyz", {b.box.center.x(), b.box.center.y(), b.box.center.z()}},
                   {"lwh", {b.box.l, b.box.w, b.box.h}},
                   {"yaw", b.box.yaw},
                   {"v", {b.velocity.x(), b.velocity.y()}},
                   {"subset", b.in_subset}});
  }
  return out;
}

struct Scorer
{
  std::string name;
  bool tracked = false;
  DetectionEvaluator all;
  DetectionEvaluator car_range;
  DetectionEvaluator pedestrian_range;
  DetectionEvaluator agnostic;  // class-agnostic: subset recall regardless of class

  Scorer(std::string n, bool t)
      : name(std::move(n)),
        tracked(t),
        car_range(MatchConfig{2.0, true, kCarRange}),
        pedestrian_range(MatchConfig{2.0, true, kPedestrianRange}),
        agnostic(MatchConfig{2.0, false})
  {
  }
  void add(const std::string& sequence, const std::vector<EvalBox>& preds, const std::vector<EvalBox>& gts)
  {
    if (g_dump)
    {
      dump(sequence, preds, gts);
    }
    all.addFrame(sequence, preds, gts);
    car_range.addFrame(sequence, preds, gts);
    pedestrian_range.addFrame(sequence, preds, gts);
    agnostic.addFrame(sequence, preds, gts);
  }
  void dump(const std::string& sequence, const std::vector<EvalBox>& preds, const std::vector<EvalBox>& gts) const
  {
    const nlohmann::json j = {{"output", name},
                              {"sequence", sequence},
                              {"frame", all.frames()},
                              {"predictions", boxesJson(preds)},
                              {"labels", boxesJson(gts)}};
    std::fprintf(g_dump, "%s\n", j.dump().c_str());
  }
};

nlohmann::json metricsJson(const ClassMetrics& m)
{
  return {{"labels", m.num_gt},       {"predictions", m.num_pred}, {"true_positives", m.true_positives},
          {"precision", m.precision}, {"recall", m.recall},        {"ap", m.ap}};
}

nlohmann::json numberOrNull(double x)
{
  return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr);
}

nlohmann::json scorerJson(const Scorer& s)
{
  nlohmann::json j;
  j["frames"] = s.all.frames();
  j["overall"] = metricsJson(s.all.overall());
  nlohmann::json per_class = nlohmann::json::object();
  for (const ObjectClass c : s.all.classes())
  {
    per_class[dh_vlm::data::objectClassName(c)] = metricsJson(s.all.metrics(c));
  }
  j["per_class"] = per_class;
  j["car_within_50m"] = metricsJson(s.car_range.metrics(ObjectClass::kCar));
  j["pedestrian_within_30m"] = metricsJson(s.pedestrian_range.metrics(ObjectClass::kPedestrian));
  j["class_agnostic"] = metricsJson(s.agnostic.overall());
  if (s.tracked)
  {
    j["id_switches"] = s.all.idSwitches();
    j["id_switches_per_100_frames"] = s.all.idSwitchesPer100Frames();
    j["velocity_error_mps"] = numberOrNull(s.all.meanVelocityError());
    j["velocity_pairs"] = s.all.velocityPairs();
  }
  if (s.all.subsetLabels() > 0)
  {
    j["hidden_labels"] = s.all.subsetLabels();
    j["hidden_recall_class_aware"] = numberOrNull(s.all.subsetRecall());
    j["hidden_recall"] = numberOrNull(s.agnostic.subsetRecall());
  }
  return j;
}

std::string fmt(double x, const char* f = "%.3f")
{
  if (!std::isfinite(x))
  {
    return "-";
  }
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, x);
  return buf;
}

void printScorer(const Scorer& s)
{
  const ClassMetrics o = s.all.overall();
  std::printf("\n== %s (%d frames)\n", s.name.c_str(), s.all.frames());
  std::printf("%-14s %7s %7s %7s %7s %7s %7s\n", "class", "labels", "preds", "tp", "prec", "recall", "AP");
  for (const ObjectClass c : s.all.classes())
  {
    const ClassMetrics m = s.all.metrics(c);
    std::printf("%-14s %7d %7d %7d %7s %7s %7s\n", dh_vlm::data::objectClassName(c).c_str(), m.num_gt, m.num_pred,
                m.true_positives, fmt(m.precision).c_str(), fmt(m.recall).c_str(), fmt(m.ap).c_str());
  }
  std::printf("%-14s %7d %7d %7d %7s %7s %7s  (AP: mean over labelled classes)\n", "all", o.num_gt, o.num_pred,
              o.true_positives, fmt(o.precision).c_str(), fmt(o.recall).c_str(), fmt(o.ap).c_str());
  const ClassMetrics a = s.agnostic.overall();
  std::printf("%-14s %7d %7d %7d %7s %7s %7s\n", "any class", a.num_gt, a.num_pred, a.true_positives,
              fmt(a.precision).c_str(), fmt(a.recall).c_str(), fmt(a.ap).c_str());
  const ClassMetrics car = s.car_range.metrics(ObjectClass::kCar);
  const ClassMetrics ped = s.pedestrian_range.metrics(ObjectClass::kPedestrian);
  std::printf(
      "Car within %.0f m: recall %s precision %s (%d labels)   Pedestrian within %.0f m: recall %s "
      "precision %s (%d labels)\n",
      kCarRange, fmt(car.recall).c_str(), fmt(car.precision).c_str(), car.num_gt, kPedestrianRange,
      fmt(ped.recall).c_str(), fmt(ped.precision).c_str(), ped.num_gt);
  if (s.tracked)
  {
    std::printf("id switches %d (%s per 100 frames), velocity error %s m/s over %d pairs\n", s.all.idSwitches(),
                fmt(s.all.idSwitchesPer100Frames(), "%.2f").c_str(), fmt(s.all.meanVelocityError()).c_str(),
                s.all.velocityPairs());
  }
  if (s.all.subsetLabels() > 0)
  {
    std::printf("vehicle-hidden agents: %d labels, recall %s (any class), %s (same class)\n", s.all.subsetLabels(),
                fmt(s.agnostic.subsetRecall()).c_str(), fmt(s.all.subsetRecall()).c_str());
  }
}

EvalBox labelBox(const dh_vlm::data::Label& l)
{
  EvalBox b;
  b.box = l.box;
  b.cls = l.type;
  b.track_id = l.track_id;
  return b;
}

EvalBox detectionBox(const dh_vlm::perception::Detection& d)
{
  EvalBox b;
  b.box = d.box;
  b.cls = d.cls;
  b.score = d.score;
  return b;
}

// An agent query as a prediction; its velocity over ground is velocity + ego_velocity.
EvalBox agentBox(const dh_vlm::perception::AgentQuery& q, const Eigen::Vector3d& ego_velocity)
{
  EvalBox b;
  b.box.center = q.center;
  b.box.l = q.length;
  b.box.w = q.width;
  b.box.h = q.height;
  b.box.yaw = q.yaw;
  b.cls = dh_vlm::data::parseObjectClass(q.category);
  b.score = q.score;
  b.track_id = q.track_id >= 0 ? std::to_string(q.track_id) : "";
  b.velocity = (q.velocity + ego_velocity).head<2>();
  b.has_velocity = true;
  return b;
}

// Over-ground BEV velocities of labels from their track's world positions in the neighbouring
// frames (central difference where both exist), in the axes of each frame's sensor.
// frames[k] = (stamp s, sensor_to_world, labels in the sensor frame).
struct LabelledFrame
{
  double stamp = 0.0;
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  std::vector<EvalBox> labels;
};

void fillLabelVelocities(std::vector<LabelledFrame>& frames)
{
  std::vector<std::map<std::string, Eigen::Vector3d>> world(frames.size());
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    for (const EvalBox& b : frames[k].labels)
    {
      if (!b.track_id.empty() && b.track_id != "-1")
      {
        world[k][b.track_id] = frames[k].sensor_to_world * b.box.center;
      }
    }
  }
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    for (EvalBox& b : frames[k].labels)
    {
      const auto cur = world[k].find(b.track_id);
      if (cur == world[k].end())
      {
        continue;
      }
      const std::size_t a = k > 0 && world[k - 1].count(b.track_id) ? k - 1 : k;
      const std::size_t c = k + 1 < frames.size() && world[k + 1].count(b.track_id) ? k + 1 : k;
      if (a == c || !(frames[c].stamp > frames[a].stamp))
      {
        continue;
      }
      const Eigen::Vector3d v =
          (world[c].at(b.track_id) - world[a].at(b.track_id)) / (frames[c].stamp - frames[a].stamp);
      b.velocity = (frames[k].sensor_to_world.linear().transpose() * v).head<2>();
      b.has_velocity = b.velocity.allFinite();
    }
  }
}

struct SideResult
{
  double stamp = 0.0;
  Eigen::Vector3d ego_velocity = Eigen::Vector3d::Zero();
  std::vector<dh_vlm::perception::AgentQuery> agents;
};

struct Timing
{
  double sum_ms = 0.0;
  double max_ms = 0.0;
  int sweeps = 0;
  // Detector stages (DetectorStats), the tracker and the background learning, summed over the sweeps.
  double crop_ms = 0.0, voxel_ms = 0.0, ground_ms = 0.0, background_ms = 0.0, cluster_ms = 0.0, fit_ms = 0.0;
  double box_ms = 0.0, features_ms = 0.0, classify_ms = 0.0, detect_ms = 0.0, track_ms = 0.0, learn_ms = 0.0;
  void add(double ms)
  {
    sum_ms += ms;
    max_ms = std::max(max_ms, ms);
    ++sweeps;
  }
  // A side's sweep: detect + track + agent queries (the map queries are not timed here).
  void add(const dh_vlm::perception::SideOutput& o)
  {
    add(o.timing.detect_ms + o.timing.track_ms + o.timing.queries_ms);
    crop_ms += o.detector.crop_ms;
    voxel_ms += o.detector.voxel_ms;
    ground_ms += o.detector.ground_ms;
    background_ms += o.detector.background_ms;
    cluster_ms += o.detector.cluster_ms;
    fit_ms += o.detector.fit_ms;
    box_ms += o.detector.box_ms;
    features_ms += o.detector.features_ms;
    classify_ms += o.detector.classify_ms;
    detect_ms += o.timing.detect_ms;
    track_ms += o.timing.track_ms;
    learn_ms += o.timing.background_ms;
  }
  double mean() const
  {
    return sweeps > 0 ? sum_ms / sweeps : 0.0;
  }
  double perSweep(double total) const
  {
    return sweeps > 0 ? total / sweeps : 0.0;
  }
};

// Outputs per frame against labels per frame: all of a side's detections and agents, and those
// inside the score region (the labelled camera view on DAIR-V2X-C; everything on SPD).
struct FrameCounts
{
  int frames = 0;
  long detections = 0, detections_in_region = 0, agents = 0, agents_in_region = 0, labels = 0;
  // Labels left out for having no 3-D box (DAIR-V2X-C's zero-size 2-D-only annotations).
  long labels_without_box = 0;
  void add(int d, int d_in, int a, int a_in, int l)
  {
    ++frames;
    detections += d;
    detections_in_region += d_in;
    agents += a;
    agents_in_region += a_in;
    labels += l;
  }
  double per(long x) const
  {
    return frames > 0 ? static_cast<double>(x) / frames : 0.0;
  }
};

// How the sides' front ends are set up (the tool's options over SidePerceptionConfig::defaults).
struct PerceptionOptions
{
  dh_vlm::perception::ClusterClassifierKind classifier = dh_vlm::perception::ClusterClassifierKind::kModel;
  std::shared_ptr<const dh_vlm::perception::ClusterClassifier> model;
  double min_detection_score = std::numeric_limits<double>::quiet_NaN();
  double confirm_score = std::numeric_limits<double>::quiet_NaN();
  double instant_confirm_score = std::numeric_limits<double>::quiet_NaN();
  double duplicate_margin = std::numeric_limits<double>::quiet_NaN();
  bool camera_region = true;
  // Pixels the camera view grows by on each side (a box centre just outside the image is
  // still a labelled object's).
  double view_margin_px = 400.0;

  dh_vlm::perception::SidePerceptionConfig config(dh_vlm::perception::Side side) const
  {
    dh_vlm::perception::SidePerceptionConfig c = dh_vlm::perception::SidePerceptionConfig::defaults(side);
    c.detector.classifier = classifier;
    if (std::isfinite(min_detection_score))
    {
      c.detector.min_detection_score = min_detection_score;
    }
    if (std::isfinite(confirm_score))
    {
      c.tracker.confirm_score = confirm_score;
    }
    if (std::isfinite(duplicate_margin) && side == dh_vlm::perception::Side::kVehicle)
    {
      c.detector.duplicate_margin = duplicate_margin;
    }
    if (std::isfinite(instant_confirm_score))
    {
      c.tracker.instant_confirm_score = instant_confirm_score;
    }
    return c;
  }
};

void printCounts(const char* side, const FrameCounts& c, const Timing& t)
{
  if (c.frames == 0)
  {
    return;
  }
  std::printf(
      "%s: %d frames; per frame %.1f labels, %.1f detections (%.1f in the score region, %.2fx the labels), %.1f "
      "agents (%.1f in region); ms per sweep: %.1f (detect %.1f: ground %.1f, clusters %.1f, fit + classify "
      "%.1f; track %.1f); %ld labels without a 3-D box left out\n",
      side, c.frames, c.per(c.labels), c.per(c.detections), c.per(c.detections_in_region),
      c.labels > 0 ? static_cast<double>(c.detections_in_region) / c.labels : 0.0, c.per(c.agents),
      c.per(c.agents_in_region), t.mean(), t.perSweep(t.detect_ms), t.perSweep(t.ground_ms), t.perSweep(t.cluster_ms),
      t.perSweep(t.fit_ms), t.perSweep(t.track_ms), c.labels_without_box);
}

// --stage-times: the detector's stages per sweep (means over the sweeps, ms).
void printStageTimes(const char* side, const Timing& t)
{
  if (t.sweeps == 0)
  {
    return;
  }
  std::printf(
      "%s stage ms per sweep (%d sweeps): crop %.2f, voxel %.2f, ground %.2f, background lookup %.2f, clusters "
      "%.2f, fit + classify %.2f (box %.2f, features %.2f, classify %.2f), detect %.2f; track %.2f; background "
      "learning %.2f (not in the sweep time); sweep %.2f\n",
      side, t.sweeps, t.perSweep(t.crop_ms), t.perSweep(t.voxel_ms), t.perSweep(t.ground_ms),
      t.perSweep(t.background_ms), t.perSweep(t.cluster_ms), t.perSweep(t.fit_ms), t.perSweep(t.box_ms),
      t.perSweep(t.features_ms), t.perSweep(t.classify_ms), t.perSweep(t.detect_ms), t.perSweep(t.track_ms),
      t.perSweep(t.learn_ms), t.mean());
}

nlohmann::json stageTimesJson(const Timing& t)
{
  return {{"crop_ms", t.perSweep(t.crop_ms)},
          {"voxel_ms", t.perSweep(t.voxel_ms)},
          {"ground_ms", t.perSweep(t.ground_ms)},
          {"background_lookup_ms", t.perSweep(t.background_ms)},
          {"cluster_ms", t.perSweep(t.cluster_ms)},
          {"fit_classify_ms", t.perSweep(t.fit_ms)},
          {"box_ms", t.perSweep(t.box_ms)},
          {"features_ms", t.perSweep(t.features_ms)},
          {"classify_ms", t.perSweep(t.classify_ms)},
          {"detect_ms", t.perSweep(t.detect_ms)},
          {"track_ms", t.perSweep(t.track_ms)},
          {"background_learning_ms", t.perSweep(t.learn_ms)},
          {"sweep_ms", t.mean()}};
}

nlohmann::json countsJson(const FrameCounts& c, const Timing& t)
{
  return {{"frames", c.frames},
          {"labels", c.per(c.labels)},
          {"detections", c.per(c.detections)},
          {"detections_in_region", c.per(c.detections_in_region)},
          {"agents", c.per(c.agents)},
          {"agents_in_region", c.per(c.agents_in_region)},
          {"labels_without_box", c.labels_without_box},
          {"ms_per_sweep", t.mean()},
          {"detect_ms", t.perSweep(t.detect_ms)},
          {"track_ms", t.perSweep(t.track_ms)}};
}

struct Evaluation
{
  Scorer veh_det{"vehicle side: detections (per sweep, vehicle-side labels)", false};
  Scorer veh_trk{"vehicle side: agent queries (confirmed tracks, vehicle-side labels)", true};
  Scorer inf_det{"infrastructure side: detections (per sweep, infrastructure-side labels)", false};
  Scorer inf_trk{"infrastructure side: agent queries (confirmed tracks, infrastructure-side labels)", true};
  Scorer fused{"fused (QueryFusion output in vehicle_lidar, cooperative labels)", true};
  Scorer veh_only{"vehicle side alone against cooperative labels (no fusion)", true};
  Timing veh_time, inf_time, fusion_time;
  FrameCounts veh_counts, inf_counts;
  dh_vlm::fusion::FusionCounters fusion_counters;
  int sequences = 0;
};

// One side of one sequence: runs perception on every frame in order, scores detections and
// tracks, returns the outputs by frame id for the fusion.
template <typename Frame, typename LoadFn>
std::map<std::string, SideResult> runSide(dh_vlm::perception::Side side, const std::string& sequence,
                                          const std::vector<const Frame*>& frames, const dh_vlm::data::HdMap* map,
                                          LoadFn load, const PerceptionOptions& po, Scorer& det, Scorer& trk,
                                          Timing& timing, FrameCounts& counts,
                                          std::shared_ptr<dh_vlm::perception::BackgroundModel> background = nullptr)
{
  std::map<std::string, SideResult> out;
  std::vector<LabelledFrame> labelled(frames.size());
  std::vector<dh_vlm::data::PointCloud> clouds;
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    std::vector<dh_vlm::data::Label> labels;
    load(*frames[k], nullptr, &labelled[k].sensor_to_world, &labels);
    labelled[k].stamp = frames[k]->pointcloud_timestamp_us * 1e-6;
    for (const auto& l : labels)
    {
      labelled[k].labels.push_back(labelBox(l));
    }
  }
  fillLabelVelocities(labelled);
  dh_vlm::perception::SidePerception perception(po.config(side), po.model);
  perception.setBackground(background);
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    dh_vlm::data::PointCloud cloud;
    load(*frames[k], &cloud, nullptr, nullptr);
    const dh_vlm::perception::SideOutput o =
        perception.process(cloud, labelled[k].stamp, labelled[k].sensor_to_world, map);
    timing.add(o);
    std::vector<EvalBox> dets, agents;
    for (const auto& d : o.detections)
    {
      dets.push_back(detectionBox(d));
    }
    for (const auto& q : o.agents)
    {
      agents.push_back(agentBox(q, o.ego_velocity));
    }
    counts.add(static_cast<int>(dets.size()), static_cast<int>(dets.size()), static_cast<int>(agents.size()),
               static_cast<int>(agents.size()), static_cast<int>(labelled[k].labels.size()));
    det.add(sequence, dets, labelled[k].labels);
    trk.add(sequence, agents, labelled[k].labels);
    SideResult r;
    r.stamp = o.stamp;
    r.ego_velocity = o.ego_velocity;
    r.agents = o.agents;
    out[frames[k]->frame_id] = std::move(r);
  }
  return out;
}

// The sequences of `split` (all, or a part of the split file's cooperative_split), in the data
// set's order.
std::vector<std::string> splitSequences(const dh_vlm::data::SpdDataset& ds, const std::string& root,
                                        const std::string& split)
{
  using namespace dh_vlm;
  std::vector<std::string> sequences = ds.sequenceIds();
  if (split != "all")
  {
    const std::optional<data::SpdSplit> s = ds.loadSplit();
    if (!s)
    {
      throw Error(root + "/" + data::kSpdSplitFileName, "", "--split " + split + " needs the split file");
    }
    const data::SpdSplitPart& part = s->cooperative_split;
    const std::vector<std::string>& ids = split == "train" ? part.train : (split == "val" ? part.val : part.test);
    std::vector<std::string> kept;
    for (const std::string& id : sequences)
    {
      if (std::find(ids.begin(), ids.end(), id) != ids.end())
      {
        kept.push_back(id);
      }
    }
    sequences = kept;
  }
  return sequences;
}

void evaluateSpd(const std::string& root, const std::string& split, const PerceptionOptions& po, Evaluation& ev,
                 bool progress)
{
  using namespace dh_vlm;
  data::DatasetOptions options;
  options.skip_missing = true;
  data::SpdDataset ds(root, options);
  const std::vector<std::string> sequences = splitSequences(ds, root, split);
  fusion::QueryFusion fusion;
  for (const std::string& seq_id : sequences)
  {
    const data::SpdSequence& seq = ds.sequence(seq_id);
    std::unique_ptr<data::HdMap> map;
    if (!seq.intersection_loc.empty() && ds.hasMap(seq.intersection_loc))
    {
      map = std::make_unique<data::HdMap>(ds.loadMap(seq.intersection_loc));
    }
    std::vector<const data::SpdVehicleFrame*> vframes;
    for (const std::size_t i : seq.vehicle_frames)
    {
      vframes.push_back(&ds.vehicleFrames()[i]);
    }
    std::vector<const data::SpdInfraFrame*> iframes;
    for (const std::size_t i : seq.infrastructure_frames)
    {
      iframes.push_back(&ds.infrastructureFrames()[i]);
    }
    const auto veh = runSide(
        perception::Side::kVehicle, seq_id, vframes, map.get(),
        [&](const data::SpdVehicleFrame& f, data::PointCloud* cloud, Eigen::Isometry3d* pose,
            std::vector<data::Label>* labels)
        {
          if (cloud)
          {
            *cloud = ds.loadVehicleCloud(f);
          }
          if (pose)
          {
            *pose = ds.loadVehicleCalib(f).lidarToWorld();
          }
          if (labels)
          {
            *labels = ds.loadVehicleLidarLabels(f);
          }
        },
        po, ev.veh_det, ev.veh_trk, ev.veh_time, ev.veh_counts);
    const auto inf = runSide(
        perception::Side::kInfrastructure, seq_id, iframes, map.get(),
        [&](const data::SpdInfraFrame& f, data::PointCloud* cloud, Eigen::Isometry3d* pose,
            std::vector<data::Label>* labels)
        {
          if (cloud)
          {
            *cloud = ds.loadInfrastructureCloud(f);
          }
          if (pose)
          {
            *pose = data::orthonormalized(ds.loadInfrastructureCalib(f).virtuallidar_to_world);
          }
          if (labels)
          {
            *labels = ds.loadInfrastructureLidarLabels(f);
          }
        },
        po, ev.inf_det, ev.inf_trk, ev.inf_time, ev.inf_counts,
        iframes.empty()
            ? nullptr
            : g_background.modelFor(
                  seq.intersection_loc,
                  data::orthonormalized(ds.loadInfrastructureCalib(*iframes.front()).virtuallidar_to_world)));

    // Cooperative pairs: fusion at the vehicle stamp, scored on the cooperative labels.
    std::vector<LabelledFrame> coop;
    std::vector<const data::SpdCooperativePair*> pairs;
    for (const std::size_t p : seq.cooperative_pairs)
    {
      const data::SpdCooperativePair& pair = ds.cooperativePairs()[p];
      const data::SpdVehicleFrame& vf = ds.vehicleFrame(pair.vehicle_frame);
      LabelledFrame lf;
      lf.stamp = vf.pointcloud_timestamp_us * 1e-6;
      lf.sensor_to_world = ds.loadVehicleCalib(vf).lidarToWorld();
      for (const data::Label& l : ds.loadCooperativeLabels(pair))
      {
        EvalBox b = labelBox(l);
        b.in_subset = l.has_cooperative && l.cooperative.from_side == "inf";
        lf.labels.push_back(b);
      }
      coop.push_back(std::move(lf));
      pairs.push_back(&pair);
    }
    fillLabelVelocities(coop);
    for (std::size_t k = 0; k < pairs.size(); ++k)
    {
      const auto v = veh.find(pairs[k]->vehicle_frame);
      const auto i = inf.find(pairs[k]->infrastructure_frame);
      if (v == veh.end() || i == inf.end())
      {
        continue;
      }
      fusion::FusionInput in;
      in.vehicle.stamp = v->second.stamp;
      in.vehicle.agents = v->second.agents;
      in.infrastructure.stamp = i->second.stamp;
      in.infrastructure.agents = i->second.agents;
      in.infrastructure_to_vehicle = ds.infraToVehicleLidar(*pairs[k]);
      in.transform_stamp = v->second.stamp;
      in.fusion_time = v->second.stamp;
      in.ego_velocity = v->second.ego_velocity;
      const auto t0 = std::chrono::steady_clock::now();
      const fusion::FusedQueries fused = fusion.fuse(in);
      ev.fusion_time.add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      std::vector<EvalBox> preds, veh_preds;
      for (const auto& q : fused.agents)
      {
        preds.push_back(agentBox(q, Eigen::Vector3d::Zero()));  // over ground already
      }
      for (const auto& q : v->second.agents)
      {
        veh_preds.push_back(agentBox(q, v->second.ego_velocity));
      }
      ev.fused.add(seq_id, preds, coop[k].labels);
      ev.veh_only.add(seq_id, veh_preds, coop[k].labels);
    }
    ev.fusion_counters.add(fusion.counters());
    fusion.resetCounters();
    ++ev.sequences;
    if (progress)
    {
      std::fprintf(stderr, "evaluate_perception: sequence %s done (%zu vehicle, %zu infrastructure frames)\n",
                   seq_id.c_str(), vframes.size(), iframes.size());
    }
  }
}

// DAIR-V2X-C, scored as a bag would run: each side's front end over all of that side's sweeps
// in time order (tracks form across sweeps), the vehicle side on every vehicle sweep against
// its own labels (label/lidar), the roadside on every roadside sweep against its own
// (label/virtuallidar), and the fusion on the cooperative pairs against the cooperative labels
// (world frame, moved into the vehicle LiDAR frame). The release labels only what each side's
// camera sees: with the camera score region, predictions outside the view (of either camera,
// for the fused set) are left out, since no label could match them. The vehicle-hidden subset
// of a cooperative frame: its labels with no vehicle-side label within 2 m.
struct DairSideRun
{
  std::map<std::string, SideResult> by_frame;
  std::map<std::string, std::vector<EvalBox>> labels_by_frame;
  std::map<std::string, dh_vlm::data::DairSideSweep> frames;
};

bool inRegion(const EvalBox& b, const std::optional<dh_vlm::data::CameraView>& view, const PerceptionOptions& po)
{
  return !po.camera_region || !view || view->sees(b.box.center, po.view_margin_px);
}

DairSideRun runDairSide(const std::string& root, dh_vlm::data::DairSide dside, const std::string& part,
                        std::int64_t cut, const PerceptionOptions& po, Scorer& det, Scorer& trk, Timing& timing,
                        FrameCounts& counts)
{
  using namespace dh_vlm;
  const bool vehicle = dside == data::DairSide::kVehicle;
  const perception::Side side = vehicle ? perception::Side::kVehicle : perception::Side::kInfrastructure;
  DairSideRun run;
  std::vector<data::DairSideSweep> frames;
  for (const data::DairSideSweep& f : data::readDairV2xCSideFrames(root, dside))
  {
    if (tools::inDairPart(f.pointcloud_timestamp_us, part, cut))
    {
      frames.push_back(f);
    }
  }
  std::vector<LabelledFrame> labelled(frames.size());
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    labelled[k].stamp = frames[k].pointcloud_timestamp_us * 1e-6;
    labelled[k].sensor_to_world = data::dairSideLidarToWorld(frames[k]);
    for (const data::Label& l : data::readLabels(frames[k].label_path))
    {
      // The release keeps 2-D-only annotations as zero-size boxes at the sensor's origin: no
      // LiDAR output can match them.
      if (!(l.box.l > 0.0 && l.box.w > 0.0 && l.box.h > 0.0))
      {
        ++counts.labels_without_box;
        continue;
      }
      labelled[k].labels.push_back(labelBox(l));
    }
  }
  fillLabelVelocities(labelled);
  perception::SidePerception perception(po.config(side), po.model);
  if (!vehicle && !frames.empty() && g_background.enabled)
  {
    // The roadside background of the record's intersection, learned online as the sweeps come in
    // time order (or started from --background).
    data::DatasetOptions reading;
    reading.skip_missing = true;
    const data::DairV2xCDataset dataset(root, reading);
    const data::DairV2xCSideFrame* first = dataset.infrastructureFrame(frames.front().frame_id);
    perception.setBackground(g_background.modelFor(first != nullptr ? first->intersection_loc : std::string(),
                                                   data::orthonormalized(labelled.front().sensor_to_world)));
  }
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    const std::optional<data::CameraView> view = data::dairSideCameraView(frames[k]);
    const perception::SideOutput o = perception.process(data::readPcd(frames[k].pointcloud_path), labelled[k].stamp,
                                                        labelled[k].sensor_to_world, nullptr);
    timing.add(o);
    std::vector<EvalBox> dets, agents;
    int all_dets = 0, all_agents = 0;
    for (const auto& d : o.detections)
    {
      ++all_dets;
      const EvalBox b = detectionBox(d);
      if (inRegion(b, view, po))
      {
        dets.push_back(b);
      }
    }
    for (const auto& q : o.agents)
    {
      ++all_agents;
      const EvalBox b = agentBox(q, o.ego_velocity);
      if (inRegion(b, view, po))
      {
        agents.push_back(b);
      }
    }
    counts.add(all_dets, static_cast<int>(dets.size()), all_agents, static_cast<int>(agents.size()),
               static_cast<int>(labelled[k].labels.size()));
    det.add(sideName(side), dets, labelled[k].labels);
    trk.add(sideName(side), agents, labelled[k].labels);
    SideResult r;
    r.stamp = o.stamp;
    r.ego_velocity = o.ego_velocity;
    r.agents = o.agents;
    run.by_frame[frames[k].frame_id] = std::move(r);
    run.labels_by_frame[frames[k].frame_id] = labelled[k].labels;
    run.frames[frames[k].frame_id] = frames[k];
  }
  return run;
}

void evaluateDairV2xC(const std::string& root, const std::string& part, const PerceptionOptions& po, Evaluation& ev)
{
  using namespace dh_vlm;
  data::DatasetOptions options;
  options.skip_missing = true;
  data::DairV2xCDataset ds(root, options);
  const std::int64_t cut = tools::dairPartCut(root);
  const DairSideRun veh =
      runDairSide(root, data::DairSide::kVehicle, part, cut, po, ev.veh_det, ev.veh_trk, ev.veh_time, ev.veh_counts);
  const DairSideRun inf = runDairSide(root, data::DairSide::kInfrastructure, part, cut, po, ev.inf_det, ev.inf_trk,
                                      ev.inf_time, ev.inf_counts);
  fusion::QueryFusion fusion;
  for (const data::DairV2xCFrame& f : ds.frames())
  {
    const auto v = veh.by_frame.find(f.vehicle_frame);
    const auto i = inf.by_frame.find(f.infrastructure_frame);
    if (v == veh.by_frame.end() || i == inf.by_frame.end())
    {
      continue;
    }
    const data::DairSideSweep& vframe = veh.frames.at(f.vehicle_frame);
    const data::DairSideSweep& iframe = inf.frames.at(f.infrastructure_frame);
    const Eigen::Isometry3d inf_to_veh = ds.infraToVehicleLidar(f);
    fusion::FusionInput in;
    in.vehicle.stamp = v->second.stamp;
    in.vehicle.agents = v->second.agents;
    in.infrastructure.stamp = i->second.stamp;
    in.infrastructure.agents = i->second.agents;
    in.infrastructure_to_vehicle = inf_to_veh;
    in.transform_stamp = v->second.stamp;
    in.fusion_time = v->second.stamp;
    in.ego_velocity = v->second.ego_velocity;
    const auto t0 = std::chrono::steady_clock::now();
    const fusion::FusedQueries fused = fusion.fuse(in);
    ev.fusion_time.add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    const Eigen::Isometry3d world_to_veh = data::dairSideLidarToWorld(vframe).inverse();
    const std::vector<EvalBox>& veh_labels = veh.labels_by_frame.at(f.vehicle_frame);
    std::vector<EvalBox> labels;
    for (const data::Label& l : ds.loadCooperativeLabels(f))
    {
      EvalBox b;
      b.cls = l.type;
      if (!l.world_8_points.empty())
      {
        Eigen::Vector3d c = Eigen::Vector3d::Zero();
        for (const Eigen::Vector3d& p : l.world_8_points)
        {
          c += p;
        }
        b.box.center = world_to_veh * (c / static_cast<double>(l.world_8_points.size()));
      }
      else
      {
        b.box = data::transformBox(l.box, world_to_veh);
      }
      b.in_subset = std::none_of(veh_labels.begin(), veh_labels.end(),
                                 [&](const EvalBox& vl)
                                 { return (vl.box.center.head<2>() - b.box.center.head<2>()).norm() <= 2.0; });
      labels.push_back(b);
    }
    const std::optional<data::CameraView> vview = data::dairSideCameraView(vframe);
    const std::optional<data::CameraView> iview = data::dairSideCameraView(iframe);
    const Eigen::Isometry3d veh_to_inf = inf_to_veh.inverse();
    auto fused_region = [&](const EvalBox& b)
    {
      if (!po.camera_region || !vview || !iview)
      {
        return true;
      }
      return vview->sees(b.box.center, po.view_margin_px) || iview->sees(veh_to_inf * b.box.center, po.view_margin_px);
    };
    std::vector<EvalBox> preds, veh_preds;
    for (const auto& q : fused.agents)
    {
      EvalBox b = agentBox(q, Eigen::Vector3d::Zero());
      b.track_id.clear();
      b.has_velocity = false;
      if (fused_region(b))
      {
        preds.push_back(b);
      }
    }
    for (const auto& q : v->second.agents)
    {
      EvalBox b = agentBox(q, Eigen::Vector3d::Zero());
      b.track_id.clear();
      b.has_velocity = false;
      if (fused_region(b))
      {
        veh_preds.push_back(b);
      }
    }
    ev.fused.add("dair-v2x-c", preds, labels);
    ev.veh_only.add("dair-v2x-c", veh_preds, labels);
  }
  ev.fused.tracked = ev.veh_only.tracked = false;
  ev.fusion_counters.add(fusion.counters());
  ev.sequences = 1;
}

// What the report names besides the scores: the command line's choices.
struct ReportOptions
{
  std::string root, format, split, classifier, score_region, dair_part;
  bool stage_times = false;
};

nlohmann::json reportJson(const ReportOptions& r, const Evaluation& ev)
{
  nlohmann::json j;
  j["root"] = r.root;
  j["format"] = r.format;
  j["split"] = r.split;
  j["sequences"] = ev.sequences;
  j["match"] = {{"bev_centre_distance_m", 2.0}, {"car_range_m", kCarRange}, {"pedestrian_range_m", kPedestrianRange}};
  const char* keys[] = {"vehicle_detections",          "vehicle_tracks",
                        "infrastructure_detections",   "infrastructure_tracks",
                        "vehicle_only_vs_cooperative", "fused"};
  const Scorer* all[] = {&ev.veh_det, &ev.veh_trk, &ev.inf_det, &ev.inf_trk, &ev.veh_only, &ev.fused};
  for (int k = 0; k < 6; ++k)
  {
    if (all[k]->all.frames() > 0)
    {
      j[keys[k]] = scorerJson(*all[k]);
    }
  }
  j["per_frame"] = {{"vehicle", countsJson(ev.veh_counts, ev.veh_time)},
                    {"infrastructure", countsJson(ev.inf_counts, ev.inf_time)}};
  j["classifier"] = r.classifier;
  j["score_region"] = r.score_region;
  j["dair_part"] = r.dair_part;
  if (r.stage_times)
  {
    j["stage_times_ms"] = {{"vehicle", stageTimesJson(ev.veh_time)}, {"infrastructure", stageTimesJson(ev.inf_time)}};
  }
  j["timing_ms"] = {{"vehicle_mean", ev.veh_time.mean()},        {"vehicle_max", ev.veh_time.max_ms},
                    {"infrastructure_mean", ev.inf_time.mean()}, {"infrastructure_max", ev.inf_time.max_ms},
                    {"fusion_mean", ev.fusion_time.mean()},      {"fusion_max", ev.fusion_time.max_ms}};
  nlohmann::json reasons = nlohmann::json::object();
  for (int r = 0; r < dh_vlm::fusion::kNumFusionReasons; ++r)
  {
    reasons[dh_vlm::fusion::fusionReasonName(static_cast<dh_vlm::fusion::FusionReason>(r))] =
        ev.fusion_counters.reasons[r];
  }
  j["fusion_counters"] = {{"calls", ev.fusion_counters.calls},
                          {"fused", ev.fusion_counters.fused},
                          {"vehicle_only", ev.fusion_counters.vehicle_only},
                          {"complemented", ev.fusion_counters.complemented},
                          {"reasons", reasons}};
  return j;
}

void printReport(const ReportOptions& r, const Evaluation& ev)
{
  std::printf(
      "evaluate_perception: %s (%s, split %s, %d sequences); match: BEV centre distance <= 2 m, "
      "same class unless 'any class'\n",
      r.root.c_str(), r.format.c_str(), r.split.c_str(), ev.sequences);
  printScorer(ev.veh_det);
  printScorer(ev.veh_trk);
  printScorer(ev.inf_det);
  printScorer(ev.inf_trk);
  printScorer(ev.veh_only);
  printScorer(ev.fused);
  std::printf(
      "\nper-sweep time (detect + track + queries, this host, loaded): vehicle mean %.1f ms max %.1f ms, "
      "infrastructure mean %.1f ms max %.1f ms; fusion mean %.3f ms max %.3f ms\n",
      ev.veh_time.mean(), ev.veh_time.max_ms, ev.inf_time.mean(), ev.inf_time.max_ms, ev.fusion_time.mean(),
      ev.fusion_time.max_ms);
  printCounts("vehicle", ev.veh_counts, ev.veh_time);
  printCounts("infrastructure", ev.inf_counts, ev.inf_time);
  if (r.stage_times)
  {
    printStageTimes("vehicle", ev.veh_time);
    printStageTimes("infrastructure", ev.inf_time);
  }
  std::printf(
      "roadside background: %s\n",
      g_background.enabled ? (g_background.file.empty() ? "learned online" : g_background.file.c_str()) : "off");
  std::printf("fusion: %ld calls, %ld fused, %ld vehicle only, %ld complemented, %ld ego boxes dropped\n",
              ev.fusion_counters.calls, ev.fusion_counters.fused, ev.fusion_counters.vehicle_only,
              ev.fusion_counters.complemented, ev.fusion_counters[dh_vlm::fusion::FusionReason::kEgoDropped]);
}

}  // namespace

int main(int argc, char** argv)
{
  std::string root;
  std::string format = "spd";
  std::string split = "all";
  bool json = false;
  bool quiet = false;
  std::string dump_path;
  std::string dair_part = "all";
  std::string classifier = "model";
  std::string classifier_file;
  std::string score_region = "camera";
  PerceptionOptions po;
  CLI::App app{"Scores SidePerception per side and QueryFusion on cooperative pairs against the labels.",
               "evaluate_perception"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--root", root, "data set root")->required();
  app.add_option("--format", format, "data set layout")
      ->check(CLI::IsMember({"spd", "dair-v2x-c"}))
      ->capture_default_str();
  app.add_option("--split", split, "sequences of the split file's cooperative_split part (spd only)")
      ->check(CLI::IsMember({"all", "train", "val", "test"}))
      ->capture_default_str();
  app.add_flag("--json", json, "print JSON instead of tables");
  app.add_flag("--quiet", quiet, "no progress lines on stderr");
  app.add_option("--dump", dump_path, "also write every scored frame's predictions and labels, one JSON line each");
  app.add_option("--dair-part", dair_part,
                 "dair-v2x-c: all sweeps, or the early / late half (cut at the median cooperative pair time)")
      ->check(CLI::IsMember(dh_vlm::tools::dairPartChoices()))
      ->capture_default_str();
  app.add_option("--classifier", classifier, "cluster classifier: the learned model or the size rules")
      ->check(CLI::IsMember({"model", "size_rules"}))
      ->capture_default_str();
  app.add_option("--classifier-file", classifier_file,
                 "model file (default: the shipped models/perception/cluster_classifier.json)");
  app.add_option("--min-detection-score", po.min_detection_score,
                 "detector: clusters scored below are no detection (default: SidePerceptionConfig's)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--confirm-score", po.confirm_score,
                 "tracker: tracks below this score are not confirmed nor output (default: SidePerceptionConfig's)")
      ->check(CLI::Range(0.0, 1.0));
  app.add_option("--instant-confirm-score", po.instant_confirm_score,
                 "tracker: tracks at or above this score are confirmed at their first hit, above 1 never (default: "
                 "SidePerceptionConfig's)")
      ->check(CLI::Range(0.0, 2.0));
  app.add_option("--duplicate-margin", po.duplicate_margin,
                 "vehicle side's detector: vehicle detections within a better one's box grown by this (m) are "
                 "dropped, < 0 keeps all (default: SidePerceptionConfig's)");
  app.add_option("--view-margin", po.view_margin_px, "dair-v2x-c: the camera score region grows by this (px)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--score-region", score_region,
                 "dair-v2x-c: score predictions inside the labelled camera view only (camera) or all of them (all)")
      ->check(CLI::IsMember({"camera", "all"}))
      ->capture_default_str();
  bool no_background = false;
  bool online_background = false;
  bool stage_times = false;
  CLI::Option* background_file =
      app.add_option("--background", g_background.file,
                     "roadside background removal from this file (build_background; the data set's intersection), "
                     "updated online over the roadside sweeps in time order (default: no background)");
  CLI::Option* online = app.add_flag("--online-background", online_background,
                                     "roadside background removal learned online over the roadside sweeps in time "
                                     "order from the first one (default: no background)");
  app.add_flag("--no-background", no_background, "no roadside background removal (the default)")
      ->excludes(background_file)
      ->excludes(online);
  app.add_flag("--stage-times", stage_times,
               "also print (or, with --json, add) the detector's stage times per sweep and side");
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  // Off by default on both formats: learned online from the first sweep, the background takes
  // road users that stand still for background (DAIR-V2X-C development subset, roadside Car
  // within 50 m: recall 1.000 -> 0.817, precision 0.789 -> 0.682; on a short generated sequence
  // recall 0.675 -> 0.304).
  g_background.enabled = online_background || !g_background.file.empty();
  try
  {
    if (!dump_path.empty())
    {
      g_dump = std::fopen(dump_path.c_str(), "w");
      if (!g_dump)
      {
        throw dh_vlm::Error(dump_path, "", "cannot open for writing");
      }
    }
    po.classifier = dh_vlm::perception::parseClusterClassifierKind(classifier, "--classifier");
    po.camera_region = score_region == "camera";
    if (po.classifier == dh_vlm::perception::ClusterClassifierKind::kModel)
    {
      const std::string file =
          classifier_file.empty()
              ? dh_vlm::findPackagePath(dh_vlm::perception::kDefaultClusterClassifierFile, "DH_VLM_MODELS_DIR")
              : classifier_file;
      po.model = std::make_shared<const dh_vlm::perception::ClusterClassifier>(
          dh_vlm::perception::ClusterClassifier::load(file));
    }
    Evaluation ev;
    if (format == "spd")
    {
      evaluateSpd(root, split, po, ev, !quiet);
    }
    else
    {
      evaluateDairV2xC(root, dair_part, po, ev);
    }
    const ReportOptions report{root, format, split, classifier, score_region, dair_part, stage_times};
    if (json)
    {
      std::printf("%s\n", reportJson(report, ev).dump(2).c_str());
    }
    else
    {
      printReport(report, ev);
    }
  }
  catch (const std::exception& e)
  {
    std::cerr << "evaluate_perception: " << e.what() << std::endl;
    return 1;
  }
  if (g_dump)
  {
    std::fclose(g_dump);
  }
  return 0;
}
