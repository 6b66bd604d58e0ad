// Scenario families of the synthetic generator. Each builds an intersection, places the ego
// (always approaching on arm 3, heading +y in the local frame; the world transform rotates the
// whole scene) with its route, the agents of the family's conflict and some background traffic,
// and picks the roadside pole corner that watches the conflict:
//  - occluded_pedestrian: a pedestrian crosses in front of a bus or truck halted in the next lane;
//  - unprotected_left: the ego turns left on green while an oncoming left-turning truck hides
//    oncoming straight cars;
//  - stalled_vehicle: a broken-down car blocks the ego's lane before the junction, hidden behind
//    the truck or bus queued behind it;
//  - dense: busy signalised or all-way-stop traffic with spawning flows, pedestrians, cyclists.
#pragma once

#include "dh_vlm/sim/rng.h"
#include "dh_vlm/sim/traffic.h"
#include "dh_vlm/sim/world.h"

#include <memory>
#include <string>

namespace dh_vlm
{
namespace sim
{
enum class ScenarioFamily
{
  kOccludedPedestrian,
  kUnprotectedLeft,
  kStalledVehicle,
  kDense
};

const char* scenarioName(ScenarioFamily family);
// Parses one family name; throws dh_vlm::Error naming "scenario family" for an unknown one.
ScenarioFamily parseScenarioFamily(const std::string& name);

struct Scenario
{
  ScenarioFamily family = ScenarioFamily::kDense;
  std::unique_ptr<Intersection> world;
  std::unique_ptr<TrafficSim> traffic;
  int ego = -1;
  // The agent whose conflict with the ego the family is about (-1 for dense).
  int key_agent = -1;
  int pole_corner = 0;
  // Background vehicles per second entering each arm (0: none).
  double spawn_rate = 0.0;

  // Adds background vehicles at the arm ends (call once per simulation step).
  void spawn(Rng& rng);
};

// lanes > 0 overrides the family's lanes per approach (occluded_pedestrian and unprotected_left
// need at least 2 and use max(2, lanes)); 0 keeps the family's own choice.
std::unique_ptr<Scenario> buildScenario(ScenarioFamily family, Rng& rng, int lanes = 0);

}  // namespace sim
}  // namespace dh_vlm
