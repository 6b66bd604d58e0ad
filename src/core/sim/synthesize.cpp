// Synthetic V2X-Seq-SPD generation: simulation, both LiDARs at their own clocks, per-side
// visibility labels, cooperative labels and the cooperation statistics.
#include "dh_vlm/sim/synthesize.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/spd_writer.h"
#include "dh_vlm/sim/lidar.h"
#include "dh_vlm/sim/render.h"
#include "dh_vlm/sim/scenario.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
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
  ScanResult result;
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
    job.boxes.push_back(RayBox{agentBox(a, p), a.intensity, true});
    job.agent_of_box.push_back(a.id);
  }
  for (const auto& o : occluders)
  {
    job.boxes.push_back(RayBox{o.box, o.intensity, false});
    job.agent_of_box.push_back(-1);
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
}  // namespace

SynthesisStats synthesizeSpd(const SynthesisOptions& o)
{
  if (o.out_dir.empty())
  {
    throw Error("", "--out", "an output folder is required");
  }
  if (o.sequences < 1)
  {
    throw Error("", "--sequences", "must be at least 1");
  }
  if (o.frames < 1)
  {
    throw Error("", "--frames", "must be at least 1");
  }
  if (o.lanes < 0 || o.lanes > 4)
  {
    throw Error("", "--lanes", "must be 0 (family default) or 1..4");
  }
  if (o.min_points < 1)
  {
    throw Error("", "min_points", "must be at least 1");
  }
  const bool mix = o.scenario == "mix";
  const ScenarioFamily single = mix ? ScenarioFamily::kDense : parseScenarioFamily(o.scenario);
  const ScenarioFamily order[4] = {ScenarioFamily::kOccludedPedestrian, ScenarioFamily::kUnprotectedLeft,
                                   ScenarioFamily::kStalledVehicle, ScenarioFamily::kDense};

  const auto t_start = std::chrono::steady_clock::now();
  data::SpdWriter writer(o.out_dir);
  const LidarSimulator veh_lidar(vehicleLidarConfig());
  const LidarSimulator inf_lidar(infrastructureLidarConfig());
  Rng master(o.seed);
  SynthesisStats stats;
  std::vector<std::string> sequence_ids;
  double agent_sum = 0.0;
  int coop_sum = 0;

  for (int seq = 0; seq < o.sequences; ++seq)
  {
    const std::uint64_t seq_seed = master.split();
    Rng rng(seq_seed);
    const ScenarioFamily family = mix ? order[seq % 4] : single;
    auto sc = buildScenario(family, rng, o.lanes);
    TrafficSim& traffic = *sc->traffic;
    const Intersection& world = *sc->world;
    const std::string sequence_id = data::formatSequenceId(seq);
    char loc[64];
    std::snprintf(loc, sizeof(loc), "synthetic_crossing_%04d", seq);
    const std::string location = loc;
    sequence_ids.push_back(sequence_id);

    // World placement of the local frame.
    const double world_yaw = rng.uniform(-M_PI, M_PI);
    // One draw per statement: the order of argument evaluation is unspecified in C++.
    const double origin_x = rng.uniform(-3000.0, 3000.0);
    const double origin_y = rng.uniform(-3000.0, 3000.0);
    const Eigen::Vector2d world_origin(origin_x, origin_y);
    const Eigen::Isometry3d local_to_world = planarPose(world_origin.x(), world_origin.y(), 0.0, world_yaw);
    Eigen::Isometry2d local_to_world_2d = Eigen::Isometry2d::Identity();
    local_to_world_2d.translate(world_origin);
    local_to_world_2d.rotate(world_yaw);

    // Sensors: roof LiDAR (yaw-only mounting, so that the SPD offset stays planar) and the pole.
    const double lidar_x = rng.uniform(0.2, 0.5);
    const double lidar_yaw = rng.uniform(-0.01, 0.01);
    const Eigen::Isometry3d lidar_to_novatel = planarPose(lidar_x, 0.0, 1.95, lidar_yaw);
    const Eigen::Vector2d pole = world.cornerPole(sc->pole_corner);
    const double pole_yaw = std::atan2(-pole.y(), -pole.x()) + rng.uniform(-0.08, 0.08);
    Eigen::Isometry3d vlidar_local = planarPose(pole.x(), pole.y(), rng.uniform(5.7, 6.3), pole_yaw);
    vlidar_local.rotate(Eigen::AngleAxisd(rng.uniform(-0.006, 0.006), Eigen::Vector3d::UnitY()));
    vlidar_local.rotate(Eigen::AngleAxisd(rng.uniform(-0.006, 0.006), Eigen::Vector3d::UnitX()));
    const Eigen::Isometry3d vlidar_world = local_to_world * vlidar_local;
    // Calibration error of the roadside pose (world frame), corrected by system_error_offset.
    const double error_x = rng.normal(0.0, 0.35);
    const double error_y = rng.normal(0.0, 0.35);
    const Eigen::Vector3d calib_error(error_x, error_y, 0.0);
    Eigen::Isometry3d vlidar_world_written = vlidar_world;
    vlidar_world_written.translation() += calib_error;

    // Clocks: 10 Hz each, the roadside shifted by up to 45 ms, both jittered by up to 3 ms.
    const std::int64_t base_us = kEpochUs + static_cast<std::int64_t>(seq) * 3600000000LL;
    const double inf_offset = rng.integer(-45000, 45000) * 1e-6;
    std::vector<double> veh_t(o.frames);
    std::vector<double> inf_t(o.frames);
    for (int k = 0; k < o.frames; ++k)
    {
      veh_t[k] = kFramePeriod * (k + 1) + rng.integer(-3000, 3000) * 1e-6;
      inf_t[k] = kFramePeriod * (k + 1) + inf_offset + rng.integer(-3000, 3000) * 1e-6;
    }

    // Simulate everything first (the corridor needs the future).
    const double dt = traffic.config().dt;
    const double t_end = kFramePeriod * (o.frames + 1) + kHorizon + 0.2;
    History hist(dt);
    std::vector<double> ego_s;
    hist.record(traffic);
    ego_s.push_back(traffic.agents()[sc->ego].s);
    double ego_min_speed = traffic.agents()[sc->ego].v;
    while (traffic.time() < t_end)
    {
      sc->spawn(rng);
      traffic.step();
      hist.record(traffic);
      ego_s.push_back(traffic.agents()[sc->ego].s);
    }
    auto egoSAt = [&](double t)
    {
      const double u = std::max(0.0, t / dt);
      std::size_t n = std::min(static_cast<std::size_t>(std::floor(u)), ego_s.size() - 2);
      const double a = std::clamp(u - static_cast<double>(n), 0.0, 1.0);
      return ego_s[n] + a * (ego_s[n + 1] - ego_s[n]);
    };
    const std::vector<Agent>& agents = traffic.agents();
    const Agent& ego = agents[sc->ego];

    SequenceStats ss;
    ss.sequence_id = sequence_id;
    ss.scenario = scenarioName(family);
    ss.location = location;
    ss.frames = o.frames;
    for (const auto& a : agents)
    {
      ss.guard_stops += a.guard_stops;
    }
    ss.ego_guard_stops = ego.guard_stops;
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

    writer.beginSequence(sequence_id, location);
    writer.writeMap(world.toHdMap(location, local_to_world_2d));

    // Lines drawn by the cameras: lane boundaries of the arms, crosswalks and stop lines.
    std::vector<Polyline3> lines;
    const CameraRig veh_rig = vehicleCameraRig(o.image_width, o.image_height);
    const CameraRig inf_rig = infrastructureCameraRig(o.image_width, o.image_height);
    if (o.images)
    {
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
    }

    std::vector<SideFrame> veh_frames(o.frames);
    std::vector<SideFrame> inf_frames(o.frames);
    std::vector<Eigen::Isometry3d> veh_lidar_local(o.frames);
    auto trackId = [&](int side, int agent) { return std::to_string(seq * 1000000 + side * 100000 + agent + 1); };
    double veh_labels = 0.0;
    double inf_labels = 0.0;

    for (int k = 0; k < o.frames; ++k)
    {
      // Ego pose at the vehicle time.
      const AgentPose ep = hist.at(ego.id, veh_t[k]);
      ego_min_speed = std::min(ego_min_speed, ep.v);
      const Eigen::Isometry3d novatel_local = planarPose(ep.x, ep.y, 0.0, ep.yaw);
      const Eigen::Isometry3d lidar_local = novatel_local * lidar_to_novatel;
      veh_lidar_local[k] = lidar_local;

      ScanJob vjob;
      ScanJob ijob;
      buildBoxes(agents, hist, veh_t[k], ego.id, world.occluders(), vjob);
      buildBoxes(agents, hist, inf_t[k], -1, world.occluders(), ijob);
      Rng vrng(frameSeed(seq_seed, k, 0));
      Rng irng(frameSeed(seq_seed, k, 1));
      const std::int64_t v_us = base_us + static_cast<std::int64_t>(std::llround(veh_t[k] * 1e6));
      const std::int64_t i_us = base_us + static_cast<std::int64_t>(std::llround(inf_t[k] * 1e6));
      auto scanVehicle = [&]() { vjob.result = veh_lidar.scan(lidar_local, vjob.boxes, vrng, true, v_us * 1e-6); };
      auto scanInfra = [&]() { ijob.result = inf_lidar.scan(vlidar_local, ijob.boxes, irng, false, 0.0); };
      if (o.threads)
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

      // Vehicle frame.
      data::SpdVehicleFrameData vf;
      vf.pointcloud_timestamp_us = v_us;
      vf.cloud = std::move(vjob.result.cloud);
      vf.lidar_to_novatel = lidar_to_novatel;
      vf.novatel_to_world = local_to_world * novatel_local;
      SideFrame& vs = veh_frames[k];
      vs.t = veh_t[k];
      vs.timestamp_us = v_us;
      const Eigen::Isometry3d local_to_lidar = lidar_local.inverse();
      for (std::size_t b = 0; b < vjob.boxes.size(); ++b)
      {
        const int id = vjob.agent_of_box[b];
        if (id < 0)
        {
          continue;
        }
        vs.active.push_back(id);
        vs.returns[id] = vjob.result.returns[b];
        const bool seen = vjob.result.returns[b] >= o.min_points;
        vs.labelled[id] = seen;
        if (seen)
        {
          data::Label l = makeLabel(agents[id], data::transformBox(vjob.boxes[b].box, local_to_lidar), trackId(0, id),
                                    token(seq_seed, static_cast<std::uint64_t>(k) * 2, static_cast<std::uint64_t>(id)));
          l.occluded_state = occludedState(vjob.result.visible_rays[b], vjob.result.potential_rays[b]);
          vf.lidar_labels.push_back(l);
        }
      }
      veh_labels += vf.lidar_labels.size();
      if (o.images)
      {
        vf.camera = renderCamera(veh_rig, lidar_local, vjob.boxes, lines, vf.lidar_labels);
        vf.camera->image_timestamp_us = v_us;
      }
      vs.frame_id = writer.addVehicleFrame(vf);

      // Infrastructure frame.
      data::SpdInfraFrameData inf;
      inf.pointcloud_timestamp_us = i_us;
      inf.cloud = std::move(ijob.result.cloud);
      inf.virtuallidar_to_world = vlidar_world_written;
      inf.camera_ip = "10.0.0." + std::to_string(10 + sc->pole_corner);
      inf.camera_id = "cam_" + std::to_string(sc->pole_corner);
      inf.lidar_id = "lidar_" + std::to_string(sc->pole_corner);
      SideFrame& is = inf_frames[k];
      is.t = inf_t[k];
      is.timestamp_us = i_us;
      const Eigen::Isometry3d local_to_vlidar = vlidar_local.inverse();
      const LidarConfig& ic = inf_lidar.config();
      const Eigen::Matrix3d untilt = Eigen::AngleAxisd(-ic.pitch_down, Eigen::Vector3d::UnitY()).toRotationMatrix();
      for (std::size_t b = 0; b < ijob.boxes.size(); ++b)
      {
        const int id = ijob.agent_of_box[b];
        if (id < 0)
        {
          continue;
        }
        is.active.push_back(id);
        is.returns[id] = ijob.result.returns[b];
        const bool seen = ijob.result.returns[b] >= o.min_points;
        is.labelled[id] = seen;
        if (seen)
        {
          const data::Box3d box = data::transformBox(ijob.boxes[b].box, local_to_vlidar);
          data::Label l =
              makeLabel(agents[id], box, trackId(1, id),
                        token(seq_seed, static_cast<std::uint64_t>(k) * 2 + 1, static_cast<std::uint64_t>(id)));
          l.occluded_state = occludedState(ijob.result.visible_rays[b], ijob.result.potential_rays[b]);
          // Truncated when part of the box lies outside the horizontal field of view.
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
      inf_labels += inf.lidar_labels.size();
      if (o.images)
      {
        inf.camera = renderCamera(inf_rig, vlidar_local, ijob.boxes, lines, inf.lidar_labels);
        inf.camera->image_timestamp_us = i_us;
      }
      is.frame_id = writer.addInfrastructureFrame(inf);
    }

    // Cooperative pairs, corridor and cooperation value.
    double active_sum = 0.0;
    for (int k = 0; k < o.frames; ++k)
    {
      const SideFrame& vs = veh_frames[k];
      int j = 0;
      for (int c = 1; c < o.frames; ++c)
      {
        if (std::llabs(inf_frames[c].timestamp_us - vs.timestamp_us) <
            std::llabs(inf_frames[j].timestamp_us - vs.timestamp_us))
        {
          j = c;
        }
      }
      const SideFrame& is = inf_frames[j];
      const Eigen::Isometry3d lidar_world = local_to_world * veh_lidar_local[k];
      const Eigen::Isometry3d local_to_lidar = veh_lidar_local[k].inverse();
      data::SpdCooperativePairData pair;
      pair.vehicle_frame = vs.frame_id;
      pair.infrastructure_frame = is.frame_id;
      // SPD adds [delta_x, delta_y, 0] to the i2v translation; the written pose is off by
      // calib_error (world), i.e. by R^T calib_error in the vehicle LiDAR frame.
      const Eigen::Vector3d err_vehicle = lidar_world.rotation().transpose() * calib_error;
      pair.system_error_offset.delta_x = -err_vehicle.x();
      pair.system_error_offset.delta_y = -err_vehicle.y();

      const AgentPose ep = hist.at(ego.id, vs.t);
      const double s_now = egoSAt(vs.t);
      const auto corridor = egoCorridor(ego, s_now, egoSAt(vs.t + kHorizon));
      Eigen::Vector2d cmin(1e18, 1e18);
      Eigen::Vector2d cmax(-1e18, -1e18);
      for (const auto& r : corridor)
      {
        cmin = cmin.cwiseMin(r.center);
        cmax = cmax.cwiseMax(r.center);
      }
      FrameTruth ft;
      ft.vehicle_frame = vs.frame_id;
      ft.infrastructure_frame = is.frame_id;
      ft.ego_speed = ep.v;
      ft.ego_world = data::transformBox(agentBox(ego, ep), local_to_world);
      bool any_corridor = false;
      bool key_conflict = false;
      for (int id : vs.active)
      {
        const Agent& a = agents[id];
        const AgentPose p = hist.at(id, vs.t);
        const data::Box3d box_local = agentBox(a, p);
        const bool veh_seen = vs.labelled.at(id);
        const auto inf_it = is.labelled.find(id);
        const bool inf_seen = inf_it != is.labelled.end() && inf_it->second;
        bool in_corridor = false;
        for (double tau = 0.0; tau <= kHorizon + 1e-9 && !in_corridor; tau += 0.5)
        {
          const AgentPose q = hist.at(id, vs.t + tau);
          if (!q.active)
          {
            continue;
          }
          const Rect2 fp{Eigen::Vector2d(q.x, q.y), q.yaw, a.l, a.w};
          if (fp.center.x() < cmin.x() - 15.0 || fp.center.y() < cmin.y() - 15.0 || fp.center.x() > cmax.x() + 15.0 ||
              fp.center.y() > cmax.y() + 15.0)
          {
            continue;
          }
          for (const auto& r : corridor)
          {
            if (rectsOverlap(fp, r))
            {
              in_corridor = true;
              break;
            }
          }
        }
        const int vret = vs.returns.at(id);
        const auto ir = is.returns.find(id);
        const int iret = ir == is.returns.end() ? 0 : ir->second;
        any_corridor = any_corridor || in_corridor;
        if (in_corridor && vret == 0 && inf_seen)
        {
          ft.cooperation = true;
          key_conflict = key_conflict || id == sc->key_agent;
        }
        if (o.keep_truth)
        {
          TruthObject to;
          to.agent = id;
          to.type = objectClassOf(a.kind);
          to.box_world = data::transformBox(box_local, local_to_world);
          to.box_vehicle = data::transformBox(box_local, local_to_lidar);
          to.vehicle_returns = vret;
          to.infra_returns = iret;
          to.in_corridor = in_corridor;
          to.is_key = id == sc->key_agent;
          ft.objects.push_back(to);
        }
        if (!veh_seen && !inf_seen)
        {
          continue;
        }
        data::Label l =
            makeLabel(a, data::transformBox(box_local, local_to_lidar), trackId(2, id),
                      token(seq_seed, 0xC0000000ULL + static_cast<std::uint64_t>(k), static_cast<std::uint64_t>(id)));
        l.has_cooperative = true;
        auto& c = l.cooperative;
        c.from_side = veh_seen && inf_seen ? "coop" : (veh_seen ? "veh" : "inf");
        c.veh_pointcloud_timestamp_us = vs.timestamp_us;
        c.inf_pointcloud_timestamp_us = is.timestamp_us;
        c.veh_frame_id = vs.frame_id;
        c.inf_frame_id = is.frame_id;
        c.veh_track_id = veh_seen ? trackId(0, id) : "-1";
        c.inf_track_id = inf_seen ? trackId(1, id) : "-1";
        c.veh_token =
            veh_seen ? token(seq_seed, static_cast<std::uint64_t>(k) * 2, static_cast<std::uint64_t>(id)) : "-1";
        c.inf_token =
            inf_seen ? token(seq_seed, static_cast<std::uint64_t>(j) * 2 + 1, static_cast<std::uint64_t>(id)) : "-1";
        pair.labels.push_back(l);
      }
      active_sum += vs.active.size();
      ss.cooperation_frames += ft.cooperation ? 1 : 0;
      ss.key_conflict_frames += key_conflict ? 1 : 0;
      ss.corridor_frames += any_corridor ? 1 : 0;
      writer.addCooperativePair(pair);
      if (o.keep_truth)
      {
        ss.truth.push_back(std::move(ft));
      }
    }
    writer.endSequence();
    ss.agents_per_frame = active_sum / o.frames;
    ss.vehicle_labels_per_frame = veh_labels / o.frames;
    ss.infra_labels_per_frame = inf_labels / o.frames;
    ss.ego_min_speed = ego_min_speed;
    agent_sum += active_sum;
    coop_sum += ss.cooperation_frames;
    stats.guard_stops += ss.guard_stops;
    stats.ego_guard_stops += ss.ego_guard_stops;
    stats.per_sequence.push_back(std::move(ss));
  }

  // Devkit-style split, 46 : 21 : 28 like V2X-Seq-SPD, sequences shuffled by the seed.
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
  writer.setSplit(split);
  writer.finish();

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
                  "\"key_conflict_frames\": %d, \"guard_stops\": %d, \"ego_min_speed\": %.2f}",
                  i ? ", " : "", q.sequence_id.c_str(), q.scenario.c_str(), q.frames, q.agents_per_frame,
                  q.vehicle_labels_per_frame, q.infra_labels_per_frame, q.cooperation_frames, q.key_conflict_frames,
                  q.guard_stops, q.ego_min_speed);
    out += buf;
  }
  out += "]}";
  return out;
}

}  // namespace sim
}  // namespace dh_vlm
