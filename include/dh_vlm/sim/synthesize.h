// The synthetic V2X-Seq-SPD generator as a library: simulates each sequence (scenario family,
// traffic, expert ego), ray-casts both LiDARs at their own jittered 10 Hz clocks, labels what
// each side really sees, optionally renders camera views, and writes everything through
// data::SpdWriter; unlabelled street clutter (clutter.h) stands along the sidewalks. Returns the
// statistics the tool prints (agents per frame, cooperation value, clutter points per side,
// speed) and, on request, per-frame ground truth for tests.
#pragma once

#include "dh_vlm/data/types.h"
#include "dh_vlm/sim/clutter.h"

#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace sim
{
struct SynthesisOptions
{
  std::string out_dir;
  int sequences = 4;
  int frames = 100;  // vehicle frames per sequence (10 Hz)
  std::uint64_t seed = 0;
  // "mix" (families in turn: occluded_pedestrian, unprotected_left, stalled_vehicle, dense) or
  // one family name.
  std::string scenario = "mix";
  // Lanes per approach for every sequence (0: each family's own choice, see scenario.h).
  int lanes = 0;
  bool images = false;
  int image_width = 1920;
  int image_height = 1080;
  // A side labels an object when its LiDAR put at least this many points on it.
  int min_points = 3;
  // Ray-cast the two LiDARs on two threads.
  bool threads = true;
  // Keep per-frame ground truth in the returned statistics (tests).
  bool keep_truth = false;
  // Unlabelled street clutter along the sidewalks (clutter.h); its own random stream, so the
  // traffic is the same with and without it.
  ClutterConfig clutter;
};

// Ground truth of one agent at one vehicle frame.
struct TruthObject
{
  int agent = -1;
  data::ObjectClass type = data::ObjectClass::kUnknown;
  data::Box3d box_world;     // world frame, at the vehicle point-cloud time
  data::Box3d box_vehicle;   // vehicle LiDAR frame, same time
  int vehicle_returns = 0;   // points in the vehicle cloud
  int infra_returns = 0;     // points in the paired infrastructure cloud
  bool in_corridor = false;  // enters the ego's 5 s future corridor
  bool is_key = false;       // the agent of the family's conflict
};

// One box of street clutter in the world frame.
struct ClutterBox
{
  OccluderKind kind = OccluderKind::kStructure;
  data::Box3d box_world;
};

struct FrameTruth
{
  std::string vehicle_frame;
  std::string infrastructure_frame;
  data::Box3d ego_world;
  double ego_speed = 0.0;
  std::vector<TruthObject> objects;  // every active agent except the ego
  bool cooperation = false;          // an in-corridor agent hidden from the vehicle, seen by the roadside
};

struct SequenceStats
{
  std::string sequence_id;
  std::string scenario;
  std::string location;
  bool signalised = true;  // traffic signals (else an all-way stop)
  int lanes = 0;           // lanes per approach
  int frames = 0;
  double agents_per_frame = 0.0;  // active agents (ego excluded) per vehicle frame
  double vehicle_labels_per_frame = 0.0;
  double infra_labels_per_frame = 0.0;
  int cooperation_frames = 0;
  int key_conflict_frames = 0;  // key agent in the corridor, hidden from the vehicle, seen by the roadside
  int corridor_frames = 0;      // some agent in the corridor
  int guard_stops = 0;          // moves refused by the overlap guard (all agents)
  int ego_guard_stops = 0;
  // One line per refused move ("t=3.25 s Car 4 would overlap Pedestrian 7").
  std::vector<std::string> guard_events;
  double ego_min_speed = 0.0;
  // Street clutter: items per OccluderKind, boxes, and the points each side's LiDAR put on it.
  std::vector<int> clutter_items;
  int clutter_boxes = 0;
  double vehicle_clutter_points_per_frame = 0.0;
  double infra_clutter_points_per_frame = 0.0;
  std::vector<FrameTruth> truth;  // with keep_truth
  // With keep_truth: every clutter box (world frame) and, per vehicle / infrastructure frame
  // (in frame order), the points of that sweep whose ray ended on clutter.
  std::vector<ClutterBox> clutter;
  std::vector<int> vehicle_clutter_returns;
  std::vector<int> infra_clutter_returns;
};

struct SynthesisStats
{
  int sequences = 0;
  int frames = 0;
  double agents_per_frame = 0.0;
  double cooperation_value = 0.0;  // share of vehicle frames with cooperation
  double seconds = 0.0;
  double frames_per_second = 0.0;
  int guard_stops = 0;
  int ego_guard_stops = 0;
  std::vector<SequenceStats> per_sequence;
};

// Every value SynthesisOptions::scenario accepts: "mix", then each family name.
std::vector<std::string> scenarioChoices();

// Generates the data set into options.out_dir (created). Throws dh_vlm::Error on bad options.
SynthesisStats synthesizeSpd(const SynthesisOptions& options);

// The statistics as a JSON object string (one line).
std::string statsToJson(const SynthesisStats& stats);

}  // namespace sim
}  // namespace dh_vlm
