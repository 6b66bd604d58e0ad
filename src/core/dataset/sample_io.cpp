// Sample set folders (sample_io.h): the binary record of a sample and the JSON header.
#include "dh_vlm/dataset/sample_io.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/hd_map.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>

namespace dh_vlm
{
namespace dataset
{
namespace
{
using Json = nlohmann::json;
constexpr char kMagic[8] = {'D', 'H', 'V', 'L', 'M', 'S', 'M', 'P'};
constexpr const char* kHeaderFormat = "dh_vlm_samples";

// ---------------------------------------------------------------- little-endian encoding
// The build targets little-endian hosts (x86-64, aarch64), so values are copied as they lie in memory.
class Out
{
public:
  std::vector<std::uint8_t> bytes;

  template <typename T>
  void raw(T v)
  {
    const auto* p = reinterpret_cast<const std::uint8_t*>(&v);
    bytes.insert(bytes.end(), p, p + sizeof(T));
  }
  void u8(std::uint8_t v)
  {
    raw(v);
  }
  void u32(std::uint32_t v)
  {
    raw(v);
  }
  void i32(std::int32_t v)
  {
    raw(v);
  }
  void f32(float v)
  {
    raw(v);
  }
  void f64(double v)
  {
    raw(v);
  }
  void str(const std::string& s)
  {
    u32(static_cast<std::uint32_t>(s.size()));
    bytes.insert(bytes.end(), s.begin(), s.end());
  }
  void iso(const Eigen::Isometry3d& t)
  {
    const Eigen::Matrix4d m = t.matrix();
    for (int i = 0; i < 16; ++i)
    {
      f64(m.data()[i]);
    }
  }
  void floats(const std::vector<float>& v)
  {
    u32(static_cast<std::uint32_t>(v.size()));
    for (float x : v)
    {
      f32(x);
    }
  }
};

class In
{
public:
  In(const std::vector<std::uint8_t>& b, const std::string& file, std::size_t index)
      : bytes_(b), file_(file), index_(index)
  {
  }

  template <typename T>
  T raw(const char* field)
  {
    need(sizeof(T), field);
    T v;
    std::memcpy(&v, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  std::uint8_t u8(const char* f)
  {
    return raw<std::uint8_t>(f);
  }
  std::uint32_t u32(const char* f)
  {
    return raw<std::uint32_t>(f);
  }
  std::int32_t i32(const char* f)
  {
    return raw<std::int32_t>(f);
  }
  float f32(const char* f)
  {
    return raw<float>(f);
  }
  double f64(const char* f)
  {
    return raw<double>(f);
  }
  // A count of elements of at least min_size bytes each: refused when the record cannot hold them.
  std::uint32_t count(const char* f, std::size_t min_size)
  {
    const std::uint32_t n = u32(f);
    if (static_cast<std::uint64_t>(n) * min_size > bytes_.size() - pos_)
    {
      fail(f, "count " + std::to_string(n) + " exceeds the record");
    }
    return n;
  }
  std::string str(const char* f)
  {
    const std::uint32_t n = count(f, 1);
    std::string s(reinterpret_cast<const char*>(bytes_.data() + pos_), n);
    pos_ += n;
    return s;
  }
  Eigen::Isometry3d iso(const char* f)
  {
    Eigen::Matrix4d m;
    for (int i = 0; i < 16; ++i)
    {
      m.data()[i] = f64(f);
    }
    Eigen::Isometry3d t;
    t.matrix() = m;
    return t;
  }
  std::vector<float> floats(const char* f)
  {
    const std::uint32_t n = count(f, 4);
    std::vector<float> v(n);
    for (auto& x : v)
    {
      x = f32(f);
    }
    return v;
  }
  void done()
  {
    if (pos_ != bytes_.size())
    {
      fail("", std::to_string(bytes_.size() - pos_) + " bytes left after the last field");
    }
  }
  [[noreturn]] void fail(const std::string& field, const std::string& message) const
  {
    throw Error(file_, "sample[" + std::to_string(index_) + "]" + (field.empty() ? "" : "." + field), message);
  }

private:
  void need(std::size_t n, const char* field) const
  {
    if (bytes_.size() - pos_ < n)
    {
      fail(field, "record truncated");
    }
  }
  const std::vector<std::uint8_t>& bytes_;
  std::string file_;
  std::size_t index_;
  std::size_t pos_ = 0;
};

// ---------------------------------------------------------------- fields
void putAgent(Out& o, const perception::AgentQuery& a)
{
  o.i32(a.track_id);
  o.u8(static_cast<std::uint8_t>(a.source));
  o.str(a.category);
  o.f32(a.score);
  for (int i = 0; i < 3; ++i)
    o.f64(a.center[i]);
  o.f32(a.length);
  o.f32(a.width);
  o.f32(a.height);
  o.f32(a.yaw);
  for (int i = 0; i < 3; ++i)
    o.f64(a.velocity[i]);
  o.floats(a.feature);
}

perception::AgentQuery getAgent(In& in)
{
  perception::AgentQuery a;
  a.track_id = in.i32("agent.track_id");
  const std::uint8_t source = in.u8("agent.source");
  if (source > 2)
  {
    in.fail("agent.source", "expected 0..2, got " + std::to_string(source));
  }
  a.source = static_cast<perception::QuerySource>(source);
  a.category = in.str("agent.category");
  a.score = in.f32("agent.score");
  for (int i = 0; i < 3; ++i)
    a.center[i] = in.f64("agent.center");
  a.length = in.f32("agent.length");
  a.width = in.f32("agent.width");
  a.height = in.f32("agent.height");
  a.yaw = in.f32("agent.yaw");
  for (int i = 0; i < 3; ++i)
    a.velocity[i] = in.f64("agent.velocity");
  a.feature = in.floats("agent.feature");
  return a;
}

void putLane(Out& o, const perception::LaneQuery& l)
{
  o.str(l.lane_id);
  o.str(l.lane_type);
  o.str(l.turn_direction);
  o.u8(l.is_intersection ? 1 : 0);
  o.u8(l.has_traffic_control ? 1 : 0);
  o.u32(static_cast<std::uint32_t>(l.centerline.size()));
  for (const auto& p : l.centerline)
    for (int i = 0; i < 3; ++i)
      o.f64(p[i]);
  o.f64(l.length);
  o.f64(l.distance);
  o.floats(l.feature);
}

perception::LaneQuery getLane(In& in)
{
  perception::LaneQuery l;
  l.lane_id = in.str("lane.lane_id");
  l.lane_type = in.str("lane.lane_type");
  l.turn_direction = in.str("lane.turn_direction");
  l.is_intersection = in.u8("lane.is_intersection") != 0;
  l.has_traffic_control = in.u8("lane.has_traffic_control") != 0;
  const std::uint32_t n = in.count("lane.centerline", 24);
  l.centerline.resize(n);
  for (auto& p : l.centerline)
    for (int i = 0; i < 3; ++i)
      p[i] = in.f64("lane.centerline");
  l.length = in.f64("lane.length");
  l.distance = in.f64("lane.distance");
  l.feature = in.floats("lane.feature");
  return l;
}

void putAgents(Out& o, const std::vector<perception::AgentQuery>& v)
{
  o.u32(static_cast<std::uint32_t>(v.size()));
  for (const auto& a : v)
    putAgent(o, a);
}
std::vector<perception::AgentQuery> getAgents(In& in)
{
  std::vector<perception::AgentQuery> v(in.count("agents", 40));
  for (auto& a : v)
    a = getAgent(in);
  return v;
}
void putLanes(Out& o, const std::vector<perception::LaneQuery>& v)
{
  o.u32(static_cast<std::uint32_t>(v.size()));
  for (const auto& l : v)
    putLane(o, l);
}
std::vector<perception::LaneQuery> getLanes(In& in)
{
  std::vector<perception::LaneQuery> v(in.count("lanes", 30));
  for (auto& l : v)
    l = getLane(in);
  return v;
}

void putSide(Out& o, const fusion::SideQueries& s)
{
  o.f64(s.stamp);
  putAgents(o, s.agents);
  putLanes(o, s.lanes);
}
fusion::SideQueries getSide(In& in)
{
  fusion::SideQueries s;
  s.stamp = in.f64("side.stamp");
  s.agents = getAgents(in);
  s.lanes = getLanes(in);
  return s;
}

void putGt(Out& o, const GtAgent& a)
{
  o.str(a.track_id);
  o.u8(static_cast<std::uint8_t>(a.type));
  o.f64(a.box.center.x());
  o.f64(a.box.center.y());
  o.f64(a.box.center.z());
  o.f64(a.box.l);
  o.f64(a.box.w);
  o.f64(a.box.h);
  o.f64(a.box.yaw);
  o.f64(a.velocity.x());
  o.f64(a.velocity.y());
  o.u8(a.seen_by);
}
GtAgent getGt(In& in)
{
  GtAgent a;
  a.track_id = in.str("gt_agent.track_id");
  const std::uint8_t type = in.u8("gt_agent.type");
  if (type > static_cast<std::uint8_t>(data::ObjectClass::kUnknown))
  {
    in.fail("gt_agent.type", "unknown class index " + std::to_string(type));
  }
  a.type = static_cast<data::ObjectClass>(type);
  a.box.center.x() = in.f64("gt_agent.box");
  a.box.center.y() = in.f64("gt_agent.box");
  a.box.center.z() = in.f64("gt_agent.box");
  a.box.l = in.f64("gt_agent.box");
  a.box.w = in.f64("gt_agent.box");
  a.box.h = in.f64("gt_agent.box");
  a.box.yaw = in.f64("gt_agent.box");
  a.velocity.x() = in.f64("gt_agent.velocity");
  a.velocity.y() = in.f64("gt_agent.velocity");
  a.seen_by = in.u8("gt_agent.seen_by");
  return a;
}
void putGts(Out& o, const std::vector<GtAgent>& v)
{
  o.u32(static_cast<std::uint32_t>(v.size()));
  for (const auto& a : v)
    putGt(o, a);
}
std::vector<GtAgent> getGts(In& in)
{
  std::vector<GtAgent> v(in.count("gt_agents", 78));
  for (auto& a : v)
    a = getGt(in);
  return v;
}

Json gridJson(const BevGridConfig& g)
{
  return {
      {"x_min", g.x_min}, {"y_min", g.y_min}, {"resolution", g.resolution}, {"width", g.width}, {"height", g.height}};
}

template <typename T>
T field(const Json& j, const char* key, const std::string& file, const std::string& parent)
{
  const std::string name = parent.empty() ? key : parent + "." + key;
  if (!j.is_object() || !j.contains(key))
  {
    throw Error(file, name, "missing");
  }
  try
  {
    return j.at(key).get<T>();
  }
  catch (const Json::exception& e)
  {
    throw Error(file, name, std::string("wrong type: ") + e.what());
  }
}

}  // namespace

// ---------------------------------------------------------------- records
std::vector<std::uint8_t> encodeSample(const Sample& s)
{
  Out o;
  o.str(s.sequence_id);
  o.str(s.location);
  o.str(s.scenario);
  o.str(s.vehicle_frame);
  o.str(s.infrastructure_frame);
  o.str(s.pair_infrastructure_frame);
  o.i32(s.vehicle_frame_index);
  o.i32(s.infrastructure_frame_index);
  o.f64(s.vehicle_stamp);
  o.f64(s.infrastructure_stamp);
  o.iso(s.vehicle_lidar_to_world);
  o.iso(s.infrastructure_to_vehicle);
  putSide(o, s.vehicle);
  putSide(o, s.infrastructure);
  o.f64(s.fused.frame_stamp);
  o.f64(s.fused.time);
  putAgents(o, s.fused.agents);
  putLanes(o, s.fused.lanes);
  o.f64(s.ego.speed);
  o.f64(s.ego.acceleration);
  o.f64(s.ego.yaw_rate);
  o.f64(s.ego.velocity.x());
  o.f64(s.ego.velocity.y());
  const std::size_t n = s.future.xy.size();
  if (s.future.yaw.size() != n || s.future.valid.size() != n)
  {
    throw Error("", "future", "xy, yaw and valid differ in length");
  }
  o.u32(static_cast<std::uint32_t>(n));
  for (std::size_t k = 0; k < n; ++k)
  {
    o.f64(s.future.xy[k].x());
    o.f64(s.future.xy[k].y());
    o.f64(s.future.yaw[k]);
    o.u8(s.future.valid[k]);
  }
  o.u8(static_cast<std::uint8_t>(s.future.command));
  putGts(o, s.agents);
  for (const auto& step : s.future_agents)
  {
    o.u8(step.valid);
    putGts(o, step.agents);
  }
  const BevGridConfig& g = s.occupancy.config;
  if (s.occupancy.cells.size() != static_cast<std::size_t>(g.width) * g.height)
  {
    throw Error("", "occupancy", "cells do not match width x height");
  }
  o.i32(g.width);
  o.i32(g.height);
  o.f64(g.x_min);
  o.f64(g.y_min);
  o.f64(g.resolution);
  std::vector<std::uint8_t> packed((s.occupancy.cells.size() + 7) / 8, 0);
  for (std::size_t i = 0; i < s.occupancy.cells.size(); ++i)
  {
    if (s.occupancy.cells[i])
    {
      packed[i / 8] |= static_cast<std::uint8_t>(1u << (i % 8));
    }
  }
  o.bytes.insert(o.bytes.end(), packed.begin(), packed.end());
  return std::move(o.bytes);
}

Sample decodeSample(const std::vector<std::uint8_t>& bytes, const std::string& file, std::size_t index)
{
  In in(bytes, file, index);
  Sample s;
  s.sequence_id = in.str("sequence_id");
  s.location = in.str("location");
  s.scenario = in.str("scenario");
  s.vehicle_frame = in.str("vehicle_frame");
  s.infrastructure_frame = in.str("infrastructure_frame");
  s.pair_infrastructure_frame = in.str("pair_infrastructure_frame");
  s.vehicle_frame_index = in.i32("vehicle_frame_index");
  s.infrastructure_frame_index = in.i32("infrastructure_frame_index");
  s.vehicle_stamp = in.f64("vehicle_stamp");
  s.infrastructure_stamp = in.f64("infrastructure_stamp");
  s.vehicle_lidar_to_world = in.iso("vehicle_lidar_to_world");
  s.infrastructure_to_vehicle = in.iso("infrastructure_to_vehicle");
  s.vehicle = getSide(in);
  s.infrastructure = getSide(in);
  s.fused.frame_stamp = in.f64("fused.frame_stamp");
  s.fused.time = in.f64("fused.time");
  s.fused.agents = getAgents(in);
  s.fused.lanes = getLanes(in);
  s.ego.speed = in.f64("ego.speed");
  s.ego.acceleration = in.f64("ego.acceleration");
  s.ego.yaw_rate = in.f64("ego.yaw_rate");
  s.ego.velocity.x() = in.f64("ego.velocity");
  s.ego.velocity.y() = in.f64("ego.velocity");
  const std::uint32_t n = in.count("future", 25);
  s.future.xy.resize(n);
  s.future.yaw.resize(n);
  s.future.valid.resize(n);
  for (std::uint32_t k = 0; k < n; ++k)
  {
    s.future.xy[k].x() = in.f64("future.xy");
    s.future.xy[k].y() = in.f64("future.xy");
    s.future.yaw[k] = in.f64("future.yaw");
    s.future.valid[k] = in.u8("future.valid");
  }
  const std::uint8_t command = in.u8("future.command");
  if (command > 2)
  {
    in.fail("future.command", "expected 0..2, got " + std::to_string(command));
  }
  s.future.command = static_cast<data::DrivingCommand>(command);
  s.agents = getGts(in);
  for (auto& step : s.future_agents)
  {
    step.valid = in.u8("future_agents.valid");
    step.agents = getGts(in);
  }
  BevGridConfig& g = s.occupancy.config;
  g.width = in.i32("occupancy.width");
  g.height = in.i32("occupancy.height");
  g.x_min = in.f64("occupancy.x_min");
  g.y_min = in.f64("occupancy.y_min");
  g.resolution = in.f64("occupancy.resolution");
  if (g.width < 0 || g.height < 0 || static_cast<std::int64_t>(g.width) * g.height > (1 << 26))
  {
    in.fail("occupancy", "bad grid size " + std::to_string(g.width) + " x " + std::to_string(g.height));
  }
  const std::size_t cells = static_cast<std::size_t>(g.width) * g.height;
  s.occupancy.cells.assign(cells, 0);
  std::vector<std::uint8_t> packed((cells + 7) / 8);
  for (auto& b : packed)
  {
    b = in.u8("occupancy.cells");
  }
  for (std::size_t i = 0; i < cells; ++i)
  {
    s.occupancy.cells[i] = (packed[i / 8] >> (i % 8)) & 1u;
  }
  in.done();
  return s;
}

// ---------------------------------------------------------------- writer
SampleWriter::SampleWriter(const std::string& dir, const DatasetHeader& header) : dir_(dir), header_(header)
{
  header_.sequences.clear();
  header_.num_samples = 0;
  std::error_code ec;
  std::filesystem::create_directories(dir_ + "/samples", ec);
  std::filesystem::create_directories(dir_ + "/maps", ec);
  if (ec)
  {
    throw Error(dir_, "", "cannot create the output folder: " + ec.message());
  }
}

SampleWriter::~SampleWriter()
{
  if (open_)
  {
    out_.close();
  }
}

void SampleWriter::beginSequence(const SequenceInfo& info)
{
  closeSequence();
  header_.sequences.push_back(info);
  header_.sequences.back().num_samples = 0;
  file_ = dir_ + "/samples/" + info.sequence_id + ".bin";
  out_.open(file_, std::ios::binary | std::ios::trunc);
  if (!out_)
  {
    throw Error(file_, "", "cannot write");
  }
  out_.write(kMagic, 8);
  const std::uint32_t version = kSampleFormatVersion;
  const std::uint32_t zero = 0;
  out_.write(reinterpret_cast<const char*>(&version), 4);
  out_.write(reinterpret_cast<const char*>(&zero), 4);  // count, patched on close
  count_ = 0;
  open_ = true;
}

void SampleWriter::add(const Sample& sample)
{
  if (!open_)
  {
    throw Error(dir_, "", "add() before beginSequence()");
  }
  const std::vector<std::uint8_t> rec = encodeSample(sample);
  const std::uint32_t len = static_cast<std::uint32_t>(rec.size());
  out_.write(reinterpret_cast<const char*>(&len), 4);
  out_.write(reinterpret_cast<const char*>(rec.data()), static_cast<std::streamsize>(rec.size()));
  if (!out_)
  {
    throw Error(file_, "", "write failed");
  }
  ++count_;
  ++header_.sequences.back().num_samples;
  ++header_.num_samples;
}

void SampleWriter::writeMap(const data::HdMap& map)
{
  data::writeHdMap(dir_ + "/maps/" + map.location + ".json", map);
}

void SampleWriter::closeSequence()
{
  if (!open_)
  {
    return;
  }
  out_.seekp(12);
  out_.write(reinterpret_cast<const char*>(&count_), 4);
  out_.close();
  if (!out_)
  {
    throw Error(file_, "", "write failed");
  }
  open_ = false;
}

void SampleWriter::finish()
{
  if (finished_)
  {
    return;
  }
  closeSequence();
  Json j;
  j["format"] = kHeaderFormat;
  j["version"] = kSampleFormatVersion;
  j["source_root"] = header_.source_root;
  j["split"] = header_.split;
  j["queries"] = header_.queries;
  j["future"] = {{"steps", kFutureSteps}, {"step_s", kStepSeconds}};
  j["occupancy"] = gridJson(header_.occupancy);
  j["feature_dims"] = {{"agent", perception::kAgentFeatureDim},
                       {"lane", perception::kLaneFeatureDim},
                       {"fused_agent", fusion::kFusedFeatureDim}};
  Json seqs = Json::array();
  for (const auto& s : header_.sequences)
  {
    Json inf = Json::array();
    for (const auto& f : s.infrastructure_frames)
    {
      inf.push_back({f.frame_id, f.stamp});
    }
    seqs.push_back({{"sequence_id", s.sequence_id},
                    {"location", s.location},
                    {"scenario", s.scenario},
                    {"control", s.control},
                    {"lanes", s.lanes},
                    {"file", "samples/" + s.sequence_id + ".bin"},
                    {"num_samples", s.num_samples},
                    {"infrastructure_frames", inf}});
  }
  j["sequences"] = seqs;
  j["num_samples"] = header_.num_samples;
  const std::string path = dir_ + "/dataset.json";
  std::ofstream f(path);
  f << j.dump(1) << "\n";
  if (!f)
  {
    throw Error(path, "", "write failed");
  }
  finished_ = true;
}

// ---------------------------------------------------------------- reader
SampleSet::SampleSet(const std::string& dir) : dir_(dir)
{
  const std::string path = dir_ + "/dataset.json";
  std::ifstream f(path);
  if (!f)
  {
    throw Error(path, "", "missing (not a sample set folder written by build_dataset)");
  }
  Json j;
  try
  {
    j = Json::parse(f);
  }
  catch (const Json::exception& e)
  {
    throw Error(path, "", std::string("malformed JSON: ") + e.what());
  }
  if (field<std::string>(j, "format", path, "") != kHeaderFormat)
  {
    throw Error(path, "format", std::string("expected \"") + kHeaderFormat + "\"");
  }
  const int version = field<int>(j, "version", path, "");
  if (version != kSampleFormatVersion)
  {
    throw Error(path, "version",
                "unsupported version " + std::to_string(version) + " (this build reads " +
                    std::to_string(kSampleFormatVersion) + ")");
  }
  header_.source_root = field<std::string>(j, "source_root", path, "");
  header_.split = field<std::string>(j, "split", path, "");
  header_.queries = field<std::string>(j, "queries", path, "");
  const Json& occ = j.contains("occupancy") ? j.at("occupancy") : Json();
  header_.occupancy.x_min = field<double>(occ, "x_min", path, "occupancy");
  header_.occupancy.y_min = field<double>(occ, "y_min", path, "occupancy");
  header_.occupancy.resolution = field<double>(occ, "resolution", path, "occupancy");
  header_.occupancy.width = field<int>(occ, "width", path, "occupancy");
  header_.occupancy.height = field<int>(occ, "height", path, "occupancy");
  const Json& seqs = j.contains("sequences") ? j.at("sequences") : Json();
  if (!seqs.is_array())
  {
    throw Error(path, "sequences", "expected a list");
  }
  for (std::size_t i = 0; i < seqs.size(); ++i)
  {
    const std::string parent = "sequences[" + std::to_string(i) + "]";
    const Json& q = seqs[i];
    SequenceInfo s;
    s.sequence_id = field<std::string>(q, "sequence_id", path, parent);
    s.location = field<std::string>(q, "location", path, parent);
    s.scenario = field<std::string>(q, "scenario", path, parent);
    s.control = field<std::string>(q, "control", path, parent);
    s.lanes = field<int>(q, "lanes", path, parent);
    s.num_samples = field<std::size_t>(q, "num_samples", path, parent);
    const Json inf = field<Json>(q, "infrastructure_frames", path, parent);
    if (!inf.is_array())
    {
      throw Error(path, parent + ".infrastructure_frames", "expected a list");
    }
    for (std::size_t k = 0; k < inf.size(); ++k)
    {
      const std::string name = parent + ".infrastructure_frames[" + std::to_string(k) + "]";
      if (!inf[k].is_array() || inf[k].size() != 2 || !inf[k][0].is_string() || !inf[k][1].is_number())
      {
        throw Error(path, name, "expected [frame id, stamp]");
      }
      s.infrastructure_frames.push_back({inf[k][0].get<std::string>(), inf[k][1].get<double>()});
    }
    header_.sequences.push_back(s);
  }
  header_.num_samples = field<std::size_t>(j, "num_samples", path, "");
}

std::vector<Sample> SampleSet::readSequence(std::size_t sequence_index) const
{
  if (sequence_index >= header_.sequences.size())
  {
    throw Error(dir_, "sequence", "index " + std::to_string(sequence_index) + " out of range");
  }
  const SequenceInfo& info = header_.sequences[sequence_index];
  const std::string file = dir_ + "/samples/" + info.sequence_id + ".bin";
  std::ifstream f(file, std::ios::binary | std::ios::ate);
  if (!f)
  {
    throw Error(file, "", "missing");
  }
  const std::uint64_t size = static_cast<std::uint64_t>(f.tellg());
  f.seekg(0);
  char magic[8] = {};
  std::uint32_t version = 0, count = 0;
  f.read(magic, 8);
  f.read(reinterpret_cast<char*>(&version), 4);
  f.read(reinterpret_cast<char*>(&count), 4);
  if (!f || std::memcmp(magic, kMagic, 8) != 0)
  {
    throw Error(file, "magic", "not a dh_vlm sample file");
  }
  if (version != static_cast<std::uint32_t>(kSampleFormatVersion))
  {
    throw Error(file, "version", "unsupported version " + std::to_string(version));
  }
  if (static_cast<std::uint64_t>(count) * 4 > size - 16)
  {
    throw Error(file, "count", std::to_string(count) + " samples cannot fit in " + std::to_string(size) + " bytes");
  }
  if (count != info.num_samples)
  {
    throw Error(file, "count",
                std::to_string(count) + " samples, dataset.json says " + std::to_string(info.num_samples));
  }
  std::vector<Sample> out;
  out.reserve(count);
  std::uint64_t pos = 16;
  std::vector<std::uint8_t> rec;
  for (std::uint32_t i = 0; i < count; ++i)
  {
    std::uint32_t len = 0;
    f.read(reinterpret_cast<char*>(&len), 4);
    if (!f || pos + 4 + len > size)
    {
      throw Error(file, "sample[" + std::to_string(i) + "]", "truncated file");
    }
    rec.resize(len);
    f.read(reinterpret_cast<char*>(rec.data()), len);
    pos += 4 + static_cast<std::uint64_t>(len);
    out.push_back(decodeSample(rec, file, i));
  }
  return out;
}

data::HdMap SampleSet::loadMap(const std::string& location) const
{
  return data::readHdMap(dir_ + "/maps/" + location + ".json");
}

}  // namespace dataset
}  // namespace dh_vlm
