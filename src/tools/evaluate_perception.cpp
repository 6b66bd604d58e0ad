// evaluate_perception: runs SidePerception on every sweep of each side and QueryFusion on the
// cooperative pairs of a V2X-Seq-SPD (or DAIR-V2X-C) data set, and scores them against the
// labels with detection_metrics.h: per side and for the fused set, precision / recall / AP at
// 2 m BEV centre distance per class, range-limited recall for the targets (Car within 50 m,
// Pedestrian within 30 m), id switches per 100 frames, velocity error, and the recall of the
// agents that only the roadside labels (the vehicle does not see them) after fusion.
// Links dh_vlm_fusion (perception, data); no ROS, no libtorch.
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/detection_metrics.h"
#include "dh_vlm/perception/roadside_sweeps.h"
#include "dh_vlm/perception/side_perception.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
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

// The roadside background (background_model.h): one model per intersection, learned online over
// the roadside sweeps in time order, started from --background FILE for the file's
// intersection (a file of another intersection is refused); --no-background switches it off.
struct BackgroundSetting
{
  bool enabled = true;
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
  void add(double ms)
  {
    sum_ms += ms;
    max_ms = std::max(max_ms, ms);
    ++sweeps;
  }
  double mean() const
  {
    return sweeps > 0 ? sum_ms / sweeps : 0.0;
  }
};

struct Evaluation
{
  Scorer veh_det{"vehicle side: detections (per sweep, vehicle-side labels)", false};
  Scorer veh_trk{"vehicle side: agent queries (confirmed tracks, vehicle-side labels)", true};
  Scorer inf_det{"infrastructure side: detections (per sweep, infrastructure-side labels)", false};
  Scorer inf_trk{"infrastructure side: agent queries (confirmed tracks, infrastructure-side labels)", true};
  Scorer fused{"fused (QueryFusion output in vehicle_lidar, cooperative labels)", true};
  Scorer veh_only{"vehicle side alone against cooperative labels (no fusion)", true};
  Timing veh_time, inf_time, fusion_time;
  long inf_detections = 0;
  dh_vlm::fusion::FusionCounters fusion_counters;
  int sequences = 0;
};

// One side of one sequence: runs perception on every frame in order, scores detections and
// tracks, returns the outputs by frame id for the fusion.
template <typename Frame, typename LoadFn>
std::map<std::string, SideResult> runSide(dh_vlm::perception::Side side, const std::string& sequence,
                                          const std::vector<const Frame*>& frames, const dh_vlm::data::HdMap* map,
                                          LoadFn load, Scorer& det, Scorer& trk, Timing& timing,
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
  dh_vlm::perception::SidePerceptionConfig config = dh_vlm::perception::SidePerceptionConfig::defaults(side);
  dh_vlm::perception::SidePerception perception(config);
  perception.setBackground(background);
  for (std::size_t k = 0; k < frames.size(); ++k)
  {
    dh_vlm::data::PointCloud cloud;
    load(*frames[k], &cloud, nullptr, nullptr);
    const dh_vlm::perception::SideOutput o =
        perception.process(cloud, labelled[k].stamp, labelled[k].sensor_to_world, map);
    timing.add(o.timing.detect_ms + o.timing.track_ms + o.timing.queries_ms + o.timing.background_ms);
    std::vector<EvalBox> dets, agents;
    for (const auto& d : o.detections)
    {
      dets.push_back(detectionBox(d));
    }
    for (const auto& q : o.agents)
    {
      agents.push_back(agentBox(q, o.ego_velocity));
    }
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

void evaluateSpd(const std::string& root, const std::string& split, Evaluation& ev, bool progress)
{
  using namespace dh_vlm;
  data::DatasetOptions options;
  options.skip_missing = true;
  data::SpdDataset ds(root, options);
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
        ev.veh_det, ev.veh_trk, ev.veh_time);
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
        ev.inf_det, ev.inf_trk, ev.inf_time,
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

// DAIR-V2X-C: cooperative frames are not consecutive sweeps, so each frame runs with fresh
// trackers that confirm on the first hit, and only the fused set is scored (the reader gives
// the world-frame cooperative labels, moved here into the vehicle LiDAR frame).
void evaluateDairV2xC(const std::string& root, Evaluation& ev)
{
  using namespace dh_vlm;
  data::DatasetOptions options;
  options.skip_missing = true;
  data::DairV2xCDataset ds(root, options);
  perception::SidePerceptionConfig vc = perception::SidePerceptionConfig::defaults(perception::Side::kVehicle);
  perception::SidePerceptionConfig ic = perception::SidePerceptionConfig::defaults(perception::Side::kInfrastructure);
  vc.tracker.min_hits = ic.tracker.min_hits = 1;
  fusion::QueryFusion fusion;
  // Every roadside sweep in time order (not only the cooperative ones) teaches the background;
  // the cooperative frames are processed in that order too, each after the sweeps before it.
  const std::vector<perception::RoadsideSweep> sweeps = g_background.enabled
                                                            ? perception::readRoadsideSweeps(root, "dair-v2x-c")
                                                            : std::vector<perception::RoadsideSweep>();
  std::map<std::string, std::int64_t> sweep_time;
  for (const perception::RoadsideSweep& s : sweeps)
  {
    sweep_time[s.frame_id] = s.timestamp_us;
  }
  std::vector<const data::DairV2xCFrame*> frames;
  for (const data::DairV2xCFrame& f : ds.frames())
  {
    frames.push_back(&f);
  }
  std::stable_sort(frames.begin(), frames.end(),
                   [&](const data::DairV2xCFrame* a, const data::DairV2xCFrame* b)
                   { return sweep_time[a->infrastructure_frame] < sweep_time[b->infrastructure_frame]; });
  std::size_t learned = 0;
  for (const data::DairV2xCFrame* fp : frames)
  {
    const data::DairV2xCFrame& f = *fp;
    perception::SidePerception veh(vc), inf(ic);
    if (g_background.enabled && !sweeps.empty())
    {
      const perception::RoadsideSweep* own = nullptr;
      for (const perception::RoadsideSweep& s : sweeps)
      {
        own = s.frame_id == f.infrastructure_frame ? &s : own;
      }
      const std::string at = own ? own->intersection : sweeps.front().intersection;
      const auto model = g_background.modelFor(at, perception::loadRoadsidePose(own ? *own : sweeps.front()));
      for (; learned < sweeps.size() && sweeps[learned].timestamp_us < sweep_time[f.infrastructure_frame]; ++learned)
      {
        if (sweeps[learned].intersection == at)
        {
          model->update(perception::loadRoadsideCloud(sweeps[learned]));
        }
      }
      learned += learned < sweeps.size() && sweeps[learned].frame_id == f.infrastructure_frame;
      inf.setBackground(model);
    }
    const Eigen::Isometry3d veh_to_world = ds.loadVehicleCalib(f).lidarToWorld();
    const Eigen::Isometry3d inf_to_world = data::orthonormalized(ds.infraLidarToWorld(f));
    const perception::SideOutput vo = veh.process(ds.loadVehicleCloud(f), 0.0, veh_to_world, nullptr);
    const perception::SideOutput io = inf.process(ds.loadInfrastructureCloud(f), 0.0, inf_to_world, nullptr);
    ev.veh_time.add(vo.timing.detect_ms + vo.timing.track_ms + vo.timing.queries_ms);
    ev.inf_time.add(io.timing.detect_ms + io.timing.track_ms + io.timing.queries_ms + io.timing.background_ms);
    ev.inf_detections += static_cast<long>(io.detections.size());
    fusion::FusionInput in;
    in.vehicle.agents = vo.agents;
    in.infrastructure.agents = io.agents;
    in.infrastructure_to_vehicle = ds.infraToVehicleLidar(f);
    const auto t0 = std::chrono::steady_clock::now();
    const fusion::FusedQueries fused = fusion.fuse(in);
    ev.fusion_time.add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    const Eigen::Isometry3d world_to_veh = veh_to_world.inverse();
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
      labels.push_back(b);
    }
    std::vector<EvalBox> preds, veh_preds;
    for (const auto& q : fused.agents)
    {
      EvalBox b = agentBox(q, Eigen::Vector3d::Zero());
      b.track_id.clear();
      b.has_velocity = false;
      preds.push_back(b);
    }
    for (const auto& q : vo.agents)
    {
      EvalBox b = agentBox(q, Eigen::Vector3d::Zero());
      b.track_id.clear();
      b.has_velocity = false;
      veh_preds.push_back(b);
    }
    ev.fused.add("dair-v2x-c", preds, labels);
    ev.veh_only.add("dair-v2x-c", veh_preds, labels);
  }
  ev.fused.tracked = ev.veh_only.tracked = false;
  ev.fusion_counters.add(fusion.counters());
  ev.sequences = 1;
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
  bool no_background = false;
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
  CLI::Option* background_file =
      app.add_option("--background", g_background.file,
                     "roadside background file to start from (build_background; the data set's intersection); "
                     "default: dair-v2x-c learned online over the roadside sweeps in time order, spd none");
  app.add_flag("--no-background", no_background, "no roadside background removal")->excludes(background_file);
  if (const auto exit_code = dh_vlm::tools::parseCommandLine(app, argc, argv))
  {
    return *exit_code;
  }
  // SPD: off unless a file is given. Learned online over the short generated sequences (3 s
  // each) it absorbed the road users that stood still through a sequence (infrastructure
  // recall 0.675 -> 0.304 on 2 x 30 generated frames).
  g_background.enabled = !no_background && (format == "dair-v2x-c" || !g_background.file.empty());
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
    Evaluation ev;
    if (format == "spd")
    {
      evaluateSpd(root, split, ev, !quiet);
    }
    else
    {
      evaluateDairV2xC(root, ev);
    }
    // Which outputs a format scores (DAIR-V2X-C: the vehicle side and the fused set on the
    // cooperative labels only).
    const bool spd = format == "spd";
    if (spd)
    {
      ev.inf_detections = ev.inf_det.all.overall().num_pred;
    }
    if (json)
    {
      nlohmann::json j;
      j["root"] = root;
      j["format"] = format;
      j["split"] = split;
      j["sequences"] = ev.sequences;
      j["match"] = {
          {"bev_centre_distance_m", 2.0}, {"car_range_m", kCarRange}, {"pedestrian_range_m", kPedestrianRange}};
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
      j["timing_ms"] = {{"vehicle_mean", ev.veh_time.mean()},        {"vehicle_max", ev.veh_time.max_ms},
                        {"infrastructure_mean", ev.inf_time.mean()}, {"infrastructure_max", ev.inf_time.max_ms},
                        {"fusion_mean", ev.fusion_time.mean()},      {"fusion_max", ev.fusion_time.max_ms}};
      j["background"] = g_background.enabled ? (g_background.file.empty() ? "online" : g_background.file) : "off";
      j["infrastructure_detections_per_sweep"] =
          ev.inf_time.sweeps > 0 ? double(ev.inf_detections) / ev.inf_time.sweeps : 0.0;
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
      std::printf("%s\n", j.dump(2).c_str());
    }
    else
    {
      std::printf(
          "evaluate_perception: %s (%s, split %s, %d sequences); match: BEV centre distance <= 2 m, "
          "same class unless 'any class'\n",
          root.c_str(), format.c_str(), split.c_str(), ev.sequences);
      if (spd)
      {
        printScorer(ev.veh_det);
        printScorer(ev.veh_trk);
        printScorer(ev.inf_det);
        printScorer(ev.inf_trk);
      }
      printScorer(ev.veh_only);
      printScorer(ev.fused);
      std::printf(
          "\nper-sweep time (detect + track + queries, this host, loaded): vehicle mean %.1f ms max %.1f ms, "
          "infrastructure mean %.1f ms max %.1f ms; fusion mean %.3f ms max %.3f ms\n",
          ev.veh_time.mean(), ev.veh_time.max_ms, ev.inf_time.mean(), ev.inf_time.max_ms, ev.fusion_time.mean(),
          ev.fusion_time.max_ms);
      std::printf(
          "infrastructure detections per sweep %.1f (background: %s)\n",
          ev.inf_time.sweeps > 0 ? double(ev.inf_detections) / ev.inf_time.sweeps : 0.0,
          g_background.enabled ? (g_background.file.empty() ? "learned online" : g_background.file.c_str()) : "off");
      std::printf("fusion: %ld calls, %ld fused, %ld vehicle only, %ld complemented, %ld ego boxes dropped\n",
                  ev.fusion_counters.calls, ev.fusion_counters.fused, ev.fusion_counters.vehicle_only,
                  ev.fusion_counters.complemented, ev.fusion_counters[dh_vlm::fusion::FusionReason::kEgoDropped]);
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
