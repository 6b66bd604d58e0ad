// Per-side statistics of point clouds and labels (see cloud_stats.h).
#include "dh_vlm/data/cloud_stats.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/spd_dataset.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

namespace dh_vlm
{
namespace data
{
namespace
{
constexpr double kRadToDeg = 180.0 / M_PI;

// Linear-interpolated percentile (p in [0, 100]) of an unsorted copy.
double percentile(std::vector<float> v, double p)
{
  if (v.empty())
  {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const double pos = p / 100.0 * static_cast<double>(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(v.size() - 1, lo + 1);
  std::nth_element(v.begin(), v.begin() + lo, v.end());
  const double a = v[lo];
  double b = a;
  if (hi != lo)
  {
    b = *std::min_element(v.begin() + lo + 1, v.end());
  }
  return a + (pos - static_cast<double>(lo)) * (b - a);
}

std::vector<double> percentiles(const std::vector<float>& v, const std::vector<double>& ps)
{
  std::vector<double> out;
  for (double p : ps)
  {
    out.push_back(percentile(v, p));
  }
  return out;
}

double maxOf(const std::vector<float>& v)
{
  return v.empty() ? std::numeric_limits<double>::quiet_NaN() : *std::max_element(v.begin(), v.end());
}

double minOf(const std::vector<float>& v)
{
  return v.empty() ? std::numeric_limits<double>::quiet_NaN() : *std::min_element(v.begin(), v.end());
}

// Centre of the most populated 0.05 m bin among the points below the sensor origin: in a level
// frame the road is the one horizontal surface that gathers that many points at one height.
double groundHeight(const std::vector<float>& z)
{
  constexpr double kBin = 0.05;
  std::map<long, int> bins;
  for (float v : z)
  {
    if (v < 0.0f)
    {
      ++bins[static_cast<long>(std::floor(v / kBin))];
    }
  }
  if (bins.empty())
  {
    return std::numeric_limits<double>::quiet_NaN();
  }
  auto best = bins.begin();
  for (auto it = bins.begin(); it != bins.end(); ++it)
  {
    if (it->second > best->second)
    {
      best = it;
    }
  }
  return (static_cast<double>(best->first) + 0.5) * kBin;
}

std::string typeName(char type, int size)
{
  if (type == 'F')
  {
    return "float" + std::to_string(8 * size);
  }
  if (type == 'U')
  {
    return "uint" + std::to_string(8 * size);
  }
  if (type == 'I')
  {
    return "int" + std::to_string(8 * size);
  }
  return std::string(1, type) + std::to_string(size);
}

// Indices of n frames spread evenly over total (all when n is 0 or not smaller).
std::vector<std::size_t> pick(std::size_t total, int n)
{
  std::vector<std::size_t> out;
  if (n <= 0 || static_cast<std::size_t>(n) >= total)
  {
    for (std::size_t i = 0; i < total; ++i)
    {
      out.push_back(i);
    }
    return out;
  }
  for (int k = 0; k < n; ++k)
  {
    out.push_back(static_cast<std::size_t>(static_cast<double>(k) * total / n));
  }
  return out;
}

std::string number(double v, int decimals)
{
  if (!std::isfinite(v))
  {
    return "null";
  }
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  return buf;
}

std::string list(const std::vector<double>& v, int decimals, const char* sep)
{
  std::string out;
  for (std::size_t i = 0; i < v.size(); ++i)
  {
    out += (i ? sep : "") + number(v[i], decimals);
  }
  return out;
}
}  // namespace

void CloudStatsAccumulator::addCloud(const PointCloud& cloud, const std::string& intensity_type)
{
  ++sweeps_;
  points_ += cloud.size();
  if (type_.empty())
  {
    type_ = intensity_type;
  }
  else if (type_ != intensity_type)
  {
    type_ = "mixed";
  }
  for (std::size_t i = 0; i < cloud.size(); ++i)
  {
    const Eigen::Vector3f& p = cloud.points[i];
    const float r = std::hypot(p.x(), p.y());
    z_.push_back(p.z());
    range_.push_back(r);
    elevation_.push_back(static_cast<float>(std::atan2(p.z(), r) * kRadToDeg));
    azimuth_.push_back(static_cast<float>(std::atan2(p.y(), p.x()) * kRadToDeg));
    ahead_ += p.x() > 0.0f ? 1 : 0;
    if (i < cloud.intensity.size())
    {
      intensity_.push_back(cloud.intensity[i]);
    }
  }
  for (const PointCluster& c : clusterCloud(cloud, cluster_params_))
  {
    ++clusters_;
    clustered_points_ += c.indices.size();
    ++cluster_counts_[footprintClass(c.footprint)][heightBand(c.height)];
    cluster_points_.push_back(static_cast<float>(c.indices.size()));
  }
}

void CloudStatsAccumulator::addLabels(const std::vector<Label>& labels, bool in_sensor_frame)
{
  for (const auto& l : labels)
  {
    ++labels_;
    ++classes_[l.type == ObjectClass::kUnknown ? l.type_name : objectClassName(l.type)];
    if (in_sensor_frame && l.type == ObjectClass::kCar)
    {
      car_bottoms_.push_back(l.box.center.z() - l.box.h / 2.0);
    }
  }
}

SideCloudStats CloudStatsAccumulator::finish() const
{
  SideCloudStats s;
  s.side = side_;
  s.sweeps = sweeps_;
  s.points_per_sweep = sweeps_ > 0 ? static_cast<double>(points_) / sweeps_ : 0.0;
  s.intensity_type = type_;
  s.z_percentiles = percentiles(z_, {1.0, 5.0, 50.0});
  s.ground_z = groundHeight(z_);
  std::vector<float> bottoms(car_bottoms_.begin(), car_bottoms_.end());
  s.car_bottom_z = percentile(bottoms, 50.0);
  s.elevation_percentiles = percentiles(elevation_, {0.5, 99.5});
  s.elevation_min = minOf(elevation_);
  s.elevation_max = maxOf(elevation_);
  s.range_percentiles = percentiles(range_, {5.0, 25.0, 50.0, 75.0, 95.0});
  s.range_max = maxOf(range_);
  s.azimuth_percentiles = percentiles(azimuth_, {0.5, 99.5});
  s.ahead_fraction = points_ > 0 ? static_cast<double>(ahead_) / points_ : 0.0;
  s.intensity_percentiles = percentiles(intensity_, {5.0, 50.0, 95.0});
  s.intensity_max = maxOf(intensity_);
  s.class_counts = classes_;
  s.labels = labels_;
  const double per = sweeps_ > 0 ? 1.0 / sweeps_ : 0.0;
  s.clusters_per_sweep = clusters_ * per;
  for (int f = 0; f < 4; ++f)
  {
    for (int h = 0; h < 4; ++h)
    {
      const double v = cluster_counts_[f][h] * per;
      s.clusters_by_footprint_height[f][h] = v;
      s.clusters_by_footprint[f] += v;
      s.clusters_by_height[h] += v;
    }
  }
  s.cluster_points_percentiles = percentiles(cluster_points_, {10.0, 50.0, 90.0});
  s.clustered_fraction = points_ > 0 ? static_cast<double>(clustered_points_) / points_ : 0.0;
  return s;
}

std::string pcdFieldType(const std::string& path, const std::string& field)
{
  std::ifstream in(path, std::ios::binary);
  if (!in)
  {
    throw Error(path, "", "cannot open the point cloud");
  }
  std::vector<std::string> fields;
  std::vector<int> sizes;
  std::vector<char> types;
  std::string line;
  while (std::getline(in, line))
  {
    std::istringstream ss(line);
    std::string key;
    ss >> key;
    if (key == "FIELDS")
    {
      for (std::string w; ss >> w;)
      {
        fields.push_back(w);
      }
    }
    else if (key == "SIZE")
    {
      for (int v = 0; ss >> v;)
      {
        sizes.push_back(v);
      }
    }
    else if (key == "TYPE")
    {
      for (char c = 0; ss >> c;)
      {
        types.push_back(c);
      }
    }
    else if (key == "DATA")
    {
      break;
    }
  }
  if (fields.empty() || sizes.size() != fields.size() || types.size() != fields.size())
  {
    throw Error(path, "FIELDS", "PCD header lacks matching FIELDS / SIZE / TYPE lines");
  }
  for (std::size_t i = 0; i < fields.size(); ++i)
  {
    if (fields[i] == field)
    {
      return typeName(types[i], sizes[i]);
    }
  }
  return "";
}

std::vector<SideCloudStats> cloudStatsOfDataset(const std::string& root, const std::string& format, int frames,
                                                const ClusterParams& clusters)
{
  CloudStatsAccumulator veh("vehicle", clusters);
  CloudStatsAccumulator inf("infrastructure", clusters);
  std::vector<SideCloudStats> out;
  if (format == "spd")
  {
    const SpdDataset ds(root);
    for (std::size_t i : pick(ds.vehicleFrames().size(), frames))
    {
      const SpdVehicleFrame& f = ds.vehicleFrames()[i];
      veh.addCloud(ds.loadVehicleCloud(f), pcdFieldType(ds.resolve("vehicle-side", f.pointcloud_path), "intensity"));
      veh.addLabels(ds.loadVehicleLidarLabels(f));
    }
    for (std::size_t i : pick(ds.infrastructureFrames().size(), frames))
    {
      const SpdInfraFrame& f = ds.infrastructureFrames()[i];
      inf.addCloud(ds.loadInfrastructureCloud(f),
                   pcdFieldType(ds.resolve("infrastructure-side", f.pointcloud_path), "intensity"));
      inf.addLabels(ds.loadInfrastructureLidarLabels(f));
    }
    out = {veh.finish(), inf.finish()};
  }
  else if (format == "dair-v2x-c")
  {
    const DairV2xCDataset ds(root);
    CloudStatsAccumulator coop("cooperative");
    for (std::size_t i : pick(ds.frames().size(), frames))
    {
      const DairV2xCFrame& f = ds.frames()[i];
      veh.addCloud(ds.loadVehicleCloud(f),
                   pcdFieldType(ds.resolve("vehicle-side", f.vehicle_pointcloud_path), "intensity"));
      inf.addCloud(ds.loadInfrastructureCloud(f),
                   pcdFieldType(ds.resolve("infrastructure-side", f.infrastructure_pointcloud_path), "intensity"));
      coop.addLabels(ds.loadCooperativeLabels(f), false);
    }
    out = {veh.finish(), inf.finish(), coop.finish()};
  }
  else
  {
    throw Error(root, "data set format", "unknown format '" + format + "' (spd, dair-v2x-c)");
  }
  return out;
}

std::string cloudStatsToText(const std::vector<SideCloudStats>& stats)
{
  std::ostringstream o;
  for (const auto& s : stats)
  {
    o << "[" << s.side << "] sweeps " << s.sweeps << ", labels " << s.labels << "\n";
    if (s.sweeps > 0)
    {
      o << "  points per sweep        " << number(s.points_per_sweep, 0) << "\n";
      o << "  z pct 1/5/50 (m)        " << list(s.z_percentiles, 2, " / ") << "\n";
      o << "  ground z (m)            " << number(s.ground_z, 2) << "\n";
      o << "  car box bottom z (m)    " << number(s.car_bottom_z, 2) << "\n";
      o << "  elevation (deg)         pct 0.5/99.5 " << list(s.elevation_percentiles, 1, " / ") << ", min "
        << number(s.elevation_min, 1) << ", max " << number(s.elevation_max, 1) << "\n";
      o << "  range pct 5/25/50/75/95 " << list(s.range_percentiles, 1, " / ") << " m, max " << number(s.range_max, 1)
        << " m\n";
      o << "  azimuth pct 0.5/99.5    " << list(s.azimuth_percentiles, 1, " / ") << " deg, ahead (x > 0) "
        << number(100.0 * s.ahead_fraction, 1) << " %\n";
      o << "  intensity               " << (s.intensity_type.empty() ? "?" : s.intensity_type) << ", pct 5/50/95 "
        << list(s.intensity_percentiles, 3, " / ") << ", max " << number(s.intensity_max, 3) << "\n";
      const std::vector<double> by_f(s.clusters_by_footprint.begin(), s.clusters_by_footprint.end());
      const std::vector<double> by_h(s.clusters_by_height.begin(), s.clusters_by_height.end());
      o << "  clusters per sweep      " << number(s.clusters_per_sweep, 1) << " ("
        << number(100.0 * s.clustered_fraction, 1) << " % of the points), points per cluster pct 10/50/90 "
        << list(s.cluster_points_percentiles, 0, " / ") << "\n";
      o << "  by footprint (m)        <0.5 / 0.5-2 / 2-6 / >=6: " << list(by_f, 1, " / ") << "\n";
      o << "  by height (m)           <1 / 1-2.5 / 2.5-5 / >=5: " << list(by_h, 1, " / ") << "\n";
      for (int f = 0; f < 4; ++f)
      {
        static const char* const kNames[4] = {"<0.5", "0.5-2", "2-6", ">=6"};
        const std::vector<double> row(s.clusters_by_footprint_height[f].begin(),
                                      s.clusters_by_footprint_height[f].end());
        char head[64];
        std::snprintf(head, sizeof(head), "    footprint %-5s by height ", kNames[f]);
        o << head << list(row, 1, " / ") << "\n";
      }
    }
    if (!s.class_counts.empty())
    {
      o << "  classes                ";
      for (const auto& [name, n] : s.class_counts)
      {
        o << " " << name << " " << n;
      }
      o << "\n";
    }
  }
  return o.str();
}

std::string cloudStatsToJson(const std::vector<SideCloudStats>& stats)
{
  std::ostringstream o;
  o << "{";
  for (std::size_t i = 0; i < stats.size(); ++i)
  {
    const auto& s = stats[i];
    o << (i ? ", " : "") << "\"" << s.side << "\": {\"sweeps\": " << s.sweeps
      << ", \"points_per_sweep\": " << number(s.points_per_sweep, 1) << ", \"intensity_type\": \"" << s.intensity_type
      << "\", \"z_percentiles_1_5_50\": [" << list(s.z_percentiles, 3, ", ")
      << "], \"ground_z\": " << number(s.ground_z, 3) << ", \"car_bottom_z\": " << number(s.car_bottom_z, 3)
      << ", \"elevation_percentiles_0.5_99.5\": [" << list(s.elevation_percentiles, 2, ", ")
      << "], \"elevation_min\": " << number(s.elevation_min, 2) << ", \"elevation_max\": " << number(s.elevation_max, 2)
      << ", \"range_percentiles_5_25_50_75_95\": [" << list(s.range_percentiles, 2, ", ")
      << "], \"range_max\": " << number(s.range_max, 2) << ", \"azimuth_percentiles_0.5_99.5\": ["
      << list(s.azimuth_percentiles, 2, ", ") << "], \"ahead_fraction\": " << number(s.ahead_fraction, 4)
      << ", \"intensity_percentiles_5_50_95\": [" << list(s.intensity_percentiles, 4, ", ")
      << "], \"intensity_max\": " << number(s.intensity_max, 4)
      << ", \"clusters_per_sweep\": " << number(s.clusters_per_sweep, 2) << ", \"clusters_by_footprint\": ["
      << list(std::vector<double>(s.clusters_by_footprint.begin(), s.clusters_by_footprint.end()), 2, ", ")
      << "], \"clusters_by_height\": ["
      << list(std::vector<double>(s.clusters_by_height.begin(), s.clusters_by_height.end()), 2, ", ")
      << "], \"clusters_by_footprint_height\": [";
    for (int f = 0; f < 4; ++f)
    {
      o << (f ? ", [" : "[")
        << list(std::vector<double>(s.clusters_by_footprint_height[f].begin(), s.clusters_by_footprint_height[f].end()),
                2, ", ")
        << "]";
    }
    o << "], \"cluster_points_percentiles_10_50_90\": [" << list(s.cluster_points_percentiles, 1, ", ")
      << "], \"clustered_fraction\": " << number(s.clustered_fraction, 4) << ", \"labels\": " << s.labels
      << ", \"class_counts\": {";
    bool first = true;
    for (const auto& [name, n] : s.class_counts)
    {
      o << (first ? "" : ", ") << "\"" << name << "\": " << n;
      first = false;
    }
    o << "}}";
  }
  o << "}";
  return o.str();
}

}  // namespace data
}  // namespace dh_vlm
