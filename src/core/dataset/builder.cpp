// Sample building from an SPD root (builder.h).
#include "dh_vlm/dataset/builder.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/scenario_info.h"
#include "dh_vlm/data/spd_dataset.h"
#include "dh_vlm/perception/agent_query.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <set>
#include <unordered_set>

namespace dh_vlm
{
namespace dataset
{
namespace
{
double seconds(std::int64_t us)
{
  return static_cast<double>(us) * 1e-6;
}

double wrapAngle(double a)
{
  return std::atan2(std::sin(a), std::cos(a));
}

double yawOf(const Eigen::Isometry3d& t)
{
  return std::atan2(t.linear()(1, 0), t.linear()(0, 0));
}

std::uint8_t seenBy(const data::Label& l)
{
  if (!l.has_cooperative)
  {
    return kSeenByVehicle;
  }
  const std::string& s = l.cooperative.from_side;
  if (s == "coop")
  {
    return kSeenByVehicle | kSeenByInfrastructure;
  }
  if (s == "inf")
  {
    return kSeenByInfrastructure;
  }
  return kSeenByVehicle;
}

perception::SidePerceptionConfig withoutMapQueries(perception::SidePerceptionConfig config)
{
  config.map_queries = false;
  return config;
}

// The side's queries from one sweep, labels or perception.
class SideSource
{
public:
  SideSource(const BuildOptions& o, perception::SidePerceptionConfig config)
      : mode_(o.queries),
        labels_(perception::sideSource(config.side), o.vehicle_perception.detector.voxel_size),
        perception_(withoutMapQueries(config)),
        point_stats_(o.label_point_stats)
  {
  }

  bool needsCloud() const
  {
    return mode_ == QueryMode::kPerception || point_stats_;
  }

  // sensor_to_map: the sensor's pose in the map (world) frame, which the front end tracks in.
  std::vector<perception::AgentQuery> update(double stamp, const std::vector<data::Label>& labels,
                                             const data::PointCloud* cloud, const Eigen::Isometry3d& sensor_to_map)
  {
    if (mode_ == QueryMode::kLabels)
    {
      return labels_.update(stamp, labels, point_stats_ ? cloud : nullptr);
    }
    return perception_.process(*cloud, stamp, sensor_to_map, nullptr).agents;
  }

private:
  QueryMode mode_;
  LabelQuerySource labels_;
  perception::SidePerception perception_;
  bool point_stats_;
};

std::vector<std::string> splitSequences(const data::SpdDataset& ds, const std::string& split)
{
  std::vector<std::string> all = ds.sequenceIds();
  if (split == "all")
  {
    return all;
  }
  if (split != "train" && split != "val" && split != "test")
  {
    throw Error("", "split", "expected train, val, test or all, got '" + split + "'");
  }
  const auto s = ds.loadSplit();
  if (!s)
  {
    throw Error(ds.root() + "/" + data::kSpdSplitFileName, "", "missing: needed for the split " + split);
  }
  const data::SpdSplitPart& part = s->cooperative_split;
  const std::vector<std::string>& ids = split == "train" ? part.train : (split == "val" ? part.val : part.test);
  std::vector<std::string> out;
  for (const auto& id : all)
  {
    if (std::find(ids.begin(), ids.end(), id) != ids.end())
    {
      out.push_back(id);
    }
  }
  return out;
}

// Labelled agents of one vehicle frame, in that frame, with world positions for velocities.
struct LabelledFrame
{
  bool present = false;
  std::vector<data::Label> labels;
};

// World BEV centre of every track of a labelled frame.
std::map<std::string, Eigen::Vector2d> worldCentres(const LabelledFrame& f, const Eigen::Isometry3d& lidar_to_world)
{
  std::map<std::string, Eigen::Vector2d> out;
  for (const auto& l : f.labels)
  {
    if (!l.track_id.empty() && l.track_id != "-1")
    {
      out[l.track_id] = (lidar_to_world * l.box.center).head<2>();
    }
  }
  return out;
}

// The vehicle frame nearest to time t within the tolerance, or -1.
int frameNear(const std::vector<data::TimedPose>& poses, double t, double tolerance)
{
  int best = -1;
  double best_d = tolerance;
  for (std::size_t i = 0; i < poses.size(); ++i)
  {
    const double d = std::abs(seconds(poses[i].timestamp_us) - t);
    if (d <= best_d)
    {
      best_d = d;
      best = static_cast<int>(i);
    }
  }
  return best;
}

}  // namespace

const char* queryModeName(QueryMode mode)
{
  return mode == QueryMode::kLabels ? "labels" : "perception";
}

QueryMode parseQueryMode(const std::string& name)
{
  if (name == "labels")
  {
    return QueryMode::kLabels;
  }
  if (name == "perception")
  {
    return QueryMode::kPerception;
  }
  throw Error("", "queries", "expected labels or perception, got '" + name + "'");
}

// ---------------------------------------------------------------- label queries
BoxPointStats boxPointStats(const data::PointCloud& cloud, const data::Box3d& box, double voxel_size)
{
  BoxPointStats st;
  const double c = std::cos(box.yaw);
  const double s = std::sin(box.yaw);
  const double r = 0.5 * std::hypot(box.l, box.w);
  const double bottom = box.center.z() - box.h / 2.0;
  std::unordered_set<std::int64_t> voxels;
  double sum = 0.0, sum2 = 0.0;
  for (const auto& p : cloud.points)
  {
    const double dx = p.x() - box.center.x();
    const double dy = p.y() - box.center.y();
    if (std::abs(dx) > r || std::abs(dy) > r || !p.allFinite())
    {
      continue;
    }
    const double along = c * dx + s * dy;
    const double across = -s * dx + c * dy;
    const double dz = p.z() - box.center.z();
    if (std::abs(along) > box.l / 2.0 || std::abs(across) > box.w / 2.0 || std::abs(dz) > box.h / 2.0)
    {
      continue;
    }
    if (voxel_size > 0.0)
    {
      const auto q = [&](double v) { return static_cast<std::int64_t>(std::floor(v / voxel_size)) & 0x1fffff; };
      const std::int64_t key = (q(p.x()) << 42) | (q(p.y()) << 21) | q(p.z());
      if (!voxels.insert(key).second)
      {
        continue;
      }
    }
    const double h = p.z() - bottom;
    sum += h;
    sum2 += h * h;
    ++st.num_points;
  }
  if (st.num_points > 0)
  {
    st.height_mean = sum / st.num_points;
    st.height_std = std::sqrt(std::max(0.0, sum2 / st.num_points - st.height_mean * st.height_mean));
  }
  return st;
}

LabelQuerySource::LabelQuerySource(perception::QuerySource source, double voxel_size)
    : source_(source), voxel_size_(voxel_size)
{
}

std::vector<perception::AgentQuery> LabelQuerySource::update(double stamp, const std::vector<data::Label>& labels,
                                                             const data::PointCloud* cloud)
{
  if (stamp < last_stamp_)
  {
    tracks_.clear();
  }
  const double previous = last_stamp_;
  last_stamp_ = stamp;
  std::vector<perception::AgentQuery> out;
  std::set<std::string> seen;
  for (const auto& l : labels)
  {
    // A label without a track id gets a history of one sweep.
    const std::string key = l.track_id.empty() || l.track_id == "-1" ? "#" + l.token : l.track_id;
    if (!seen.insert(key).second || !l.box.center.allFinite() || !(l.box.l > 0.0) || !(l.box.w > 0.0) ||
        !(l.box.h > 0.0) || !std::isfinite(l.box.yaw))
    {
      continue;
    }
    perception::Track t;
    auto it = tracks_.find(key);
    // The history continues only from the sweep right before (as a tracker that lost the
    // object would start over after a gap longer than its patience, 1 s).
    const bool continues =
        it != tracks_.end() && stamp - it->second.last_seen <= 1.0 && it->second.last_seen == previous;
    if (it == tracks_.end() || !continues)
    {
      History h;
      h.center = l.box.center;
      h.first_seen = stamp;
      h.last_seen = stamp;
      h.hits = 0;
      h.id = it == tracks_.end() ? next_id_++ : it->second.id;
      it = tracks_.insert_or_assign(key, h).first;
    }
    History& h = it->second;
    const double dt = stamp - h.last_seen;
    if (dt > 1e-6)
    {
      t.velocity = (l.box.center - h.center).head<2>() / dt;
    }
    h.center = l.box.center;
    h.last_seen = stamp;
    ++h.hits;
    t.id = h.id;
    t.confirmed = true;
    t.cls = l.type;
    const int ci = perception::classIndex(l.type);
    if (ci >= 0)
    {
      t.class_probs[ci] = 1.0f;
    }
    t.box = l.box;
    t.score = 1.0;
    t.hits = h.hits;
    t.first_seen = h.first_seen;
    t.last_seen = stamp;
    t.state << l.box.center.x(), l.box.center.y(), t.velocity.x(), t.velocity.y();
    if (cloud)
    {
      const BoxPointStats st = boxPointStats(*cloud, l.box, voxel_size_);
      t.num_points = st.num_points;
      t.height_mean = st.height_mean;
      t.height_std = st.height_std;
    }
    out.push_back(perception::makeAgentQuery(t, source_, true));
  }
  return out;
}

// ---------------------------------------------------------------- ego state
EgoState egoStateAt(const std::vector<data::TimedPose>& poses, std::size_t k)
{
  // Backward differences only: the state must be what the vehicle knows at k, as the live
  // pipeline computes it (side_perception.cpp, cooperative/ego_state.cpp). A central difference
  // reads pose k + 1, i.e. 0.1 s of the very future being planned.
  EgoState e;
  if (k == 0 || k >= poses.size())
  {
    return e;
  }
  // Velocity over ground from pose j - 1 to j, in the vehicle_lidar axes at j, and the time
  // between the two; nullopt if the stamps do not increase.
  struct Step
  {
    Eigen::Vector2d velocity;
    double dt;
  };
  const auto stepTo = [&poses](std::size_t j) -> std::optional<Step>
  {
    const double dt = seconds(poses[j].timestamp_us - poses[j - 1].timestamp_us);
    if (!(dt > 0.0))
    {
      return std::nullopt;
    }
    const Eigen::Vector3d dp = poses[j].lidar_to_world.translation() - poses[j - 1].lidar_to_world.translation();
    return Step{(poses[j].lidar_to_world.linear().transpose() * (dp / dt)).head<2>(), dt};
  };
  const std::optional<Step> step = stepTo(k);
  if (!step)
  {
    return e;
  }
  e.velocity = step->velocity;
  e.speed = step->velocity.norm();
  e.yaw_rate = wrapAngle(yawOf(poses[k].lidar_to_world) - yawOf(poses[k - 1].lidar_to_world)) / step->dt;
  // Speed change from the previous step's backward speed (0 until two steps exist).
  if (k >= 2)
  {
    if (const std::optional<Step> prev = stepTo(k - 1))
    {
      e.acceleration = (e.speed - prev->velocity.norm()) / step->dt;
    }
  }
  return e;
}

// ---------------------------------------------------------------- the builder
BuildSummary buildDataset(const BuildOptions& o, const BuildProgress& progress)
{
  const auto t0 = std::chrono::steady_clock::now();
  if (o.out_dir.empty())
  {
    throw Error("", "output folder", "required");
  }
  const data::SpdDataset ds(o.root);
  const std::vector<std::string> seq_ids = splitSequences(ds, o.split);
  const std::optional<data::ScenarioInfo> scenarios = data::readScenarioInfo(o.root);

  DatasetHeader header;
  header.source_root = o.root;
  header.split = o.split;
  header.queries = queryModeName(o.queries);
  header.occupancy = o.occupancy;
  SampleWriter writer(o.out_dir, header);
  fusion::QueryFusion fuser(o.fusion);
  BuildSummary sum;

  std::size_t total_sweeps = 0;
  for (const auto& id : seq_ids)
  {
    const auto& s = ds.sequence(id);
    total_sweeps += s.vehicle_frames.size() + s.infrastructure_frames.size();
  }
  std::size_t done_sweeps = 0;
  std::set<std::string> maps_written;
  const bool mode_perception = o.queries == QueryMode::kPerception;

  for (const auto& seq_id : seq_ids)
  {
    const data::SpdSequence& seq = ds.sequence(seq_id);
    SequenceInfo info;
    info.sequence_id = seq_id;
    info.location = seq.intersection_loc;
    if (scenarios)
    {
      const auto it = scenarios->find(seq_id);
      if (it != scenarios->end())
      {
        info.scenario = it->second.scenario;
        info.control = it->second.control;
        info.lanes = it->second.lanes;
      }
    }
    std::vector<const data::SpdInfraFrame*> inf_frames;
    for (std::size_t idx : seq.infrastructure_frames)
    {
      inf_frames.push_back(&ds.infrastructureFrames()[idx]);
      info.infrastructure_frames.push_back(
          {inf_frames.back()->frame_id, seconds(inf_frames.back()->pointcloud_timestamp_us)});
    }
    writer.beginSequence(info);
    std::optional<data::HdMap> map;
    if (ds.hasMap(seq.intersection_loc))
    {
      map = ds.loadMap(seq.intersection_loc);
      if (maps_written.insert(seq.intersection_loc).second)
      {
        writer.writeMap(*map);
      }
    }

    const std::vector<data::TimedPose> poses = ds.vehiclePoses(seq_id);
    const std::vector<data::EgoFuture> futures = ds.egoFutures(seq_id, o.future);
    std::vector<const data::SpdVehicleFrame*> veh_frames;
    std::vector<LabelledFrame> coop(seq.vehicle_frames.size());
    std::vector<std::map<std::string, Eigen::Vector2d>> coop_world(seq.vehicle_frames.size());
    for (std::size_t k = 0; k < seq.vehicle_frames.size(); ++k)
    {
      veh_frames.push_back(&ds.vehicleFrames()[seq.vehicle_frames[k]]);
      if (const data::SpdCooperativePair* pair = ds.pairOfVehicleFrame(veh_frames[k]->frame_id))
      {
        coop[k].present = true;
        coop[k].labels = ds.loadCooperativeLabels(*pair);
        coop_world[k] = worldCentres(coop[k], poses[k].lidar_to_world);
      }
    }

    SideSource veh_source(o, o.vehicle_perception);
    SideSource inf_source(o, o.infrastructure_perception);
    fusion::SideQueries inf_side;
    int inf_index = -1;
    std::size_t next_inf = 0;
    int seq_samples = 0;

    for (std::size_t k = 0; k < veh_frames.size(); ++k)
    {
      const data::SpdVehicleFrame& vf = *veh_frames[k];
      const double t_veh = seconds(vf.pointcloud_timestamp_us);
      const Eigen::Isometry3d& lidar_to_world = poses[k].lidar_to_world;
      const data::SpdCooperativePair* pair = ds.pairOfVehicleFrame(vf.frame_id);
      // Every infrastructure sweep up to the vehicle's runs through its side in time order.
      while (next_inf < inf_frames.size() &&
             inf_frames[next_inf]->pointcloud_timestamp_us <= vf.pointcloud_timestamp_us)
      {
        const data::SpdInfraFrame& inf = *inf_frames[next_inf];
        std::optional<data::PointCloud> cloud;
        if (inf_source.needsCloud())
        {
          cloud = ds.loadInfrastructureCloud(inf);
        }
        inf_side.stamp = seconds(inf.pointcloud_timestamp_us);
        // The roadside stands still: its calibrated pose is the frame its tracks live in.
        const Eigen::Isometry3d inf_pose =
            mode_perception ? data::orthonormalized(ds.loadInfrastructureCalib(inf).virtuallidar_to_world)
                            : Eigen::Isometry3d::Identity();
        inf_side.agents = inf_source.update(inf_side.stamp, ds.loadInfrastructureLidarLabels(inf),
                                            cloud ? &*cloud : nullptr, inf_pose);
        inf_index = static_cast<int>(next_inf);
        ++next_inf;
        ++done_sweeps;
      }
      fusion::SideQueries veh_side;
      veh_side.stamp = t_veh;
      {
        std::optional<data::PointCloud> cloud;
        if (veh_source.needsCloud())
        {
          cloud = ds.loadVehicleCloud(vf);
        }
        veh_side.agents =
            veh_source.update(t_veh, ds.loadVehicleLidarLabels(vf), cloud ? &*cloud : nullptr, lidar_to_world);
      }
      ++done_sweeps;
      ++sum.vehicle_frames;
      if (!pair)
      {
        ++sum.frames_without_pair;
      }
      if (!pair)
      {
        if (progress)
          progress(done_sweeps, total_sweeps);
        continue;
      }

      Sample s;
      s.sequence_id = seq_id;
      s.location = seq.intersection_loc;
      s.scenario = info.scenario;
      s.vehicle_frame = vf.frame_id;
      s.pair_infrastructure_frame = pair->infrastructure_frame;
      s.vehicle_frame_index = static_cast<int>(k);
      s.infrastructure_frame_index = inf_index;
      s.vehicle_stamp = t_veh;
      s.vehicle_lidar_to_world = lidar_to_world;
      data::SpdCooperativePair used = *pair;
      if (inf_index >= 0)
      {
        used.infrastructure_frame = inf_frames[inf_index]->frame_id;
        s.infrastructure_frame = used.infrastructure_frame;
        s.infrastructure_stamp = inf_side.stamp;
      }
      s.infrastructure_to_vehicle = ds.infraToVehicleLidar(used);
      s.ego = egoStateAt(poses, k);
      s.future = futures[k];

      // Lanes of each side from the map, in its sensor frame.
      s.vehicle = veh_side;
      if (inf_index >= 0)
      {
        s.infrastructure = inf_side;
      }
      if (map)
      {
        perception::LaneQueryConfig lc = o.lanes;
        lc.sensor_height = o.vehicle_sensor_height;
        s.vehicle.lanes = perception::makeLaneQueries(*map, lidar_to_world, lc);
        if (inf_index >= 0)
        {
          const data::InfraCalib ic = ds.loadInfrastructureCalib(*inf_frames[inf_index]);
          // The roadside pose that, chained with the ego pose, gives the corrected i2v transform.
          const Eigen::Isometry3d inf_to_world = data::correctedInfraLidarToWorld(
              ic.virtuallidar_to_world, lidar_to_world, pair->system_error_offset, data::OffsetConvention::kSpd);
          lc.sensor_height = o.infrastructure_sensor_height;
          s.infrastructure.lanes = perception::makeLaneQueries(*map, inf_to_world, lc);
        }
      }

      fusion::FusionInput fin;
      fin.vehicle = s.vehicle;
      fin.infrastructure = s.infrastructure;
      if (inf_index < 0)
      {
        fin.infrastructure.stamp = t_veh;
      }
      fin.infrastructure_to_vehicle = s.infrastructure_to_vehicle;
      fin.transform_stamp = t_veh;
      fin.fusion_time = t_veh;
      fin.ego_velocity = Eigen::Vector3d(s.ego.velocity.x(), s.ego.velocity.y(), 0.0);
      s.fused = fuser.fuse(fin);
      s.fused.counters = fusion::FusionCounters();

      // Labelled agents now, their over-ground velocities from the neighbouring labelled frames.
      const Eigen::Matrix2d world_to_lidar = lidar_to_world.linear().topLeftCorner<2, 2>().transpose();
      auto velocityWorld = [&](std::size_t frame, const std::string& track) -> Eigen::Vector2d
      {
        const auto& here = coop_world[frame];
        const auto it = here.find(track);
        if (it == here.end())
        {
          return Eigen::Vector2d::Zero();
        }
        const double t_here = seconds(poses[frame].timestamp_us);
        std::optional<Eigen::Vector2d> before, after;
        double t_before = 0.0, t_after = 0.0;
        if (frame > 0 && coop_world[frame - 1].count(track))
        {
          before = coop_world[frame - 1].at(track);
          t_before = seconds(poses[frame - 1].timestamp_us);
        }
        if (frame + 1 < coop_world.size() && coop_world[frame + 1].count(track))
        {
          after = coop_world[frame + 1].at(track);
          t_after = seconds(poses[frame + 1].timestamp_us);
        }
        Eigen::Vector2d v = Eigen::Vector2d::Zero();
        if (before && after && t_after > t_before)
          v = (*after - *before) / (t_after - t_before);
        else if (after && t_after > t_here)
          v = (*after - it->second) / (t_after - t_here);
        else if (before && t_here > t_before)
          v = (it->second - *before) / (t_here - t_before);
        return v;
      };
      for (const auto& l : coop[k].labels)
      {
        GtAgent a;
        a.track_id = l.track_id;
        a.type = l.type;
        a.box = l.box;
        a.velocity = world_to_lidar * velocityWorld(k, l.track_id);
        a.seen_by = seenBy(l);
        s.agents.push_back(a);
      }
      // The labelled agents at the planning label's future times, in this frame.
      const Eigen::Isometry3d world_to_lidar_now = lidar_to_world.inverse();
      for (int step = 1; step <= kFutureSteps; ++step)
      {
        FutureAgents& fa = s.future_agents[step - 1];
        const int m = frameNear(poses, t_veh + step * kStepSeconds, o.future.tolerance_s);
        if (m < 0 || m <= static_cast<int>(k) || !coop[m].present)
        {
          continue;
        }
        fa.valid = 1;
        const Eigen::Isometry3d m_to_now = world_to_lidar_now * poses[m].lidar_to_world;
        for (const auto& l : coop[m].labels)
        {
          GtAgent a;
          a.track_id = l.track_id;
          a.type = l.type;
          a.box = data::transformBox(l.box, m_to_now);
          a.velocity = world_to_lidar * velocityWorld(m, l.track_id);
          a.seen_by = seenBy(l);
          fa.agents.push_back(a);
        }
      }
      s.occupancy = rasterizeOccupancy(s.agents, o.occupancy);

      writer.add(s);
      ++seq_samples;
      ++sum.samples;
      sum.samples_without_infra += inf_index < 0 ? 1 : 0;
      sum.samples_full_future += s.future.numValid() == kFutureSteps ? 1 : 0;
      sum.vehicle_agents += s.vehicle.agents.size();
      sum.infrastructure_agents += s.infrastructure.agents.size();
      sum.fused_agents += s.fused.agents.size();
      sum.gt_agents += s.agents.size();
      for (const auto& a : s.agents)
      {
        sum.hidden_agents += a.seen_by == kSeenByInfrastructure ? 1 : 0;
      }
      sum.occupied_cells += s.occupancy.occupiedCount();
      ++sum.per_scenario[info.scenario];
      if (progress)
        progress(done_sweeps, total_sweeps);
      if (o.max_samples_per_sequence > 0 && seq_samples >= o.max_samples_per_sequence)
      {
        done_sweeps += veh_frames.size() - k - 1;
        break;
      }
    }
    // Infrastructure sweeps after the last vehicle sweep count as done.
    done_sweeps += inf_frames.size() - next_inf;
    ++sum.sequences;
  }
  writer.finish();
  if (sum.samples > 0)
  {
    const double n = static_cast<double>(sum.samples);
    sum.vehicle_agents /= n;
    sum.infrastructure_agents /= n;
    sum.fused_agents /= n;
    sum.gt_agents /= n;
    sum.hidden_agents /= n;
    sum.occupied_cells /= n;
  }
  sum.fusion = fuser.counters();
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (progress)
    progress(total_sweeps, total_sweeps);
  return sum;
}

}  // namespace dataset
}  // namespace dh_vlm
