// Four-way intersection geometry, its turn-conflict table and its SPD HD map export.
#include "dh_vlm/sim/world.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace dh_vlm
{
namespace sim
{
namespace
{
constexpr double kSampleStep = 0.5;

// Left normal of a direction.
Eigen::Vector2d leftOf(const Eigen::Vector2d& d)
{
  return Eigen::Vector2d(-d.y(), d.x());
}

std::vector<Eigen::Vector2d> line(const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  return Path2({a, b}).resampled(kSampleStep).points();
}

std::vector<Eigen::Vector2d> toWorld(const std::vector<Eigen::Vector2d>& pts, const Eigen::Isometry2d& t)
{
  std::vector<Eigen::Vector2d> out;
  out.reserve(pts.size());
  for (const auto& p : pts)
  {
    out.push_back(t * p);
  }
  return out;
}

// Map lines need no 0.5 m sampling: keep every 4th point and the last.
std::vector<Eigen::Vector2d> thin(const std::vector<Eigen::Vector2d>& pts)
{
  std::vector<Eigen::Vector2d> out;
  for (std::size_t i = 0; i < pts.size(); i += 4)
  {
    out.push_back(pts[i]);
  }
  if (!pts.empty() && (out.back() - pts.back()).norm() > 1e-9)
  {
    out.push_back(pts.back());
  }
  return out;
}
}  // namespace

const char* maneuverName(Maneuver m)
{
  switch (m)
  {
    case Maneuver::kLeft:
      return "left";
    case Maneuver::kStraight:
      return "straight";
    case Maneuver::kRight:
      return "right";
  }
  return "straight";
}

const char* occluderKindName(OccluderKind kind)
{
  switch (kind)
  {
    case OccluderKind::kStructure:
      return "structure";
    case OccluderKind::kVegetation:
      return "vegetation";
    case OccluderKind::kFence:
      return "fence";
    case OccluderKind::kPole:
      return "pole";
    case OccluderKind::kFurniture:
      return "furniture";
    case OccluderKind::kTwoWheeler:
      return "two_wheeler";
    case OccluderKind::kFacade:
      return "facade";
    case OccluderKind::kCount:
      break;
  }
  return "structure";
}

Eigen::Vector2d Intersection::armDirection(int arm)
{
  static const Eigen::Vector2d dirs[4] = {{1.0, 0.0}, {0.0, 1.0}, {-1.0, 0.0}, {0.0, -1.0}};
  return dirs[((arm % 4) + 4) % 4];
}

int Intersection::exitArm(int arm, Maneuver m)
{
  switch (m)
  {
    case Maneuver::kLeft:
      return (arm + 3) % 4;
    case Maneuver::kStraight:
      return (arm + 2) % 4;
    case Maneuver::kRight:
      return (arm + 1) % 4;
  }
  return (arm + 2) % 4;
}

std::vector<int> Intersection::lanesFor(Maneuver m) const
{
  if (m == Maneuver::kLeft)
  {
    return {0};
  }
  if (m == Maneuver::kRight)
  {
    return {config_.lanes - 1};
  }
  std::vector<int> all;
  for (int i = 0; i < config_.lanes; ++i)
  {
    all.push_back(i);
  }
  return all;
}

Eigen::Vector2d Intersection::incomingPoint(int arm, int lane, double distance) const
{
  const Eigen::Vector2d d = armDirection(arm);
  // Right-hand traffic: travelling towards the centre (-d), the lanes lie on the right of -d,
  // which is the left of d.
  return d * distance + leftOf(d) * ((lane + 0.5) * config_.lane_width);
}

Eigen::Vector2d Intersection::outgoingPoint(int arm, int lane, double distance) const
{
  const Eigen::Vector2d d = armDirection(arm);
  return d * distance - leftOf(d) * ((lane + 0.5) * config_.lane_width);
}

Eigen::Vector2d Intersection::cornerPole(int corner) const
{
  const double sx = (corner == 0 || corner == 3) ? 1.0 : -1.0;
  const double sy = (corner == 0 || corner == 1) ? 1.0 : -1.0;
  const double c = halfWidth() + 4.0;
  return Eigen::Vector2d(sx * c, sy * c);
}

Intersection::Intersection(const IntersectionConfig& config, Rng& rng) : config_(config)
{
  const double stop = stopDistance();
  const double wide = 2.6;  // widest vehicle (bus)
  // Junction connectors for every start lane and manoeuvre.
  for (int arm = 0; arm < 4; ++arm)
  {
    for (Maneuver m : {Maneuver::kLeft, Maneuver::kStraight, Maneuver::kRight})
    {
      for (int lane : lanesFor(m))
      {
        const int to = exitArm(arm, m);
        const int lane_to = m == Maneuver::kStraight ? lane : (m == Maneuver::kLeft ? 0 : config_.lanes - 1);
        const Eigen::Vector2d p0 = incomingPoint(arm, lane, stop);
        const Eigen::Vector2d p3 = outgoingPoint(to, lane_to, stop);
        const Eigen::Vector2d t0 = -armDirection(arm);
        const Eigen::Vector2d t1 = armDirection(to);
        Connector c;
        c.arm = arm;
        c.lane = lane;
        c.maneuver = m;
        if (m == Maneuver::kStraight)
        {
          c.points = line(p0, p3);
        }
        else
        {
          // Control arms of 0.55 times the corner offset give a near-circular turn.
          const double arm_len = 0.55 * std::max(std::fabs((p3 - p0).dot(t0)), std::fabs((p3 - p0).dot(t1)));
          c.points = bezierConnector(p0, t0, p3, t1, arm_len, kSampleStep);
        }
        connectors_.push_back(c);
      }
    }
  }
  const std::size_t n = connectors_.size();
  conflicts_.assign(n, std::vector<bool>(n, false));
  for (std::size_t i = 0; i < n; ++i)
  {
    for (std::size_t j = i + 1; j < n; ++j)
    {
      const Connector& a = connectors_[i];
      const Connector& b = connectors_[j];
      // Movements from the same approach start parallel and diverge (left turns from the
      // inner lane, right turns from the outer one); car-following handles same-lane queues.
      if (a.arm == b.arm)
      {
        continue;
      }
      double best = 1e9;
      for (const auto& p : a.points)
      {
        for (const auto& q : b.points)
        {
          best = std::min(best, (p - q).squaredNorm());
        }
      }
      // On a turn a 12 m bus swings up to ~1 m beyond its centre line, so pairs with a turn
      // need another metre of clearance (adjacent exit lanes, 3.5 m apart, then conflict).
      const bool turning = a.maneuver != Maneuver::kStraight || b.maneuver != Maneuver::kStraight;
      const bool c = std::sqrt(best) < wide + (turning ? 1.6 : 0.6);
      conflicts_[i][j] = c;
      conflicts_[j][i] = c;
    }
  }

  const double w = halfWidth();
  for (int arm = 0; arm < 4; ++arm)
  {
    const Eigen::Vector2d d = armDirection(arm);
    const Eigen::Vector2d lat = leftOf(d);
    Crosswalk cw;
    cw.arm = arm;
    const double n0 = crosswalkNear();
    const double n1 = crosswalkFar();
    const double half = w + 1.0;
    cw.polygon = {d * n0 - lat * half, d * n1 - lat * half, d * n1 + lat * half, d * n0 + lat * half};
    // Walk lines start and end on the sidewalk, 2.5 m outside the kerb.
    const double side = w + 3.5;
    cw.walk[0] = Path2(line(d * (n0 + 1.0) - lat * side, d * (n0 + 1.0) + lat * side));
    cw.walk[1] = Path2(line(d * (n1 - 1.0) + lat * side, d * (n1 - 1.0) - lat * side));
    crosswalks_.push_back(cw);
  }

  // Corner buildings, set back 7 m from the kerb lines.
  for (int q = 0; q < 4; ++q)
  {
    if (!config_.corner_buildings[q])
    {
      continue;
    }
    const double sx = (q == 0 || q == 3) ? 1.0 : -1.0;
    const double sy = (q == 0 || q == 1) ? 1.0 : -1.0;
    const double dx = rng.uniform(15.0, 35.0);
    const double dy = rng.uniform(15.0, 35.0);
    const double h = rng.uniform(8.0, 24.0);
    Occluder o;
    o.box.center = Eigen::Vector3d(sx * (w + 7.0 + dx / 2.0), sy * (w + 7.0 + dy / 2.0), h / 2.0);
    o.box.l = dx;
    o.box.w = dy;
    o.box.h = h;
    o.reflectivity = static_cast<float>(rng.uniform(0.15, 0.4));
    occluders_.push_back(o);
  }
  // Walls behind the sidewalks, beyond the corner buildings.
  for (int k = 0; k < config_.walls; ++k)
  {
    const int arm = rng.integer(0, 3);
    const double side = rng.chance(0.5) ? 1.0 : -1.0;
    const double start = stop + rng.uniform(30.0, 45.0);
    const double len = rng.uniform(12.0, 30.0);
    const Eigen::Vector2d d = armDirection(arm);
    const Eigen::Vector2d c2 = d * (start + len / 2.0) + leftOf(d) * side * (w + 5.5);
    Occluder o;
    o.box.center = Eigen::Vector3d(c2.x(), c2.y(), 1.25);
    o.box.l = len;
    o.box.w = 0.3;
    o.box.h = 2.5;
    o.box.yaw = std::atan2(d.y(), d.x());
    o.reflectivity = 0.2f;
    occluders_.push_back(o);
  }
  addStreetscape(rng);
}

void Intersection::addStreetscape(Rng& rng)
{
  const double w = halfWidth();
  const double end = config_.streetscape_length;
  if (end <= 0.0)
  {
    return;
  }
  auto upright = [&](const Eigen::Vector2d& c, double along_size, double across_size, double z0, double h, double yaw,
                     float reflectivity)
  {
    Occluder o;
    o.box.center = Eigen::Vector3d(c.x(), c.y(), z0 + h / 2.0);
    o.box.l = along_size;
    o.box.w = across_size;
    o.box.h = h;
    o.box.yaw = yaw;
    o.reflectivity = reflectivity;
    occluders_.push_back(o);
  };
  for (int arm = 0; arm < 4; ++arm)
  {
    const Eigen::Vector2d d = armDirection(arm);
    const double yaw = std::atan2(d.y(), d.x());
    for (const double side : {1.0, -1.0})
    {
      const Eigen::Vector2d lat = leftOf(d) * side;
      // Building blocks behind the sidewalk, beyond the corner buildings.
      const double setback = rng.uniform(9.0, 16.0);
      for (double along = w + 45.0 + rng.uniform(0.0, 10.0); along < end;)
      {
        const double len = rng.uniform(15.0, 40.0);
        const double depth = rng.uniform(10.0, 20.0);
        const double h = rng.uniform(6.0, 30.0);
        const float refl = static_cast<float>(rng.uniform(0.15, 0.45));
        upright(d * (along + len / 2.0) + lat * (w + setback + depth / 2.0), len, depth, 0.0, h, yaw, refl);
        along += len + rng.uniform(3.0, 12.0);
      }
      // Street trees (trunk and crown) on the sidewalk.
      if (rng.chance(0.8))
      {
        for (double along = w + 9.0 + rng.uniform(0.0, 3.0); along < 0.75 * end; along += rng.uniform(7.0, 11.0))
        {
          const double trunk = rng.uniform(2.5, 3.2);
          const double crown = rng.uniform(2.5, 4.5);
          const Eigen::Vector2d c = d * along + lat * (w + 3.2);
          upright(c, 0.3, 0.3, 0.0, trunk, yaw, 0.2f);
          upright(c, crown, crown, trunk, rng.uniform(2.5, 4.0), yaw, static_cast<float>(rng.uniform(0.15, 0.3)));
          occluders_.back().porosity = 0.6f;
        }
      }
      // Light poles between the parking strip and the trees.
      for (double along = w + 10.0 + rng.uniform(0.0, 8.0); along < 0.75 * end; along += rng.uniform(25.0, 35.0))
      {
        upright(d * along + lat * (w + 2.4), 0.25, 0.25, 0.0, rng.uniform(7.0, 9.0), yaw, 0.35f);
      }
    }
  }
}

int Intersection::connectorIndex(int arm, int lane, Maneuver m) const
{
  for (std::size_t i = 0; i < connectors_.size(); ++i)
  {
    if (connectors_[i].arm == arm && connectors_[i].lane == lane && connectors_[i].maneuver == m)
    {
      return static_cast<int>(i);
    }
  }
  return -1;
}

Route Intersection::route(int arm_from, int lane_from, Maneuver m) const
{
  Route r;
  r.arm_from = arm_from;
  r.maneuver = m;
  const auto allowed = lanesFor(m);
  if (std::find(allowed.begin(), allowed.end(), lane_from) == allowed.end())
  {
    lane_from = allowed.front();
  }
  r.lane_from = lane_from;
  r.arm_to = exitArm(arm_from, m);
  r.lane_to = m == Maneuver::kStraight ? lane_from : (m == Maneuver::kLeft ? 0 : config_.lanes - 1);
  r.connector = connectorIndex(arm_from, lane_from, m);
  const double stop = stopDistance();
  const double far = config_.arm_length;
  std::vector<Eigen::Vector2d> pts =
      line(incomingPoint(arm_from, lane_from, far), incomingPoint(arm_from, lane_from, stop));
  r.stop_s = far - stop;
  const auto& conn = connectors_[r.connector].points;
  pts.insert(pts.end(), conn.begin() + 1, conn.end());
  const auto out = line(outgoingPoint(r.arm_to, r.lane_to, stop), outgoingPoint(r.arm_to, r.lane_to, far));
  pts.insert(pts.end(), out.begin() + 1, out.end());
  r.path = Path2(pts);
  r.exit_s = r.path.length() - (far - stop);
  return r;
}

bool Intersection::conflict(const Route& a, const Route& b) const
{
  if (a.connector < 0 || b.connector < 0)
  {
    return false;
  }
  return conflicts_[a.connector][b.connector];
}

std::vector<Eigen::Vector2d> Intersection::lateralOffset(const std::vector<Eigen::Vector2d>& pts, double offset) const
{
  Path2 p(pts);
  std::vector<Eigen::Vector2d> out;
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    const double s = p.project(pts[i]);
    out.push_back(pts[i] + leftOf(p.tangentAt(std::min(s, p.length() - 1e-6))) * offset);
  }
  return out;
}

data::HdMap Intersection::toHdMap(const std::string& location, const Eigen::Isometry2d& local_to_world) const
{
  data::HdMap map;
  map.location = location;
  const double stop = stopDistance();
  const double far = config_.arm_length;
  const double half_lane = config_.lane_width / 2.0;
  char id[64];
  auto addLane = [&](const std::string& lane_id, const std::vector<Eigen::Vector2d>& centre, bool junction,
                     const std::string& turn)
  {
    data::MapLane lane;
    lane.id = lane_id;
    lane.lane_type = "CITY_DRIVING";
    lane.turn_direction = turn;
    lane.is_intersection = junction;
    lane.has_traffic_control = config_.signalised;
    lane.centerline = toWorld(thin(centre), local_to_world);
    lane.left_boundary = toWorld(thin(lateralOffset(centre, half_lane)), local_to_world);
    lane.right_boundary = toWorld(thin(lateralOffset(centre, -half_lane)), local_to_world);
    map.lanes.push_back(lane);
    return static_cast<int>(map.lanes.size()) - 1;
  };
  for (int arm = 0; arm < 4; ++arm)
  {
    for (int lane = 0; lane < config_.lanes; ++lane)
    {
      std::snprintf(id, sizeof(id), "arm%d_in_%d", arm, lane);
      const int in = addLane(id, line(incomingPoint(arm, lane, far), incomingPoint(arm, lane, stop)), false, "NO_TURN");
      std::snprintf(id, sizeof(id), "arm%d_out_%d", arm, lane);
      addLane(id, line(outgoingPoint(arm, lane, stop), outgoingPoint(arm, lane, far)), false, "NO_TURN");
      if (lane > 0)
      {
        std::snprintf(id, sizeof(id), "arm%d_in_%d", arm, lane - 1);
        map.lanes[in].l_neighbor_id = id;
        map.lanes[in - 2].r_neighbor_id = map.lanes[in].id;
      }
    }
  }
  for (const auto& c : connectors_)
  {
    const int to = exitArm(c.arm, c.maneuver);
    const int lane_to =
        c.maneuver == Maneuver::kStraight ? c.lane : (c.maneuver == Maneuver::kLeft ? 0 : config_.lanes - 1);
    std::snprintf(id, sizeof(id), "conn_%d_%d_%s", c.arm, c.lane, maneuverName(c.maneuver));
    const char* turn = c.maneuver == Maneuver::kLeft ? "LEFT" : (c.maneuver == Maneuver::kRight ? "RIGHT" : "NO_TURN");
    const int k = addLane(id, c.points, true, turn);
    std::snprintf(id, sizeof(id), "arm%d_in_%d", c.arm, c.lane);
    map.lanes[k].predecessors.push_back(id);
    std::snprintf(id, sizeof(id), "arm%d_out_%d", to, lane_to);
    map.lanes[k].successors.push_back(id);
  }
  // Lane successors / predecessors of the arm lanes follow from the connectors.
  for (std::size_t k = 0; k < map.lanes.size(); ++k)
  {
    if (!map.lanes[k].is_intersection)
    {
      continue;
    }
    for (auto& other : map.lanes)
    {
      if (other.id == map.lanes[k].predecessors.front())
      {
        other.successors.push_back(map.lanes[k].id);
      }
      if (other.id == map.lanes[k].successors.front())
      {
        other.predecessors.push_back(map.lanes[k].id);
      }
    }
  }
  const double w = halfWidth();
  // Junction: octagon bounded by the four stop lines.
  data::MapPolygon junction;
  junction.id = "junction_0";
  junction.points = toWorld(
      {{stop, -w}, {stop, w}, {w, stop}, {-w, stop}, {-stop, w}, {-stop, -w}, {-w, -stop}, {w, -stop}}, local_to_world);
  map.junctions.push_back(junction);
  for (const auto& cw : crosswalks_)
  {
    data::MapPolygon p;
    std::snprintf(id, sizeof(id), "crosswalk_%d", cw.arm);
    p.id = id;
    p.points = toWorld(cw.polygon, local_to_world);
    map.crosswalks.push_back(p);
    data::MapPolygon sl;
    std::snprintf(id, sizeof(id), "stopline_%d", cw.arm);
    sl.id = id;
    sl.points = toWorld({incomingPoint(cw.arm, 0, stop) - leftOf(armDirection(cw.arm)) * half_lane,
                         incomingPoint(cw.arm, config_.lanes - 1, stop) + leftOf(armDirection(cw.arm)) * half_lane},
                        local_to_world);
    map.stop_lines.push_back(sl);
  }
  return map;
}

}  // namespace sim
}  // namespace dh_vlm
