// Range-image background model of a fixed LiDAR (background_model.h) and its file.
//
// File format (version 1), little-endian:
//   bytes 0..7    magic "DHVLMBG\0"
//   u32           format version (1)
//   u32           header length H (bytes)
//   H bytes       header: UTF-8 JSON object
//                   intersection (string), lidar_id (string),
//                   sensor_to_world (16 numbers, row-major 4x4, virtual LiDAR -> world),
//                   sweeps (integer, sweeps learned), modes (integer, records that follow),
//                   grid {azimuth_resolution_deg, elevation_resolution_deg, elevation_min_deg,
//                         elevation_max_deg, min_range, max_range, modes_per_cell},
//                   rule {range_tolerance, range_tolerance_per_metre, background_fraction,
//                         min_sweeps, neighbour_cells, learning_rate}
//   modes x 12 B  records {u32 slot = cell * modes_per_cell + mode, f32 range (m),
//                          f32 weight}, slots strictly ascending; only weight > 0 is stored
//   u64           FNV-1a 64 of every byte before it (a torn or edited file is refused)
// Floats are stored as their bits, so that save -> load is exact.
#include "dh_vlm/perception/background_model.h"

#include "dh_vlm/common/error.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>

namespace dh_vlm
{
namespace perception
{
namespace
{
constexpr char kMagic[8] = {'D', 'H', 'V', 'L', 'M', 'B', 'G', '\0'};
constexpr std::uint32_t kVersion = 1;
constexpr int kMaxModes = 8;
// Weights below this are dropped (an empty slot): far below any useful background fraction.
constexpr float kPruneWeight = 1e-4f;
constexpr double kPi = 3.14159265358979323846;
constexpr float kInf = std::numeric_limits<float>::infinity();

// atan2 to within 1e-5 rad (6e-4 deg, far below a cell) at a fraction of std::atan2's cost:
// the cell of every point of every sweep is computed (minimax polynomial on [0, 1]).
float fastAtan2(float y, float x)
{
  const float ax = std::abs(x), ay = std::abs(y);
  const float mx = std::max(ax, ay), mn = std::min(ax, ay);
  if (mx == 0.0f)
  {
    return 0.0f;
  }
  const float t = mn / mx;
  const float s = t * t;
  float r = ((-0.0464964749f * s + 0.15931422f) * s - 0.327622764f) * s * t + t;
  if (ay > ax)
  {
    r = 1.57079637f - r;
  }
  if (x < 0.0f)
  {
    r = 3.14159274f - r;
  }
  return y < 0.0f ? -r : r;
}

void checkConfig(const BackgroundModelConfig& c, const std::string& file)
{
  const BackgroundGrid& g = c.grid;
  const auto positive = [&](double v, const char* field)
  {
    if (!(v > 0.0) || !std::isfinite(v))
    {
      throw Error(file, field, "must be a finite number > 0, got " + std::to_string(v));
    }
  };
  positive(g.azimuth_resolution_deg, "grid.azimuth_resolution_deg");
  positive(g.elevation_resolution_deg, "grid.elevation_resolution_deg");
  positive(g.max_range, "grid.max_range");
  if (!std::isfinite(g.elevation_min_deg) || !std::isfinite(g.elevation_max_deg) ||
      !(g.elevation_min_deg < g.elevation_max_deg) || g.elevation_min_deg < -90.0 || g.elevation_max_deg > 90.0)
  {
    throw Error(file, "grid.elevation_min_deg", "needs -90 <= elevation_min_deg < elevation_max_deg <= 90");
  }
  if (!(g.min_range >= 0.0) || !(g.min_range < g.max_range))
  {
    throw Error(file, "grid.min_range", "needs 0 <= min_range < max_range");
  }
  if (g.modes_per_cell < 1 || g.modes_per_cell > kMaxModes)
  {
    throw Error(file, "grid.modes_per_cell", "must be 1.." + std::to_string(kMaxModes));
  }
  const double cells = std::ceil(360.0 / g.azimuth_resolution_deg) *
                       std::ceil((g.elevation_max_deg - g.elevation_min_deg) / g.elevation_resolution_deg) *
                       g.modes_per_cell;
  if (cells > 64.0e6)
  {
    throw Error(file, "grid", "more than 64 million cell modes: resolutions too fine");
  }
  if (!(c.range_tolerance >= 0.0) || !(c.range_tolerance_per_metre >= 0.0) ||
      !(c.range_tolerance + c.range_tolerance_per_metre > 0.0))
  {
    throw Error(file, "range_tolerance", "range_tolerance and range_tolerance_per_metre must be >= 0, not both 0");
  }
  if (!(c.background_fraction > 0.0 && c.background_fraction <= 1.0))
  {
    throw Error(file, "background_fraction", "must lie in (0, 1], got " + std::to_string(c.background_fraction));
  }
  if (c.min_sweeps < 1)
  {
    throw Error(file, "min_sweeps", "must be >= 1");
  }
  if (c.neighbour_cells < 0 || c.neighbour_cells > 5)
  {
    throw Error(file, "neighbour_cells", "must be 0..5");
  }
  if (!(c.learning_rate > 0.0 && c.learning_rate <= 1.0))
  {
    throw Error(file, "learning_rate", "must lie in (0, 1], got " + std::to_string(c.learning_rate));
  }
}

bool sameGrid(const BackgroundGrid& a, const BackgroundGrid& b)
{
  return a.azimuth_resolution_deg == b.azimuth_resolution_deg &&
         a.elevation_resolution_deg == b.elevation_resolution_deg && a.elevation_min_deg == b.elevation_min_deg &&
         a.elevation_max_deg == b.elevation_max_deg && a.min_range == b.min_range && a.max_range == b.max_range &&
         a.modes_per_cell == b.modes_per_cell;
}

std::uint64_t fnv1a(const char* data, std::size_t n, std::uint64_t h = 1469598103934665603ull)
{
  for (std::size_t i = 0; i < n; ++i)
  {
    h ^= static_cast<unsigned char>(data[i]);
    h *= 1099511628211ull;
  }
  return h;
}

template <typename T>
void putRaw(std::string& out, T v)
{
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out.append(b, sizeof(T));
}

template <typename T>
T getRaw(const std::string& in, std::size_t& pos)
{
  T v;
  std::memcpy(&v, in.data() + pos, sizeof(T));
  pos += sizeof(T);
  return v;
}

// The machine is little-endian for the format to be read as written (x86-64, aarch64).
bool littleEndian()
{
  const std::uint32_t one = 1;
  unsigned char b;
  std::memcpy(&b, &one, 1);
  return b == 1;
}

const nlohmann::json& member(const nlohmann::json& j, const char* key, const std::string& file,
                             const std::string& prefix)
{
  const auto it = j.find(key);
  if (it == j.end())
  {
    throw Error(file, prefix + key, "missing");
  }
  return *it;
}

double numberAt(const nlohmann::json& j, const char* key, const std::string& file, const std::string& prefix = "")
{
  const nlohmann::json& v = member(j, key, file, prefix);
  if (!v.is_number() || !std::isfinite(v.get<double>()))
  {
    throw Error(file, prefix + key, "expected a finite number");
  }
  return v.get<double>();
}

std::int64_t integerAt(const nlohmann::json& j, const char* key, const std::string& file,
                       const std::string& prefix = "")
{
  const nlohmann::json& v = member(j, key, file, prefix);
  if (!v.is_number_integer())
  {
    throw Error(file, prefix + key, "expected an integer");
  }
  return v.get<std::int64_t>();
}

std::string stringAt(const nlohmann::json& j, const char* key, const std::string& file)
{
  const nlohmann::json& v = member(j, key, file, "");
  if (!v.is_string())
  {
    throw Error(file, key, "expected a string");
  }
  return v.get<std::string>();
}

}  // namespace

PoseDifference poseDifference(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b)
{
  PoseDifference d;
  d.translation = (a.translation() - b.translation()).norm();
  // Angle of R_a^T R_b from its trace; the calibration rotations are not quite orthonormal, so
  // the cosine is clamped.
  const Eigen::Matrix3d r = a.linear().transpose() * b.linear();
  const double c = std::max(-1.0, std::min(1.0, (r.trace() - 1.0) / 2.0));
  d.rotation_deg = std::acos(c) * 180.0 / kPi;
  return d;
}

void checkBackgroundIdentity(const BackgroundIdentity& identity, const BackgroundExpectation& expect,
                             const std::string& file)
{
  if (!expect.intersection.empty() && identity.intersection != expect.intersection)
  {
    throw Error(file, "intersection",
                "built for " + (identity.intersection.empty() ? std::string("(none)") : identity.intersection) +
                    ", asked for " + expect.intersection);
  }
  if (!expect.lidar_id.empty() && !identity.lidar_id.empty() && identity.lidar_id != expect.lidar_id)
  {
    throw Error(file, "lidar_id", "built for LiDAR " + identity.lidar_id + ", asked for " + expect.lidar_id);
  }
  if (expect.check_pose)
  {
    if (!expect.sensor_to_world.matrix().allFinite())
    {
      throw Error(file, "sensor_to_world", "the expected sensor pose is not finite");
    }
    const PoseDifference d = poseDifference(identity.sensor_to_world, expect.sensor_to_world);
    if (d.translation > expect.translation_tolerance || d.rotation_deg > expect.rotation_tolerance_deg)
    {
      std::ostringstream s;
      s.precision(3);
      s << "built for a sensor pose " << d.translation << " m and " << d.rotation_deg
        << " deg away from the one asked for (tolerance " << expect.translation_tolerance << " m, "
        << expect.rotation_tolerance_deg << " deg)";
      throw Error(file, "sensor_to_world", s.str());
    }
  }
}

BackgroundModel::BackgroundModel(const BackgroundModelConfig& config, const BackgroundIdentity& identity)
    : config_(config), identity_(identity)
{
  checkConfig(config_, "");
  const BackgroundGrid& g = config_.grid;
  cols_ = static_cast<int>(std::ceil(360.0 / g.azimuth_resolution_deg));
  rows_ = static_cast<int>(std::ceil((g.elevation_max_deg - g.elevation_min_deg) / g.elevation_resolution_deg));
  modes_ = g.modes_per_cell;
  const std::size_t cells = static_cast<std::size_t>(rows_) * cols_;
  cells_.assign(cells * modes_, Mode());
  scratch_.assign(cells, Scratch{kInf, kInf, 0});
  has_modes_.assign(cells, 0);
  cacheConfig();
}

void BackgroundModel::setConfig(const BackgroundModelConfig& config)
{
  if (!sameGrid(config.grid, config_.grid))
  {
    throw Error("", "grid", "the range-image layout of a model cannot change");
  }
  checkConfig(config, "");
  config_ = config;
  cacheConfig();
}

void BackgroundModel::cacheConfig()
{
  const BackgroundGrid& g = config_.grid;
  inv_azimuth_res_ = static_cast<float>(1.0 / g.azimuth_resolution_deg);
  inv_elevation_res_ = static_cast<float>(1.0 / g.elevation_resolution_deg);
  elevation_min_ = static_cast<float>(g.elevation_min_deg);
  tolerance_ = static_cast<float>(config_.range_tolerance);
  tolerance_per_metre_ = static_cast<float>(config_.range_tolerance_per_metre);
  fraction_ = static_cast<float>(config_.background_fraction);
}

int BackgroundModel::cellOf(const Eigen::Vector3f& p, float* range_out) const
{
  if (!p.allFinite())
  {
    return -1;
  }
  const float r = p.norm();
  const BackgroundGrid& g = config_.grid;
  if (!(r >= g.min_range) || !(r <= g.max_range) || r <= 0.0f)
  {
    return -1;
  }
  constexpr float kDeg = static_cast<float>(180.0 / kPi);
  const float elevation = fastAtan2(p.z(), std::sqrt(p.x() * p.x() + p.y() * p.y())) * kDeg;
  const int row = static_cast<int>(std::floor((elevation - elevation_min_) * inv_elevation_res_));
  if (row < 0 || row >= rows_)
  {
    return -1;
  }
  float azimuth = fastAtan2(p.y(), p.x()) * kDeg;  // [-180, 180]
  if (azimuth < 0.0f)
  {
    azimuth += 360.0f;
  }
  int col = static_cast<int>(std::floor(azimuth * inv_azimuth_res_));
  col = std::min(std::max(col, 0), cols_ - 1);
  if (range_out)
  {
    *range_out = r;
  }
  return row * cols_ + col;
}

float BackgroundModel::tolerance(float range) const
{
  return std::max(tolerance_, tolerance_per_metre_ * range);
}

void BackgroundModel::update(const data::PointCloud& cloud)
{
  update(cloud.points);
}

void BackgroundModel::update(const std::vector<Eigen::Vector3f>& points)
{
  ++sweeps_;
  const float a = static_cast<float>(std::max(1.0 / static_cast<double>(sweeps_), config_.learning_rate));
  for (const Eigen::Vector3f& p : points)
  {
    float r = 0.0f;
    const int c = cellOf(p, &r);
    if (c < 0)
    {
      continue;
    }
    Scratch& sc = scratch_[c];
    if (sc.nearest == kInf)
    {
      touched_.push_back(c);
    }
    sc.nearest = std::min(sc.nearest, r);
    Mode* modes = &cells_[static_cast<std::size_t>(c) * modes_];
    const float tol = tolerance(r);
    int best = -1;
    float best_diff = kInf;
    for (int m = 0; m < modes_; ++m)
    {
      if (modes[m].weight <= 0.0f)
      {
        continue;
      }
      const float diff = std::abs(r - modes[m].range);
      if (diff <= tol && diff < best_diff)
      {
        best = m;
        best_diff = diff;
      }
    }
    if (best < 0)
    {
      sc.unmatched = std::min(sc.unmatched, r);
      continue;
    }
    const std::uint8_t bit = static_cast<std::uint8_t>(1u << best);
    if (!(sc.hits & bit))
    {
      // The first return of the sweep at this mode moves its range (at most once per sweep, as
      // its weight).
      sc.hits |= bit;
      modes[best].range += a * (r - modes[best].range);
    }
  }
  // New modes: one per cell and sweep (its nearest unmatched return) in an empty slot or in
  // place of the weakest mode when that is not background.
  for (const int c : touched_)
  {
    Scratch& sc = scratch_[c];
    if (sc.unmatched == kInf)
    {
      continue;
    }
    Mode* modes = &cells_[static_cast<std::size_t>(c) * modes_];
    int slot = -1;
    float weakest = kInf;
    for (int m = 0; m < modes_; ++m)
    {
      if (!(sc.hits & (1u << m)) && modes[m].weight < weakest)
      {
        weakest = modes[m].weight;
        slot = m;
      }
    }
    if (slot < 0 || (weakest > 0.0f && weakest >= config_.background_fraction))
    {
      continue;
    }
    modes[slot].range = sc.unmatched;
    modes[slot].weight = 0.0f;
    sc.hits |= static_cast<std::uint8_t>(1u << slot);
    if (!has_modes_[c])
    {
      has_modes_[c] = 1;
      active_cells_.push_back(c);
    }
  }
  // Every mode of every cell that has one: hit -> towards 1, seen empty -> towards 0, hidden
  // behind a nearer return -> unchanged.
  for (std::size_t k = 0; k < active_cells_.size();)
  {
    const int c = active_cells_[k];
    Mode* modes = &cells_[static_cast<std::size_t>(c) * modes_];
    const Scratch& sc = scratch_[c];
    bool any = false;
    for (int m = 0; m < modes_; ++m)
    {
      float& w = modes[m].weight;
      if (sc.hits & (1u << m))
      {
        w += a * (1.0f - w);
      }
      else if (w > 0.0f && !(sc.nearest < modes[m].range - tolerance(modes[m].range)))
      {
        w -= a * w;
        if (w < kPruneWeight)
        {
          w = 0.0f;
        }
      }
      any = any || w > 0.0f;
    }
    if (!any)
    {
      has_modes_[c] = 0;
      active_cells_[k] = active_cells_.back();
      active_cells_.pop_back();
      continue;
    }
    ++k;
  }
  for (const int c : touched_)
  {
    scratch_[c] = Scratch{kInf, kInf, 0};
  }
  touched_.clear();
}

bool BackgroundModel::matchesBackground(int cell, float range) const
{
  const Mode* modes = &cells_[static_cast<std::size_t>(cell) * modes_];
  const float tol = tolerance(range);
  for (int m = 0; m < modes_; ++m)
  {
    if (modes[m].weight >= fraction_ && modes[m].weight > 0.0f && std::abs(range - modes[m].range) <= tol)
    {
      return true;
    }
  }
  return false;
}

bool BackgroundModel::isBackground(const Eigen::Vector3f& p) const
{
  if (sweeps_ < config_.min_sweeps)
  {
    return false;
  }
  float r = 0.0f;
  const int c = cellOf(p, &r);
  if (c < 0)
  {
    return false;
  }
  const int row = c / cols_;
  const int col = c % cols_;
  const int n = config_.neighbour_cells;
  for (int dr = -n; dr <= n; ++dr)
  {
    const int rr = row + dr;
    if (rr < 0 || rr >= rows_)
    {
      continue;
    }
    for (int dc = -n; dc <= n; ++dc)
    {
      const int cc = (col + dc + cols_) % cols_;  // azimuth wraps
      if (matchesBackground(rr * cols_ + cc, r))
      {
        return true;
      }
    }
  }
  return false;
}

data::PointCloud BackgroundModel::filter(const data::PointCloud& cloud, BackgroundStats* stats) const
{
  data::PointCloud out;
  const bool with_intensity = cloud.intensity.size() == cloud.points.size();
  const bool with_time = cloud.timestamp.size() == cloud.points.size();
  out.points.reserve(cloud.points.size());
  int removed = 0;
  for (std::size_t i = 0; i < cloud.points.size(); ++i)
  {
    if (isBackground(cloud.points[i]))
    {
      ++removed;
      continue;
    }
    out.points.push_back(cloud.points[i]);
    if (with_intensity)
    {
      out.intensity.push_back(cloud.intensity[i]);
    }
    if (with_time)
    {
      out.timestamp.push_back(cloud.timestamp[i]);
    }
  }
  if (stats)
  {
    stats->input_points = static_cast<int>(cloud.points.size());
    stats->background_points = removed;
  }
  return out;
}

std::size_t BackgroundModel::activeModes() const
{
  return static_cast<std::size_t>(
      std::count_if(cells_.begin(), cells_.end(), [](const Mode& m) { return m.weight > 0.0f; }));
}

std::size_t BackgroundModel::backgroundModes() const
{
  return static_cast<std::size_t>(std::count_if(
      cells_.begin(), cells_.end(), [this](const Mode& m) { return m.weight > 0.0f && m.weight >= fraction_; }));
}

void BackgroundModel::save(const std::string& path) const
{
  if (!littleEndian())
  {
    throw Error(path, "", "the background file format is little-endian; this machine is not");
  }
  const BackgroundGrid& g = config_.grid;
  nlohmann::json pose = nlohmann::json::array();
  for (int r = 0; r < 4; ++r)
  {
    for (int c = 0; c < 4; ++c)
    {
      pose.push_back(identity_.sensor_to_world.matrix()(r, c));
    }
  }
  std::vector<std::uint32_t> slots;
  for (std::size_t s = 0; s < cells_.size(); ++s)
  {
    if (cells_[s].weight > 0.0f)
    {
      slots.push_back(static_cast<std::uint32_t>(s));
    }
  }
  const nlohmann::json header = {{"intersection", identity_.intersection},
                                 {"lidar_id", identity_.lidar_id},
                                 {"sensor_to_world", pose},
                                 {"sweeps", sweeps_},
                                 {"modes", slots.size()},
                                 {"grid",
                                  {{"azimuth_resolution_deg", g.azimuth_resolution_deg},
                                   {"elevation_resolution_deg", g.elevation_resolution_deg},
                                   {"elevation_min_deg", g.elevation_min_deg},
                                   {"elevation_max_deg", g.elevation_max_deg},
                                   {"min_range", g.min_range},
                                   {"max_range", g.max_range},
                                   {"modes_per_cell", g.modes_per_cell}}},
                                 {"rule",
                                  {{"range_tolerance", config_.range_tolerance},
                                   {"range_tolerance_per_metre", config_.range_tolerance_per_metre},
                                   {"background_fraction", config_.background_fraction},
                                   {"min_sweeps", config_.min_sweeps},
                                   {"neighbour_cells", config_.neighbour_cells},
                                   {"learning_rate", config_.learning_rate}}}};
  const std::string text = header.dump();
  std::string bytes(kMagic, sizeof(kMagic));
  putRaw<std::uint32_t>(bytes, kVersion);
  putRaw<std::uint32_t>(bytes, static_cast<std::uint32_t>(text.size()));
  bytes += text;
  bytes.reserve(bytes.size() + slots.size() * 12 + 8);
  for (const std::uint32_t s : slots)
  {
    putRaw<std::uint32_t>(bytes, s);
    putRaw<float>(bytes, cells_[s].range);
    putRaw<float>(bytes, cells_[s].weight);
  }
  putRaw<std::uint64_t>(bytes, fnv1a(bytes.data(), bytes.size()));
  // Written next to the target and renamed, so that a reader never sees half a file.
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f)
    {
      throw Error(path, "", "cannot open for writing");
    }
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    if (!f)
    {
      throw Error(path, "", "write failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
  {
    std::remove(tmp.c_str());
    throw Error(path, "", "cannot replace the file");
  }
}

BackgroundModel BackgroundModel::load(const std::string& path, const BackgroundExpectation& expect)
{
  std::ifstream f(path, std::ios::binary);
  if (!f)
  {
    throw Error(path, "", "background file not found or not readable");
  }
  const std::string bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (bytes.size() < sizeof(kMagic) || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0)
  {
    throw Error(path, "magic", "not a dh_vlm background file");
  }
  if (!littleEndian())
  {
    throw Error(path, "", "the background file format is little-endian; this machine is not");
  }
  std::size_t pos = sizeof(kMagic);
  if (bytes.size() < pos + 8)
  {
    throw Error(path, "version", "file truncated");
  }
  const std::uint32_t version = getRaw<std::uint32_t>(bytes, pos);
  if (version != kVersion)
  {
    throw Error(path, "version",
                "format version " + std::to_string(version) + ", this build reads " + std::to_string(kVersion));
  }
  const std::uint32_t header_bytes = getRaw<std::uint32_t>(bytes, pos);
  if (bytes.size() < pos + header_bytes + 8)
  {
    throw Error(path, "header", "file truncated");
  }
  nlohmann::json header;
  try
  {
    header = nlohmann::json::parse(bytes.substr(pos, header_bytes));
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(path, "header", std::string("malformed JSON: ") + e.what());
  }
  pos += header_bytes;
  if (!header.is_object())
  {
    throw Error(path, "header", "expected a JSON object");
  }

  BackgroundIdentity identity;
  identity.intersection = stringAt(header, "intersection", path);
  identity.lidar_id = stringAt(header, "lidar_id", path);
  const nlohmann::json& pose = member(header, "sensor_to_world", path, "");
  if (!pose.is_array() || pose.size() != 16)
  {
    throw Error(path, "sensor_to_world", "expected 16 numbers (row-major 4x4)");
  }
  for (int k = 0; k < 16; ++k)
  {
    if (!pose[k].is_number() || !std::isfinite(pose[k].get<double>()))
    {
      throw Error(path, "sensor_to_world[" + std::to_string(k) + "]", "expected a finite number");
    }
    identity.sensor_to_world.matrix()(k / 4, k % 4) = pose[k].get<double>();
  }
  const std::int64_t sweeps = integerAt(header, "sweeps", path);
  const std::int64_t modes = integerAt(header, "modes", path);
  if (sweeps < 0)
  {
    throw Error(path, "sweeps", "must be >= 0");
  }
  BackgroundModelConfig config;
  const nlohmann::json& g = member(header, "grid", path, "");
  config.grid.azimuth_resolution_deg = numberAt(g, "azimuth_resolution_deg", path, "grid.");
  config.grid.elevation_resolution_deg = numberAt(g, "elevation_resolution_deg", path, "grid.");
  config.grid.elevation_min_deg = numberAt(g, "elevation_min_deg", path, "grid.");
  config.grid.elevation_max_deg = numberAt(g, "elevation_max_deg", path, "grid.");
  config.grid.min_range = numberAt(g, "min_range", path, "grid.");
  config.grid.max_range = numberAt(g, "max_range", path, "grid.");
  config.grid.modes_per_cell = static_cast<int>(integerAt(g, "modes_per_cell", path, "grid."));
  const nlohmann::json& rule = member(header, "rule", path, "");
  config.range_tolerance = numberAt(rule, "range_tolerance", path, "rule.");
  config.range_tolerance_per_metre = numberAt(rule, "range_tolerance_per_metre", path, "rule.");
  config.background_fraction = numberAt(rule, "background_fraction", path, "rule.");
  config.min_sweeps = static_cast<int>(integerAt(rule, "min_sweeps", path, "rule."));
  config.neighbour_cells = static_cast<int>(integerAt(rule, "neighbour_cells", path, "rule."));
  config.learning_rate = numberAt(rule, "learning_rate", path, "rule.");
  checkConfig(config, path);
  // The identity is checked before the (large) payload is read.
  checkBackgroundIdentity(identity, expect, path);

  BackgroundModel model(config, identity);
  const std::size_t slots = model.cells_.size();
  if (modes < 0 || static_cast<std::uint64_t>(modes) > slots)
  {
    throw Error(path, "modes", "must be 0.." + std::to_string(slots) + ", got " + std::to_string(modes));
  }
  const std::size_t expected = pos + static_cast<std::size_t>(modes) * 12 + 8;
  if (bytes.size() < expected)
  {
    throw Error(path, "modes",
                "file truncated: " + std::to_string(modes) + " records need " + std::to_string(expected) +
                    " bytes, the file has " + std::to_string(bytes.size()));
  }
  if (bytes.size() > expected)
  {
    throw Error(path, "", "unexpected bytes after the checksum");
  }
  std::size_t check_pos = expected - 8;
  const std::uint64_t stored = getRaw<std::uint64_t>(bytes, check_pos);
  if (stored != fnv1a(bytes.data(), expected - 8))
  {
    throw Error(path, "checksum", "does not match the content (the file is damaged)");
  }
  std::int64_t previous = -1;
  for (std::int64_t k = 0; k < modes; ++k)
  {
    const std::uint32_t s = getRaw<std::uint32_t>(bytes, pos);
    const float r = getRaw<float>(bytes, pos);
    const float w = getRaw<float>(bytes, pos);
    const std::string field = "modes[" + std::to_string(k) + "]";
    if (static_cast<std::int64_t>(s) <= previous || s >= slots)
    {
      throw Error(path, field, "slot " + std::to_string(s) + " out of order or outside the grid");
    }
    if (!std::isfinite(r) || r < 0.0f || !(w > 0.0f && w <= 1.0f))
    {
      throw Error(path, field, "range must be finite >= 0 and weight in (0, 1]");
    }
    previous = s;
    model.cells_[s].range = r;
    model.cells_[s].weight = w;
    const int c = static_cast<int>(s / static_cast<std::uint32_t>(model.modes_));
    if (!model.has_modes_[c])
    {
      model.has_modes_[c] = 1;
      model.active_cells_.push_back(c);
    }
  }
  model.sweeps_ = sweeps;
  return model;
}

}  // namespace perception
}  // namespace dh_vlm
