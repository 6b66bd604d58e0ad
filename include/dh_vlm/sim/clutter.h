// Street clutter of the synthetic scenarios: the unlabelled background that real roadside and
// vehicle clouds are full of (trees of several crown shapes, bushes, hedges, fences and guard
// rails with posts and gaps, street lights, sign posts with plates, traffic-light poles with
// arms over the road, bins, benches, bollards, utility boxes, rows of parked bicycles and
// scooters, building facades where the scene has no building). Every item is a set of upright
// boxes added to the world's occluders, so both LiDARs ray-cast it like everything else and no
// label is ever made from it. Placement keeps to the sidewalks: never on a lane (HD-map lane
// areas plus a kerb margin), never where an agent's footprint passes along its path, never in
// the square around the junction that holds the crosswalk landings (only the traffic-light
// poles stand there), never on another occluder.
#pragma once

#include "dh_vlm/sim/rng.h"
#include "dh_vlm/sim/world.h"

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace sim
{
struct Scenario;

// Amounts and shapes. Spacings are mean along-road distances between consecutive items on one
// roadside (each gap drawn uniformly in [0.5, 1.5] times the mean); 0 turns a kind off. The
// defaults were chosen with cloud_stats' cluster table against the real DAIR-V2X-C development
// subset (roadside clusters per sweep close to the real ones); config/synthesis/clutter.yaml
// spells them out.
struct ClutterConfig
{
  bool enabled = true;
  // Clutter stands along every arm from the junction square out to this distance from the centre.
  double length = 160.0;
  // The square |x|, |y| < crosswalk far edge + this stays free (crosswalk landings, and the
  // roadside unit's view of the crossings).
  double corner_clearance = 3.0;
  // Lane areas grow by this much on each side before clutter may stand (kerb, turning buses).
  double lane_margin = 0.6;
  // Vegetation: extra street trees (trunk + crown of 2-3 layers: round, conical, columnar or
  // spreading, each layer a few porous clumps whose returns come from inside them), bushes,
  // shrub beds, hedges (probability per roadside of a hedged stretch).
  double tree_spacing = 10.0;
  double tree_height_min = 6.0;
  double tree_height_max = 14.0;
  double crown_width_min = 2.0;
  double crown_width_max = 6.5;
  // Most clumps per crown layer (about one per metre of the layer's width).
  int crown_clumps = 6;
  double bush_spacing = 9.0;
  double bush_size_max = 2.5;
  // Beds of 3-10 small shrubs (0.4-1 m high).
  double shrub_bed_spacing = 7.0;
  double hedge_chance = 0.4;
  // Fences: probability per roadside of a fenced stretch (mesh panels or rails between posts,
  // segments with gaps) at the back of the sidewalk, and of a guard rail along the kerb.
  double fence_chance = 0.5;
  double guard_rail_chance = 0.3;
  double post_spacing = 2.5;
  // Poles: street lights with an arm, sign posts with one or two plates, and a traffic-light
  // pole with an arm and signal heads over the incoming lanes at each approach (probability).
  double light_spacing = 32.0;
  double sign_spacing = 25.0;
  double traffic_light_chance = 0.9;
  // Kerb furniture (bins, benches, utility boxes) and bollard groups.
  double furniture_spacing = 12.0;
  double bollard_spacing = 25.0;
  // Rows of parked two-wheelers (bicycles and scooters, unlabelled as parked ones are in the
  // release): mean spacing between rows and the most per row.
  double bike_row_spacing = 35.0;
  int bike_row_max = 10;
  // Facades behind the sidewalk wherever no building stands within 25 m of the kerb.
  bool facades = true;

  // Throws dh_vlm::Error naming `source` and the field for a value out of range.
  void validate(const std::string& source) const;
};

// Reads a flat YAML mapping of ClutterConfig's keys (missing keys keep their defaults). Throws
// dh_vlm::Error naming the file and the key for an unreadable file, an unknown key or a bad value.
ClutterConfig loadClutterConfig(const std::string& path);

// What was placed, for tests and statistics.
struct ClutterSummary
{
  std::vector<int> items;  // per OccluderKind (index = static_cast<int>(kind))
  int boxes = 0;
};

// Places the clutter of one scene into scenario.world's occluders, with its own random stream
// (the traffic's stream is left as it was, so a scene with and without clutter has the same
// traffic). Call once, after the scenario's agents are placed.
ClutterSummary addClutter(Scenario& scenario, const ClutterConfig& config, std::uint64_t seed);

}  // namespace sim
}  // namespace dh_vlm
