// The static world of the synthetic scenarios: a four-way intersection (lanes of 3.5 m per
// approach, turn connectors through the junction, crosswalks, stop lines, junction polygon),
// corner buildings, walls, building rows, street trees and light poles along the arms that block
// rays but carry no label, and its export as an SPD HD map.
// Everything is built in a local frame (junction centre at the origin, arm 0 along +x, arms
// counter-clockwise); a rigid 2D transform places it in the world.
#pragma once

#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/types.h"
#include "dh_vlm/sim/geometry.h"
#include "dh_vlm/sim/rng.h"

#include <Eigen/Geometry>

#include <array>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace sim
{
enum class Maneuver
{
  kLeft = 0,
  kStraight = 1,
  kRight = 2
};

const char* maneuverName(Maneuver m);

struct IntersectionConfig
{
  int lanes = 2;  // per direction and approach
  double lane_width = 3.5;
  double arm_length = 95.0;  // from the junction centre to the end of each arm
  bool signalised = true;
  // Corner q (0: +x+y, 1: -x+y, 2: -x-y, 3: +x-y) has a building.
  std::array<bool, 4> corner_buildings{{true, true, true, true}};
  // Random walls along the arms, behind the sidewalks.
  int walls = 2;
  // Buildings, street trees and light poles along every arm out to this distance from the
  // centre (0: none), so that both LiDARs find surfaces at the ranges real clouds show.
  double streetscape_length = 200.0;
};

// What a static ray blocker is: the world's own structures (buildings, walls, the streetscape's
// tree rows and light poles) or one of the street-clutter groups of clutter.h.
enum class OccluderKind
{
  kStructure = 0,
  kVegetation,
  kFence,
  kPole,
  kFurniture,
  kTwoWheeler,
  kFacade,
  kCount
};

const char* occluderKindName(OccluderKind kind);

// A static ray blocker without a label.
struct Occluder
{
  data::Box3d box;
  float reflectivity = 0.25f;  // LiDAR reflectivity, 0..1
  float porosity = 0.0f;       // share of rays passing through (tree crowns)
  float scatter = 0.0f;        // foliage: returns spread through the box's depth (lidar.h)
  OccluderKind kind = OccluderKind::kStructure;
};

struct Route
{
  Path2 path;
  int arm_from = 0;
  int lane_from = 0;
  Maneuver maneuver = Maneuver::kStraight;
  int arm_to = 0;
  int lane_to = 0;
  int connector = -1;   // index of the junction connector (conflict table)
  double stop_s = 0.0;  // arc length of the stop line
  double exit_s = 0.0;  // arc length where the connector meets the outgoing lane
};

struct Crosswalk
{
  int arm = 0;
  std::vector<Eigen::Vector2d> polygon;
  // Two walk lines in opposite directions (index 0 walks towards +lateral), each from one
  // sidewalk to the other.
  std::array<Path2, 2> walk;
  // Arc length on a walk line where it leaves the sidewalk.
  double kerb_s = 2.5;
};

class Intersection
{
public:
  Intersection(const IntersectionConfig& config, Rng& rng);

  const IntersectionConfig& config() const
  {
    return config_;
  }
  // Half width of the road (all lanes of one direction).
  double halfWidth() const
  {
    return config_.lanes * config_.lane_width;
  }
  // Distance of the stop lines from the centre, and the crosswalk band [near, far].
  double stopDistance() const
  {
    return halfWidth() + 7.0;
  }
  double crosswalkNear() const
  {
    return halfWidth() + 2.0;
  }
  double crosswalkFar() const
  {
    return halfWidth() + 6.0;
  }

  // Unit vector from the centre out along arm a.
  static Eigen::Vector2d armDirection(int arm);
  // Exit arm of a manoeuvre from arm a (right-hand traffic).
  static int exitArm(int arm, Maneuver m);
  // Lanes a manoeuvre may start from (left: innermost, right: outermost, straight: any).
  std::vector<int> lanesFor(Maneuver m) const;

  // Route from the far end of arm_from through the junction to the far end of the exit arm.
  Route route(int arm_from, int lane_from, Maneuver m) const;
  // True when the junction connectors of two routes come closer than wide vehicles need.
  bool conflict(const Route& a, const Route& b) const;
  // Point on an incoming (outgoing) lane centre line at a distance from the centre.
  Eigen::Vector2d incomingPoint(int arm, int lane, double distance) const;
  Eigen::Vector2d outgoingPoint(int arm, int lane, double distance) const;
  // Corner position of a roadside pole (on the sidewalk corner q) and its yaw towards the centre.
  Eigen::Vector2d cornerPole(int corner) const;

  const std::vector<Crosswalk>& crosswalks() const
  {
    return crosswalks_;
  }
  const std::vector<Occluder>& occluders() const
  {
    return occluders_;
  }
  // Street clutter placed after the agents (clutter.h).
  void addOccluders(const std::vector<Occluder>& occluders)
  {
    occluders_.insert(occluders_.end(), occluders.begin(), occluders.end());
  }

  // The HD map in world coordinates.
  data::HdMap toHdMap(const std::string& location, const Eigen::Isometry2d& local_to_world) const;

private:
  struct Connector
  {
    int arm = 0;
    int lane = 0;
    Maneuver maneuver = Maneuver::kStraight;
    std::vector<Eigen::Vector2d> points;
  };
  int connectorIndex(int arm, int lane, Maneuver m) const;
  void addStreetscape(Rng& rng);
  std::vector<Eigen::Vector2d> lateralOffset(const std::vector<Eigen::Vector2d>& line, double offset) const;

  IntersectionConfig config_;
  std::vector<Connector> connectors_;
  std::vector<std::vector<bool>> conflicts_;
  std::vector<Crosswalk> crosswalks_;
  std::vector<Occluder> occluders_;
};

}  // namespace sim
}  // namespace dh_vlm
