// Synthetic V2X-Seq-SPD generation: simulation, both LiDARs at their own clocks, per-side
// visibility labels, cooperative labels and the cooperation statistics.
#include "dh_vlm/sim/synthesize.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/scenario_info.h"
#include "dh_vlm/data/spd_writer.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/render.h"
#include "dh_vlm/sim/scenario.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <thread>

namespace dh_vlm
{
namespace sim
{
namespace
{
constexpr double kFramePeriod = 0.1;
constexpr double kHorizon = 5.0;           // s, ego future corridor
constexpr double kCorridorMinSpeed = 6.0;  // m/s
constexpr std::int64_t kEpochUs = 1626155000000000LL;

std::uint64_t mix64(std::uint64_t x)
{
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

std::uint64_t frameSeed(std::uint64_t sequence_seed, int frame, int side)
{
  return mix64(sequence_seed ^ mix64(static_cast<std::uint64_t>(frame) * 4 + static_cast<std::uint64_t>(side)));
}

std::string token(std::uint64_t a, std::uint64_t b, std::uint64_t c)
{
  const std::uint64_t x = mix64(a ^ mix64(b ^ mix64(c)));
  const std::uint64_t y = mix64(x);
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%08x-%04x-%04x-%04x-%012llx", static_cast<unsigned>(x >> 32),
                static_cast<unsigned>((x >> 16) & 0xFFFF), static_cast<unsigned>(x & 0xFFFF),
                static_cast<unsigned>(y >> 48), static_cast<unsigned long long>(y & 0xFFFFFFFFFFFFULL));
  return buf;
}

Eigen::Isometry3d planarPose(double x, double y, double z, double yaw)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.translate(Eigen::Vector3d(x, y, z));
  t.rotate(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return t;
}

// Agent poses of every simulation step, interpolated at arbitrary times.
class History
{
public:
  explicit History(double dt) : dt_(dt) {}
  void record(const TrafficSim& sim)
  {
    std::vector<AgentPose> row;
    row.reserve(sim.agents().size());
    for (const auto& a : sim.agents())
    {
      row.push_back(sim.pose(a));
    }
    rows_.push_back(row);
  }
  AgentPose at(int agent, double t) const
  {
    const double u = std::max(0.0, t / dt_);
    std::size_t n = static_cast<std::size_t>(std::floor(u));
    if (n + 1 >= rows_.size())
    {
      n = rows_.size() - 2;
    }
    const double a = std::clamp(u - static_cast<double>(n), 0.0, 1.0);
    const AgentPose p0 = get(n, agent);
    const AgentPose p1 = get(n + 1, agent);
    if (p0.active && p1.active)
    {
      AgentPose p;
      p.active = true;
      p.x = p0.x + a * (p1.x - p0.x);
      p.y = p0.y + a * (p1.y - p0.y);
      p.yaw = wrapAngle(p0.yaw + a * wrapAngle(p1.yaw - p0.yaw));
      p.v = p0.v + a * (p1.v - p0.v);
      return p;
    }
    return a < 0.5 ? p0 : p1;
  }

private:
  AgentPose get(std::size_t n, int agent) const
  {
    if (n >= rows_.size() || agent >= static_cast<int>(rows_[n].size()))
    {
      return AgentPose{};
    }
    return rows_[n][agent];
  }
  double dt_;
  std::vector<std::vector<AgentPose>> rows_;
};

data::Box3d agentBox(const Agent& a, const AgentPose& p)
{
  data::Box3d b;
  b.center = Eigen::Vector3d(p.x, p.y, a.h / 2.0);
  b.l = a.l;
  b.w = a.w;
  b.h = a.h;
  b.yaw = p.yaw;
  return b;
}

int occludedState(int visible, int potential)
{
  if (potential <= 0)
  {
    return 2;
  }
  const double f = static_cast<double>(visible) / potential;
  return f >= 0.75 ? 0 : (f >= 0.4 ? 1 : 2);
}

// Visibility of one side at one frame.
struct SideFrame
{
  std::string frame_id;
  std::int64_t timestamp_us = 0;
  double t = 0.0;
  std::map<int, int> returns;    // agent -> points
  std::map<int, bool> labelled;  // agent -> labelled on this side
  std::vector<int> active;       // active agents at this time
};

struct ScanJob
{
  std::vector<RayBox> boxes;
  std::vector<int> agent_of_box;  // -1 for occluders
  std::vector<bool> clutter_box;  // street clutter (never labelled)
  ScanResult result;

  // Points of the sweep whose ray ended on clutter.
  int clutterReturns() const
  {
    int n = 0;
    for (std::size_t b = 0; b < boxes.size(); ++b)
    {
      n += clutter_box[b] ? result.returns[b] : 0;
    }
    return n;
  }
};

void buildBoxes(const std::vector<Agent>& agents, const History& hist, double t, int skip_agent,
                const std::vector<Occluder>& occluders, ScanJob& job)
{
  for (const auto& a : agents)
  {
    if (a.id == skip_agent)
    {
      continue;
    }
    const AgentPose p = hist.at(a.id, t);
    if (!p.active)
    {
      continue;
    }
    job.boxes.push_back(RayBox{agentBox(a, p), a.reflectivity, true});
    job.agent_of_box.push_back(a.id);
    job.clutter_box.push_back(false);
  }
  for (const auto& o : occluders)
  {
    job.boxes.push_back(RayBox{o.box, o.reflectivity, false, o.porosity, o.scatter});
    job.agent_of_box.push_back(-1);
    job.clutter_box.push_back(o.kind != OccluderKind::kStructure);
  }
}

data::Label makeLabel(const Agent& a, const data::Box3d& box_sensor, const std::string& track_id,
                      const std::string& tok)
{
  data::Label l;
  l.token = tok;
  l.type = objectClassOf(a.kind);
  l.type_name = agentKindName(a.kind);
  l.track_id = track_id;
  l.box = box_sensor;
  l.alpha = wrapAngle(box_sensor.yaw - std::atan2(box_sensor.center.y(), box_sensor.center.x()));
  return l;
}

// The ego's 5 s future corridor: its route from its rear to where it will be in 5 s, but at
// least as far as 5 s at 6 m/s (30 m), since a yielding ego would otherwise not count what it
// yields to; 1 m rectangles, widened by 0.5 m each side.
std::vector<Rect2> egoCorridor(const Agent& ego, double s_now, double s_future)
{
  std::vector<Rect2> out;
  const double s0 = s_now - ego.l / 2.0;
  const double s1 = std::max(s_future, s_now + kHorizon * kCorridorMinSpeed) + ego.l / 2.0;
  for (double s = s0; s < s1; s += 1.0)
  {
    const double c = std::min(s + 0.5, s1);
    out.push_back(Rect2{ego.path.pointAt(c), ego.path.headingAt(c), 1.2, ego.w + 1.0});
  }
  return out;
}

std::vector<std::string> splitPart(const std::vector<std::string>& ids, std::size_t a, std::size_t b)
{
  return std::vector<std::string>(ids.begin() + a, ids.begin() + b);
}

// ---------------------------------------------------------------- the steps of one sequence
// Every step that draws from a sequence's Rng is called in the same order as before the split
// into steps: the draw order is what makes equal arguments give byte-identical output.

// Scenario family of each sequence. Resolved before anything is written, so that a bad
// scenario family leaves no output folder behind.
std::vector<ScenarioFamily> sequenceFamilies(const SynthesisOptions& o)
{
  if (o.out_dir.empty())
  {
    throw Error("", "output folder", "an output folder is required");
  }
  if (o.sequences < 1)
  {
    throw Error("", "sequences", "must be at least 1");
  }
  if (o.frames < 1)
  {
    throw Error("", "frames", "must be at least 1");
  }
  if (o.lanes < 0 || o.lanes > 4)
  {
    throw Error("", "lanes", "must be 0 (family default) or 1..4");
  }
  if (o.min_points < 1)
  {
    throw Error("", "min_points", "must be at least 1");
  }
  o.clutter.validate("clutter config");
  const bool mix = o.scenario == "mix";
  const ScenarioFamily single = mix ? ScenarioFamily::kDense : parseScenarioFamily(o.scenario);
  const ScenarioFamily order[4] = {ScenarioFamily::kOccludedPedestrian, ScenarioFamily::kUnprotectedLeft,
                                   ScenarioFamily::kStalledVehicle, ScenarioFamily::kDense};
  std::vector<ScenarioFamily> families;
  for (int seq = 0; seq < o.sequences; ++seq)
  {
    families.push_back(mix ? order[seq % 4] : single);
  }
  return families;
}

// The two LiDAR models, shared by every sequence.
struct Lidars
{
  LidarSimulator vehicle{vehicleLidarConfig()};
  LidarSimulator infrastructure{infrastructureLidarConfig()};
};

// What one sequence fixes before its first frame: the scenario, where it lies in the world,
// how the sensors are mounted and when they fire.
struct SequenceSetup
{
  int index = 0;
  std::uint64_t seed = 0;
  std::unique_ptr<Scenario> scenario;
  std::string sequence_id;
  std::string location;
  Eigen::Isometry3d local_to_world = Eigen::Isometry3d::Identity();
  Eigen::Isometry2d local_to_world_2d = Eigen::Isometry2d::Identity();
  Eigen::Isometry3d lidar_to_novatel = Eigen::Isometry3d::Identity();
  // The roadside's level virtual-LiDAR frame, ~1.7 m above the road below the pole's scanner
  // (the release's convention), and the scanner's height above that frame.
  Eigen::Isometry3d vlidar_local = Eigen::Isometry3d::Identity();
  double scanner_above_vlidar = 0.0;
  // What infrastructure-side calibration says: the true pole pose plus calib_error.
  Eigen::Isometry3d vlidar_world_written = Eigen::Isometry3d::Identity();
  Eigen::Vector3d calib_error = Eigen::Vector3d::Zero();
  std::int64_t base_us = 0;
  std::vector<double> veh_t;  // s, per vehicle frame
  std::vector<double> inf_t;  // s, per infrastructure frame
};

// The intersection, its agents and the sequence's place in the world.
SequenceSetup buildWorld(int seq, std::uint64_t seq_seed, ScenarioFamily family, int lanes, Rng& rng)
{
  SequenceSetup s;
  s.index = seq;
  s.seed = seq_seed;
  s.scenario = buildScenario(family, rng, lanes);
  s.sequence_id = data::formatSequenceId(seq);
  char loc[64];
  std::snprintf(loc, sizeof(loc), "synthetic_crossing_%04d", seq);
  s.location = loc;

  const double world_yaw = rng.uniform(-M_PI, M_PI);
  // One draw per statement: the order of argument evaluation is unspecified in C++.
  const double origin_x = rng.uniform(-3000.0, 3000.0);
  const double origin_y = rng.uniform(-3000.0, 3000.0);
  const Eigen::Vector2d world_origin(origin_x, origin_y);
  s.local_to_world = planarPose(world_origin.x(), world_origin.y(), 0.0, world_yaw);
  s.local_to_world_2d.translate(world_origin);
  s.local_to_world_2d.rotate(world_yaw);
  return s;
}

// Roof LiDAR (yaw-only mounting, so that the SPD offset stays planar), the pole LiDAR with its
// level virtual-LiDAR frame ~1.7 m above the road (the road then lies at z ~ -1.7 there, as in
// the release) and the calibration error of the roadside pose (world frame) that
// system_error_offset corrects.
void mountSensors(SequenceSetup& s, Rng& rng)
{
  const double lidar_x = rng.uniform(0.2, 0.5);
  const double lidar_yaw = rng.uniform(-0.01, 0.01);
  s.lidar_to_novatel = planarPose(lidar_x, 0.0, 1.95, lidar_yaw);
  const Eigen::Vector2d pole = s.scenario->world->cornerPole(s.scenario->pole_corner);
  const double pole_yaw = std::atan2(-pole.y(), -pole.x()) + rng.uniform(-0.08, 0.08);
  const double scanner_height = rng.uniform(5.7, 6.3);
  const double vlidar_height = rng.uniform(1.6, 1.8);
  s.vlidar_local = planarPose(pole.x(), pole.y(), vlidar_height, pole_yaw);
  s.scanner_above_vlidar = scanner_height - vlidar_height;
  // A residual levelling error of the virtual frame, far below what would tilt the far road.
  s.vlidar_local.rotate(Eigen::AngleAxisd(rng.uniform(-0.001, 0.001), Eigen::Vector3d::UnitY()));
  s.vlidar_local.rotate(Eigen::AngleAxisd(rng.uniform(-0.001, 0.001), Eigen::Vector3d::UnitX()));
  const Eigen::Isometry3d vlidar_world = s.local_to_world * s.vlidar_local;
  const double error_x = rng.normal(0.0, 0.35);
  const double error_y = rng.normal(0.0, 0.35);
  s.calib_error = Eigen::Vector3d(error_x, error_y, 0.0);
  s.vlidar_world_written = vlidar_world;
  s.vlidar_world_written.translation() += s.calib_error;
}

// 10 Hz each, the roadside shifted by up to 45 ms, both jittered by up to 3 ms.
void drawSensorClocks(SequenceSetup& s, int frames, Rng& rng)
{
  s.base_us = kEpochUs + static_cast<std::int64_t>(s.index) * 3600000000LL;
  const double inf_offset = rng.integer(-45000, 45000) * 1e-6;
  s.veh_t.resize(frames);
  s.inf_t.resize(frames);
  for (int k = 0; k < frames; ++k)
  {
    s.veh_t[k] = kFramePeriod * (k + 1) + rng.integer(-3000, 3000) * 1e-6;
    s.inf_t[k] = kFramePeriod * (k + 1) + inf_offset + rng.integer(-3000, 3000) * 1e-6;
  }
}

// The whole simulated traffic of a sequence, recorded before any sensor runs (the corridor of
// a frame needs the ego's future).
struct TrafficRun
{
  explicit TrafficRun(double step) : dt(step), hist(step) {}

  // Ego arc length along its path at time t, interpolated between simulation steps.
  double egoSAt(double t) const
  {
    const double u = std::max(0.0, t / dt);
    std::size_t n = std::min(static_cast<std::size_t>(std::floor(u)), ego_s.size() - 2);
    const double a = std::clamp(u - static_cast<double>(n), 0.0, 1.0);
    return ego_s[n] + a * (ego_s[n + 1] - ego_s[n]);
  }

  double dt;
  History hist;
  std::vector<double> ego_s;
  double ego_start_speed = 0.0;
};

TrafficRun runTraffic(Scenario& sc, int frames, Rng& rng)
{
  TrafficSim& traffic = *sc.traffic;
  TrafficRun run(traffic.config().dt);
  const double t_end = kFramePeriod * (frames + 1) + kHorizon + 0.2;
  run.hist.record(traffic);
  run.ego_s.push_back(traffic.agents()[sc.ego].s);
  run.ego_start_speed = traffic.agents()[sc.ego].v;
  while (traffic.time() < t_end)
  {
    sc.spawn(rng);
    traffic.step();
    run.hist.record(traffic);
    run.ego_s.push_back(traffic.agents()[sc.ego].s);
  }
  return run;
}

// Moves refused by the overlap guard, counted and spelled out for the tool's report.
void recordGuardEvents(const Scenario& sc, SequenceStats& ss)
{
  const TrafficSim& traffic = *sc.traffic;
  const std::vector<Agent>& agents = traffic.agents();
  for (const auto& a : agents)
  {
    ss.guard_stops += a.guard_stops;
  }
  ss.ego_guard_stops = agents[sc.ego].guard_stops;
  for (const auto& g : traffic.guardEvents())
  {
    char line[200];
    const Agent& a = agents[g.agent];
    const Agent& b = agents[g.other];
    std::snprintf(line, sizeof(line), "t=%.2f s %s %d (arm %d %s) would overlap %s %d (arm %d %s)", g.time,
                  agentKindName(a.kind), g.agent, a.route.arm_from,
                  a.route.connector >= 0 ? maneuverName(a.route.maneuver) : "-", agentKindName(b.kind), g.other,
                  b.route.arm_from, b.route.connector >= 0 ? maneuverName(b.route.maneuver) : "-");
    ss.guard_events.push_back(line);
  }
}

// Lines drawn by the cameras: lane boundaries of the arms, crosswalks and stop lines.
std::vector<Polyline3> cameraLines(const Intersection& world, const std::string& location)
{
  std::vector<Polyline3> lines;
  const data::HdMap local_map = world.toHdMap(location, Eigen::Isometry2d::Identity());
  auto lift = [](const std::vector<Eigen::Vector2d>& pts, bool closed)
  {
    Polyline3 out;
    for (const auto& p : pts)
    {
      out.emplace_back(p.x(), p.y(), 0.02);
    }
    if (closed && !pts.empty())
    {
      out.emplace_back(pts.front().x(), pts.front().y(), 0.02);
    }
    return out;
  };
  for (const auto& lane : local_map.lanes)
  {
    if (!lane.is_intersection)
    {
      lines.push_back(lift(lane.left_boundary, false));
      lines.push_back(lift(lane.right_boundary, false));
    }
  }
  for (const auto& c : local_map.crosswalks)
  {
    lines.push_back(lift(c.points, true));
  }
  for (const auto& c : local_map.stop_lines)
  {
    lines.push_back(lift(c.points, false));
  }
  return lines;
}

// Per-side track ids, distinct across sequences and sides (0 vehicle, 1 roadside, 2 cooperative).
std::string trackId(int seq, int side, int agent)
{
  return std::to_string(seq * 1000000 + side * 100000 + agent + 1);
}

// Label tokens; the cooperative labels refer back to the per-side ones, so each has one spelling.
std::string vehicleLabelToken(std::uint64_t seq_seed, int frame, int agent)
{
  return token(seq_seed, static_cast<std::uint64_t>(frame) * 2, static_cast<std::uint64_t>(agent));
}

std::string infraLabelToken(std::uint64_t seq_seed, int frame, int agent)
{
  return token(seq_seed, static_cast<std::uint64_t>(frame) * 2 + 1, static_cast<std::uint64_t>(agent));
}

std::string cooperativeLabelToken(std::uint64_t seq_seed, int frame, int agent)
{
  return token(seq_seed, 0xC0000000ULL + static_cast<std::uint64_t>(frame), static_cast<std::uint64_t>(agent));
}

// Both LiDAR sweeps of one frame pair, in the scene's local frame.
struct FrameScans
{
  ScanJob veh;
  ScanJob inf;
  Eigen::Isometry3d novatel_local = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d lidar_local = Eigen::Isometry3d::Identity();
  std::int64_t v_us = 0;
  std::int64_t i_us = 0;
  double ego_speed = 0.0;
};

// Ray-casts the vehicle LiDAR (ego excluded) at the vehicle time and the pole LiDAR at the
// roadside time, each with its own per-frame noise stream.
FrameScans simulateLidars(const SequenceSetup& s, const TrafficRun& run, const Lidars& lidars, bool threads, int k)
{
  const std::vector<Agent>& agents = s.scenario->traffic->agents();
  const Intersection& world = *s.scenario->world;
  const Agent& ego = agents[s.scenario->ego];
  FrameScans f;
  const AgentPose ep = run.hist.at(ego.id, s.veh_t[k]);
  f.ego_speed = ep.v;
  f.novatel_local = planarPose(ep.x, ep.y, 0.0, ep.yaw);
  f.lidar_local = f.novatel_local * s.lidar_to_novatel;

  buildBoxes(agents, run.hist, s.veh_t[k], ego.id, world.occluders(), f.veh);
  buildBoxes(agents, run.hist, s.inf_t[k], -1, world.occluders(), f.inf);
  Rng vrng(frameSeed(s.seed, k, 0));
  Rng irng(frameSeed(s.seed, k, 1));
  f.v_us = s.base_us + static_cast<std::int64_t>(std::llround(s.veh_t[k] * 1e6));
  f.i_us = s.base_us + static_cast<std::int64_t>(std::llround(s.inf_t[k] * 1e6));
  auto scanVehicle = [&]()
  { f.veh.result = lidars.vehicle.scan(f.lidar_local, f.veh.boxes, vrng, true, f.v_us * 1e-6); };
  auto scanInfra = [&]()
  { f.inf.result = lidars.infrastructure.scan(s.vlidar_local, f.inf.boxes, irng, false, 0.0, s.scanner_above_vlidar); };
  if (threads)
  {
    std::thread th(scanInfra);
    scanVehicle();
    th.join();
  }
  else
  {
    scanVehicle();
    scanInfra();
  }
  return f;
}

// The vehicle frame: its cloud, poses and the labels of the agents with at least min_points
// returns; records what the vehicle saw in `side` for the cooperative step.
data::SpdVehicleFrameData labelVehicleFrame(const SequenceSetup& s, FrameScans& f, int min_points, int k,
                                            SideFrame& side)
{
  const std::vector<Agent>& agents = s.scenario->traffic->agents();
  data::SpdVehicleFrameData vf;
  vf.pointcloud_timestamp_us = f.v_us;
  vf.cloud = std::move(f.veh.result.cloud);
  vf.lidar_to_novatel = s.lidar_to_novatel;
  vf.novatel_to_world = s.local_to_world * f.novatel_local;
  side.t = s.veh_t[k];
  side.timestamp_us = f.v_us;
  const Eigen::Isometry3d local_to_lidar = f.lidar_local.inverse();
  for (std::size_t b = 0; b < f.veh.boxes.size(); ++b)
  {
    const int id = f.veh.agent_of_box[b];
    if (id < 0)
    {
      continue;
    }
    side.active.push_back(id);
    side.returns[id] = f.veh.result.returns[b];
    const bool seen = f.veh.result.returns[b] >= min_points;
    side.labelled[id] = seen;
    if (seen)
    {
      data::Label l = makeLabel(agents[id], data::transformBox(f.veh.boxes[b].box, local_to_lidar),
                                trackId(s.index, 0, id), vehicleLabelToken(s.seed, k, id));
      l.occluded_state = occludedState(f.veh.result.visible_rays[b], f.veh.result.potential_rays[b]);
      vf.lidar_labels.push_back(l);
    }
  }
  return vf;
}

// The infrastructure frame: as the vehicle frame, in the level virtual-LiDAR frame, with
// truncation where part of a box lies outside the pole LiDAR's horizontal field of view.
data::SpdInfraFrameData labelInfrastructureFrame(const SequenceSetup& s, const LidarConfig& ic, FrameScans& f,
                                                 int min_points, int k, SideFrame& side)
{
  const std::vector<Agent>& agents = s.scenario->traffic->agents();
  const int pole_corner = s.scenario->pole_corner;
  data::SpdInfraFrameData inf;
  inf.pointcloud_timestamp_us = f.i_us;
  inf.cloud = std::move(f.inf.result.cloud);
  inf.virtuallidar_to_world = s.vlidar_world_written;
  inf.camera_ip = "10.0.0." + std::to_string(10 + pole_corner);
  inf.camera_id = "cam_" + std::to_string(pole_corner);
  inf.lidar_id = "lidar_" + std::to_string(pole_corner);
  side.t = s.inf_t[k];
  side.timestamp_us = f.i_us;
  const Eigen::Isometry3d local_to_vlidar = s.vlidar_local.inverse();
  const Eigen::Matrix3d untilt = Eigen::AngleAxisd(-ic.pitch_down, Eigen::Vector3d::UnitY()).toRotationMatrix();
  for (std::size_t b = 0; b < f.inf.boxes.size(); ++b)
  {
    const int id = f.inf.agent_of_box[b];
    if (id < 0)
    {
      continue;
    }
    side.active.push_back(id);
    side.returns[id] = f.inf.result.returns[b];
    const bool seen = f.inf.result.returns[b] >= min_points;
    side.labelled[id] = seen;
    if (seen)
    {
      const data::Box3d box = data::transformBox(f.inf.boxes[b].box, local_to_vlidar);
      data::Label l = makeLabel(agents[id], box, trackId(s.index, 1, id), infraLabelToken(s.seed, k, id));
      l.occluded_state = occludedState(f.inf.result.visible_rays[b], f.inf.result.potential_rays[b]);
      int inside = 0;
      for (const auto& c : data::boxCorners(box))
      {
        const Eigen::Vector3d d = untilt * c;
        const double az = std::atan2(d.y(), d.x());
        inside += (az >= ic.azimuth_min && az <= ic.azimuth_max) ? 1 : 0;
      }
      l.truncated_state = inside == 8 ? 0 : 1;
      inf.lidar_labels.push_back(l);
    }
  }
  return inf;
}

// Camera views of one frame pair. Rendering also writes each projected LiDAR label's 2-D box
// (and image truncation) into that label, so it runs after labelling and before writing.
struct CameraViews
{
  CameraRig vehicle;
  CameraRig infrastructure;
  std::vector<Polyline3> lines;
};

void renderCameras(const CameraViews& views, const SequenceSetup& s, const FrameScans& f, data::SpdVehicleFrameData& vf,
                   data::SpdInfraFrameData& inf)
{
  vf.camera = renderCamera(views.vehicle, f.lidar_local, f.veh.boxes, views.lines, vf.lidar_labels);
  vf.camera->image_timestamp_us = f.v_us;
  inf.camera = renderCamera(views.infrastructure, s.vlidar_local, f.inf.boxes, views.lines, inf.lidar_labels);
  inf.camera->image_timestamp_us = f.i_us;
}

// The roadside frame nearest in time to a vehicle frame (the first one on ties).
int nearestInfrastructureFrame(const std::vector<SideFrame>& inf_frames, std::int64_t timestamp_us)
{
  int j = 0;
  for (int c = 1; c < static_cast<int>(inf_frames.size()); ++c)
  {
    if (std::llabs(inf_frames[c].timestamp_us - timestamp_us) < std::llabs(inf_frames[j].timestamp_us - timestamp_us))
    {
      j = c;
    }
  }
  return j;
}

// The ego's corridor at one time with the bounding box of its rectangle centres, which lets
// far-away agents skip the rectangle tests.
struct Corridor
{
  std::vector<Rect2> rects;
  Eigen::Vector2d min{1e18, 1e18};
  Eigen::Vector2d max{-1e18, -1e18};
};

Corridor egoCorridorAt(const Agent& ego, const TrafficRun& run, double t)
{
  Corridor c;
  c.rects = egoCorridor(ego, run.egoSAt(t), run.egoSAt(t + kHorizon));
  for (const auto& r : c.rects)
  {
    c.min = c.min.cwiseMin(r.center);
    c.max = c.max.cwiseMax(r.center);
  }
  return c;
}

// Whether an agent's footprint, sampled every 0.5 s over the horizon, enters the corridor.
bool entersCorridor(const Agent& a, const History& hist, double t, const Corridor& corridor)
{
  for (double tau = 0.0; tau <= kHorizon + 1e-9; tau += 0.5)
  {
    const AgentPose q = hist.at(a.id, t + tau);
    if (!q.active)
    {
      continue;
    }
    const Rect2 fp{Eigen::Vector2d(q.x, q.y), q.yaw, a.l, a.w};
    if (fp.center.x() < corridor.min.x() - 15.0 || fp.center.y() < corridor.min.y() - 15.0 ||
        fp.center.x() > corridor.max.x() + 15.0 || fp.center.y() > corridor.max.y() + 15.0)
    {
      continue;
    }
    for (const auto& r : corridor.rects)
    {
      if (rectsOverlap(fp, r))
      {
        return true;
      }
    }
  }
  return false;
}

// One cooperative pair with its labels, and what it counts towards the statistics.
struct CooperativeFrame
{
  data::SpdCooperativePairData pair;
  FrameTruth truth;
  bool any_corridor = false;
  bool key_conflict = false;
  std::size_t active = 0;
};

// Pairs vehicle frame k with the nearest roadside frame, labels every agent either side saw
// (vehicle LiDAR frame, vehicle time) and decides whether the roadside was needed.
CooperativeFrame labelCooperativePair(const SequenceSetup& s, const TrafficRun& run,
                                      const std::vector<SideFrame>& veh_frames,
                                      const std::vector<SideFrame>& inf_frames,
                                      const Eigen::Isometry3d& veh_lidar_local, bool keep_truth, int k)
{
  const std::vector<Agent>& agents = s.scenario->traffic->agents();
  const Agent& ego = agents[s.scenario->ego];
  const int key_agent = s.scenario->key_agent;
  const SideFrame& vs = veh_frames[k];
  const int j = nearestInfrastructureFrame(inf_frames, vs.timestamp_us);
  const SideFrame& is = inf_frames[j];
  const Eigen::Isometry3d lidar_world = s.local_to_world * veh_lidar_local;
  const Eigen::Isometry3d local_to_lidar = veh_lidar_local.inverse();
  CooperativeFrame cf;
  data::SpdCooperativePairData& pair = cf.pair;
  pair.vehicle_frame = vs.frame_id;
  pair.infrastructure_frame = is.frame_id;
  // SPD adds [delta_x, delta_y, 0] to the i2v translation; the written pose is off by
  // calib_error (world), i.e. by R^T calib_error in the vehicle LiDAR frame.
  const Eigen::Vector3d err_vehicle = lidar_world.rotation().transpose() * s.calib_error;
  pair.system_error_offset.delta_x = -err_vehicle.x();
  pair.system_error_offset.delta_y = -err_vehicle.y();

  const AgentPose ep = run.hist.at(ego.id, vs.t);
  const Corridor corridor = egoCorridorAt(ego, run, vs.t);
  FrameTruth& ft = cf.truth;
  ft.vehicle_frame = vs.frame_id;
  ft.infrastructure_frame = is.frame_id;
  ft.ego_speed = ep.v;
  ft.ego_world = data::transformBox(agentBox(ego, ep), s.local_to_world);
  for (int id : vs.active)
  {
    const Agent& a = agents[id];
    const AgentPose p = run.hist.at(id, vs.t);
    const data::Box3d box_local = agentBox(a, p);
    const bool veh_seen = vs.labelled.at(id);
    const auto inf_it = is.labelled.find(id);
    const bool inf_seen = inf_it != is.labelled.end() && inf_it->second;
    const bool in_corridor = entersCorridor(a, run.hist, vs.t, corridor);
    const int vret = vs.returns.at(id);
    const auto ir = is.returns.find(id);
    const int iret = ir == is.returns.end() ? 0 : ir->second;
    cf.any_corridor = cf.any_corridor || in_corridor;
    if (in_corridor && vret == 0 && inf_seen)
    {
      ft.cooperation = true;
      cf.key_conflict = cf.key_conflict || id == key_agent;
    }
    if (keep_truth)
    {
      TruthObject to;
      to.agent = id;
      to.type = objectClassOf(a.kind);
      to.box_world = data::transformBox(box_local, s.local_to_world);
      to.box_vehicle = data::transformBox(box_local, local_to_lidar);
      to.vehicle_returns = vret;
      to.infra_returns = iret;
      to.in_corridor = in_corridor;
      to.is_key = id == key_agent;
      ft.objects.push_back(to);
    }
    if (!veh_seen && !inf_seen)
    {
      continue;
    }
    data::Label l = makeLabel(a, data::transformBox(box_local, local_to_lidar), trackId(s.index, 2, id),
                              cooperativeLabelToken(s.seed, k, id));
    l.has_cooperative = true;
    auto& c = l.cooperative;
    c.from_side = veh_seen && inf_seen ? "coop" : (veh_seen ? "veh" : "inf");
    c.veh_pointcloud_timestamp_us = vs.timestamp_us;
    c.inf_pointcloud_timestamp_us = is.timestamp_us;
    c.veh_frame_id = vs.frame_id;
    c.inf_frame_id = is.frame_id;
    c.veh_track_id = veh_seen ? trackId(s.index, 0, id) : "-1";
    c.inf_track_id = inf_seen ? trackId(s.index, 1, id) : "-1";
    c.veh_token = veh_seen ? vehicleLabelToken(s.seed, k, id) : "-1";
    c.inf_token = inf_seen ? infraLabelToken(s.seed, j, id) : "-1";
    pair.labels.push_back(l);
  }
  cf.active = vs.active.size();
  return cf;
}

// One sequence's statistics and the sum of its active agents over frames (for the total).
struct SequenceResult
{
  SequenceStats stats;
  double active_sum = 0.0;
};

// Builds, simulates, senses, labels and writes one sequence.
SequenceResult synthesizeSequence(const SynthesisOptions& o, int seq, std::uint64_t seq_seed, ScenarioFamily family,
                                  const Lidars& lidars, data::SpdWriter& writer)
{
  Rng rng(seq_seed);
  SequenceSetup setup = buildWorld(seq, seq_seed, family, o.lanes, rng);
  // Clutter draws from a stream of its own: the scene's traffic stays what it was without it.
  const ClutterSummary clutter = addClutter(*setup.scenario, o.clutter, mix64(seq_seed ^ 0xC1077E5C1077E5ULL));
  mountSensors(setup, rng);
  drawSensorClocks(setup, o.frames, rng);
  const TrafficRun run = runTraffic(*setup.scenario, o.frames, rng);
  const Intersection& world = *setup.scenario->world;

  SequenceResult result;
  SequenceStats& ss = result.stats;
  ss.sequence_id = setup.sequence_id;
  ss.scenario = scenarioName(family);
  ss.location = setup.location;
  ss.signalised = world.config().signalised;
  ss.lanes = world.config().lanes;
  ss.frames = o.frames;
  ss.clutter_items = clutter.items;
  ss.clutter_boxes = clutter.boxes;
  if (o.keep_truth)
  {
    for (const auto& oc : world.occluders())
    {
      if (oc.kind != OccluderKind::kStructure)
      {
        ss.clutter.push_back(ClutterBox{oc.kind, data::transformBox(oc.box, setup.local_to_world)});
      }
    }
  }
  recordGuardEvents(*setup.scenario, ss);

  writer.beginSequence(setup.sequence_id, setup.location);
  writer.writeMap(world.toHdMap(setup.location, setup.local_to_world_2d));

  CameraViews views{
      vehicleCameraRig(o.image_width, o.image_height), infrastructureCameraRig(o.image_width, o.image_height), {}};
  // The roadside camera sits on the pole with the scanner, above the virtual LiDAR frame.
  views.infrastructure.camera_to_sensor.translation().z() += setup.scanner_above_vlidar;
  if (o.images)
  {
    views.lines = cameraLines(world, setup.location);
  }

  std::vector<SideFrame> veh_frames(o.frames);
  std::vector<SideFrame> inf_frames(o.frames);
  std::vector<Eigen::Isometry3d> veh_lidar_local(o.frames);
  double veh_labels = 0.0;
  double inf_labels = 0.0;
  double veh_clutter_points = 0.0;
  double inf_clutter_points = 0.0;
  double ego_min_speed = run.ego_start_speed;
  for (int k = 0; k < o.frames; ++k)
  {
    FrameScans scans = simulateLidars(setup, run, lidars, o.threads, k);
    ego_min_speed = std::min(ego_min_speed, scans.ego_speed);
    const int veh_clutter = scans.veh.clutterReturns();
    const int inf_clutter = scans.inf.clutterReturns();
    veh_clutter_points += veh_clutter;
    inf_clutter_points += inf_clutter;
    if (o.keep_truth)
    {
      ss.vehicle_clutter_returns.push_back(veh_clutter);
      ss.infra_clutter_returns.push_back(inf_clutter);
    }
    veh_lidar_local[k] = scans.lidar_local;
    data::SpdVehicleFrameData vf = labelVehicleFrame(setup, scans, o.min_points, k, veh_frames[k]);
    data::SpdInfraFrameData inf =
        labelInfrastructureFrame(setup, lidars.infrastructure.config(), scans, o.min_points, k, inf_frames[k]);
    veh_labels += vf.lidar_labels.size();
    inf_labels += inf.lidar_labels.size();
    if (o.images)
    {
      renderCameras(views, setup, scans, vf, inf);
    }
    veh_frames[k].frame_id = writer.addVehicleFrame(vf);
    inf_frames[k].frame_id = writer.addInfrastructureFrame(inf);
  }

  for (int k = 0; k < o.frames; ++k)
  {
    CooperativeFrame cf = labelCooperativePair(setup, run, veh_frames, inf_frames, veh_lidar_local[k], o.keep_truth, k);
    result.active_sum += cf.active;
    ss.cooperation_frames += cf.truth.cooperation ? 1 : 0;
    ss.key_conflict_frames += cf.key_conflict ? 1 : 0;
    ss.corridor_frames += cf.any_corridor ? 1 : 0;
    writer.addCooperativePair(cf.pair);
    if (o.keep_truth)
    {
      ss.truth.push_back(std::move(cf.truth));
    }
  }
  writer.endSequence();
  ss.agents_per_frame = result.active_sum / o.frames;
  ss.vehicle_labels_per_frame = veh_labels / o.frames;
  ss.infra_labels_per_frame = inf_labels / o.frames;
  ss.ego_min_speed = ego_min_speed;
  ss.vehicle_clutter_points_per_frame = veh_clutter_points / o.frames;
  ss.infra_clutter_points_per_frame = inf_clutter_points / o.frames;
  return result;
}

// Devkit-style split, 46 : 21 : 28 like V2X-Seq-SPD, sequences shuffled by the seed.
data::SpdSplit drawSplit(const std::vector<std::string>& sequence_ids, Rng& master)
{
  std::vector<std::string> ids = sequence_ids;
  for (int i = static_cast<int>(ids.size()) - 1; i > 0; --i)
  {
    std::swap(ids[i], ids[master.integer(0, i)]);
  }
  const std::size_t n = ids.size();
  const std::size_t n_test =
      n >= 3 ? std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(n * 28.0 / 95.0))) : 0;
  const std::size_t n_val =
      n >= 2 ? std::max<std::size_t>(1, static_cast<std::size_t>(std::llround(n * 21.0 / 95.0))) : 0;
  const std::size_t n_train = n - n_val - n_test;
  data::SpdSplitPart part;
  part.train = splitPart(ids, 0, n_train);
  part.val = splitPart(ids, n_train, n - n_test);
  part.test = splitPart(ids, n - n_test, n);
  for (auto* p : {&part.train, &part.val, &part.test})
  {
    std::sort(p->begin(), p->end());
  }
  data::SpdSplit split;
  split.batch_split = part;
  split.vehicle_split = part;
  split.infrastructure_split = part;
  split.cooperative_split = part;
  return split;
}
}  // namespace

std::vector<std::string> scenarioChoices()
{
  std::vector<std::string> names = {"mix"};
  for (const ScenarioFamily f : {ScenarioFamily::kOccludedPedestrian, ScenarioFamily::kUnprotectedLeft,
                                 ScenarioFamily::kStalledVehicle, ScenarioFamily::kDense})
  {
    names.push_back(scenarioName(f));
  }
  return names;
}

SynthesisStats synthesizeSpd(const SynthesisOptions& o)
{
  const std::vector<ScenarioFamily> families = sequenceFamilies(o);
  const auto t_start = std::chrono::steady_clock::now();
  data::SpdWriter writer(o.out_dir);
  const Lidars lidars;
  Rng master(o.seed);
  SynthesisStats stats;
  std::vector<std::string> sequence_ids;
  double agent_sum = 0.0;
  int coop_sum = 0;
  for (int seq = 0; seq < o.sequences; ++seq)
  {
    const std::uint64_t seq_seed = master.split();
    SequenceResult r = synthesizeSequence(o, seq, seq_seed, families[seq], lidars, writer);
    sequence_ids.push_back(r.stats.sequence_id);
    agent_sum += r.active_sum;
    coop_sum += r.stats.cooperation_frames;
    stats.guard_stops += r.stats.guard_stops;
    stats.ego_guard_stops += r.stats.ego_guard_stops;
    stats.per_sequence.push_back(std::move(r.stats));
  }
  writer.setSplit(drawSplit(sequence_ids, master));
  writer.finish();
  // The facts the SPD files cannot carry (family, control), for the QA set and per-family scores.
  data::ScenarioInfo info;
  for (const auto& s : stats.per_sequence)
  {
    info[s.sequence_id] = data::SequenceScenario{s.scenario, s.signalised ? "signal" : "all_way_stop", s.lanes};
  }
  data::writeScenarioInfo(o.out_dir, info);

  stats.sequences = o.sequences;
  stats.frames = o.sequences * o.frames;
  stats.agents_per_frame = agent_sum / stats.frames;
  stats.cooperation_value = static_cast<double>(coop_sum) / stats.frames;
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  stats.frames_per_second = stats.frames / std::max(stats.seconds, 1e-9);
  return stats;
}

std::string statsToJson(const SynthesisStats& s)
{
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "{\"sequences\": %d, \"frames\": %d, \"agents_per_frame\": %.2f, \"cooperation_value\": %.4f, "
                "\"seconds\": %.3f, \"frames_per_second\": %.2f, \"guard_stops\": %d, \"ego_guard_stops\": %d, "
                "\"per_sequence\": [",
                s.sequences, s.frames, s.agents_per_frame, s.cooperation_value, s.seconds, s.frames_per_second,
                s.guard_stops, s.ego_guard_stops);
  out += buf;
  for (std::size_t i = 0; i < s.per_sequence.size(); ++i)
  {
    const auto& q = s.per_sequence[i];
    std::snprintf(buf, sizeof(buf),
                  "%s{\"sequence\": \"%s\", \"scenario\": \"%s\", \"frames\": %d, \"agents_per_frame\": %.2f, "
                  "\"vehicle_labels_per_frame\": %.2f, \"infra_labels_per_frame\": %.2f, \"cooperation_frames\": %d, "
                  "\"key_conflict_frames\": %d, \"guard_stops\": %d, \"ego_min_speed\": %.2f, "
                  "\"clutter_boxes\": %d, \"vehicle_clutter_points_per_frame\": %.1f, "
                  "\"infra_clutter_points_per_frame\": %.1f}",
                  i ? ", " : "", q.sequence_id.c_str(), q.scenario.c_str(), q.frames, q.agents_per_frame,
                  q.vehicle_labels_per_frame, q.infra_labels_per_frame, q.cooperation_frames, q.key_conflict_frames,
                  q.guard_stops, q.ego_min_speed, q.clutter_boxes, q.vehicle_clutter_points_per_frame,
                  q.infra_clutter_points_per_frame);
    out += buf;
  }
  out += "]}";
  return out;
}

}  // namespace sim
}  // namespace dh_vlm
