// Analytic LiDAR ray casting with an azimuth-binned broad phase and per-side intensity
// conventions.
#include "dh_vlm/sim/lidar.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace sim
{
namespace
{
double deg(double d)
{
  return d * M_PI / 180.0;
}

// Uniform in [0, 1) from a ray and a box index (splitmix64 finaliser).
double hashUnit(std::uint64_t ray, std::uint64_t box)
{
  std::uint64_t x = ray * 0x9E3779B97F4A7C15ULL ^ (box + 0x632BE59BD9B4E019ULL) * 0xC2B2AE3D27D4EB4FULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  x ^= x >> 31;
  return static_cast<double>(x >> 11) * (1.0 / 9007199254740992.0);
}

int binOf(double azimuth, int bins)
{
  double u = (azimuth + M_PI) / (2.0 * M_PI);
  u -= std::floor(u);
  return std::min(bins - 1, static_cast<int>(u * bins));
}
}  // namespace

LidarConfig vehicleLidarConfig()
{
  LidarConfig c;
  // Sparse steps above and below, 1/3 degree steps from +1.67 to -6 degrees where the road
  // 20..100 m ahead lies: the pattern of the 40-beam sensors of the release.
  for (double e : {15.0, 11.0, 8.0, 5.0, 3.0, 2.0})
  {
    c.elevations.push_back(deg(e));
  }
  for (int i = 0; i < 24; ++i)
  {
    c.elevations.push_back(deg(5.0 / 3.0 - i / 3.0));
  }
  for (double e : {-7.0, -8.0, -9.0, -10.0, -11.0, -12.0, -13.0, -14.0, -19.0, -25.0})
  {
    c.elevations.push_back(deg(e));
  }
  c.azimuth_min = -M_PI;
  c.azimuth_max = M_PI;
  c.columns = 1800;
  c.max_range = 200.0;
  c.intensity_max = 255.0;
  c.intensity_gain = 0.6;
  c.intensity_gamma = 0.5;
  c.intensity_log_sigma = 0.25;
  c.integer_intensity = true;
  return c;
}

LidarConfig infrastructureLidarConfig()
{
  LidarConfig c;
  // Beam elevations as a piecewise-linear function of the beam index: most beams a few degrees
  // below the horizon, where a sensor on a 6 m pole sees the road 30..150 m away, a few steep
  // ones for the near road and some above the horizon for facades and trees.
  const double knots_u[] = {0.0, 0.04, 0.13, 0.33, 0.7, 0.92, 1.0};
  const double knots_e[] = {-22.0, -19.0, -11.0, -5.5, -3.0, -1.6, 6.0};
  const int beams = 128;
  for (int i = 0; i < beams; ++i)
  {
    const double u = static_cast<double>(i) / (beams - 1);
    int k = 0;
    while (k < 5 && u > knots_u[k + 1])
    {
      ++k;
    }
    const double a = (u - knots_u[k]) / (knots_u[k + 1] - knots_u[k]);
    c.elevations.push_back(deg(knots_e[k] + a * (knots_e[k + 1] - knots_e[k])));
  }
  c.azimuth_min = deg(-47.5);
  c.azimuth_max = deg(47.5);
  c.columns = 475;
  c.pitch_down = 0.0;
  c.max_range = 300.0;
  c.dropout = 0.015;
  c.intensity_max = 1.0;
  c.intensity_gain = 0.58;
  c.intensity_log_sigma = 0.8;
  c.integer_intensity = false;
  return c;
}

LidarSimulator::LidarSimulator(const LidarConfig& config) : config_(config)
{
  // Physical sensor: x forward, y left, z up, pitched down about y.
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(config_.pitch_down, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const double step = (config_.azimuth_max - config_.azimuth_min) / config_.columns;
  for (int col = 0; col < config_.columns; ++col)
  {
    const double az = config_.azimuth_min + (col + 0.5) * step;
    for (double el : config_.elevations)
    {
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const Eigen::Vector3d out = tilt * d;
      dirs_.push_back(out);
      time_fraction_.push_back((col + 0.5) / config_.columns);
      bin_.push_back(binOf(std::atan2(out.y(), out.x()), kBins));
    }
  }
}

bool LidarSimulator::intersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const data::Box3d& box,
                                  double& t_enter)
{
  double t_exit = 0.0;
  return intersectBox(origin, dir, box, t_enter, t_exit);
}

bool LidarSimulator::intersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const data::Box3d& box,
                                  double& t_enter, double& t_exit)
{
  const double c = std::cos(box.yaw);
  const double s = std::sin(box.yaw);
  const Eigen::Vector3d q = origin - box.center;
  const double o[3] = {c * q.x() + s * q.y(), -s * q.x() + c * q.y(), q.z()};
  const double d[3] = {c * dir.x() + s * dir.y(), -s * dir.x() + c * dir.y(), dir.z()};
  const double half[3] = {box.l / 2.0, box.w / 2.0, box.h / 2.0};
  double t0 = 0.0;
  double t1 = std::numeric_limits<double>::max();
  for (int k = 0; k < 3; ++k)
  {
    if (std::fabs(d[k]) < 1e-12)
    {
      if (std::fabs(o[k]) > half[k])
      {
        return false;
      }
      continue;
    }
    double ta = (-half[k] - o[k]) / d[k];
    double tb = (half[k] - o[k]) / d[k];
    if (ta > tb)
    {
      std::swap(ta, tb);
    }
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1)
    {
      return false;
    }
  }
  t_enter = t0;
  t_exit = t1;
  return true;
}

ScanResult LidarSimulator::scan(const Eigen::Isometry3d& sensor_to_world, const std::vector<RayBox>& boxes, Rng& rng,
                                bool with_time, double time_center_s, double origin_height) const
{
  ScanResult out;
  out.returns.assign(boxes.size(), 0);
  out.visible_rays.assign(boxes.size(), 0);
  out.potential_rays.assign(boxes.size(), 0);
  const Eigen::Matrix3d R = sensor_to_world.rotation();
  const Eigen::Vector3d offset(0.0, 0.0, origin_height);
  const Eigen::Vector3d origin = sensor_to_world * offset;
  // Frame of the physical sensor: the output frame raised by origin_height (azimuths agree).
  Eigen::Isometry3d physical_to_world = sensor_to_world;
  physical_to_world.translation() = origin;
  const Eigen::Isometry3d world_to_sensor = physical_to_world.inverse();

  // Broad phase: the azimuth interval (output frame) each box covers, spread over bins. A lower
  // bound of each box's distance lets a ray stop testing occluders beyond its best hit.
  std::vector<std::vector<int>> bins(kBins);
  std::vector<double> near_bound(boxes.size(), 0.0);
  for (std::size_t b = 0; b < boxes.size(); ++b)
  {
    const auto corners = data::boxCorners(boxes[b].box);
    const Eigen::Vector3d centre = world_to_sensor * boxes[b].box.center;
    const double range = centre.head<2>().norm();
    const double half_diagonal = 0.5 * std::hypot(boxes[b].box.l, boxes[b].box.w);
    near_bound[b] = std::max(0.0, range - half_diagonal);
    if (range - half_diagonal > config_.max_range)
    {
      continue;
    }
    const double az_c = std::atan2(centre.y(), centre.x());
    double spread = 0.0;
    bool surrounds = false;
    for (const auto& corner : corners)
    {
      const Eigen::Vector3d p = world_to_sensor * corner;
      if (p.head<2>().norm() < 1e-3)
      {
        surrounds = true;
      }
      spread = std::max(spread, std::fabs(std::remainder(std::atan2(p.y(), p.x()) - az_c, 2.0 * M_PI)));
    }
    // A box around the sensor's vertical axis covers every azimuth.
    const Eigen::Vector3d local_origin = origin - boxes[b].box.center;
    const double cy = std::cos(boxes[b].box.yaw);
    const double sy = std::sin(boxes[b].box.yaw);
    if (std::fabs(cy * local_origin.x() + sy * local_origin.y()) <= boxes[b].box.l / 2.0 &&
        std::fabs(-sy * local_origin.x() + cy * local_origin.y()) <= boxes[b].box.w / 2.0)
    {
      surrounds = true;
    }
    if (surrounds || spread > M_PI / 2.0)
    {
      for (auto& bin : bins)
      {
        bin.push_back(static_cast<int>(b));
      }
      continue;
    }
    const double bin_width = 2.0 * M_PI / kBins;
    const int n = static_cast<int>(std::ceil((spread + bin_width) / bin_width));
    const int c0 = binOf(az_c, kBins);
    for (int k = -n; k <= n; ++k)
    {
      bins[((c0 + k) % kBins + kBins) % kBins].push_back(static_cast<int>(b));
    }
  }
  // Labelled boxes first (each needs every crossing counted), then occluders nearest first.
  for (auto& bin : bins)
  {
    std::stable_sort(bin.begin(), bin.end(),
                     [&](int a, int b)
                     {
                       if (boxes[a].labelled != boxes[b].labelled)
                       {
                         return boxes[a].labelled;
                       }
                       return !boxes[a].labelled && near_bound[a] < near_bound[b];
                     });
  }

  out.cloud.points.reserve(dirs_.size() / 2);
  out.cloud.intensity.reserve(dirs_.size() / 2);
  if (with_time)
  {
    out.cloud.timestamp.reserve(dirs_.size() / 2);
  }
  out.rays = static_cast<int>(dirs_.size());
  const double gain = config_.intensity_gain * config_.intensity_max;
  for (std::size_t r = 0; r < dirs_.size(); ++r)
  {
    const Eigen::Vector3d d = R * dirs_[r];
    // Boxes stand on the road, so nothing beyond the ray's ground crossing can be hit.
    double ground_t = std::numeric_limits<double>::max();
    if (d.z() < -1e-9)
    {
      ground_t = -origin.z() / d.z();
    }
    double best = std::min(config_.max_range, ground_t);
    int hit = -1;
    for (int b : bins[bin_[r]])
    {
      if (!boxes[b].labelled && near_bound[b] >= best)
      {
        break;
      }
      double t = 0.0;
      double t_exit = 0.0;
      if (boxes[b].porosity > 0.0f && hashUnit(r, b) < boxes[b].porosity)
      {
        continue;
      }
      if (!intersectBox(origin, d, boxes[b].box, t, t_exit))
      {
        continue;
      }
      if (boxes[b].scatter > 0.0f)
      {
        // A second hash (another box index stream) places the return inside the foliage.
        t += hashUnit(r, b + 0x5CA77E55ULL) * boxes[b].scatter * (t_exit - t);
      }
      if (t >= config_.min_range && t <= config_.max_range)
      {
        if (boxes[b].labelled)
        {
          ++out.potential_rays[b];
        }
        if (t < best)
        {
          best = t;
          hit = b;
        }
      }
    }
    float reflectivity = 0.0f;
    if (hit >= 0)
    {
      reflectivity = boxes[hit].reflectivity;
    }
    else if (ground_t <= config_.max_range)
    {
      if (ground_t < config_.min_range)
      {
        continue;
      }
      best = ground_t;
      reflectivity = config_.ground_reflectivity;
    }
    else
    {
      continue;
    }
    if (hit >= 0 && boxes[hit].labelled)
    {
      ++out.visible_rays[hit];
    }
    // Drop-out and noise draws come in a fixed order per ray, so results do not depend on
    // which rays hit.
    const double u = rng.uniform();
    const double noise = rng.normal(0.0, config_.range_noise);
    const double drop = config_.dropout * (1.0 + 2.0 * best / config_.max_range);
    if (u < drop)
    {
      continue;
    }
    const double range = std::max(config_.min_range, best + noise);
    const Eigen::Vector3d p = offset + dirs_[r] * range;
    out.cloud.points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
    double value = gain * std::pow(static_cast<double>(reflectivity), config_.intensity_gamma) *
                   std::exp(rng.normal(0.0, config_.intensity_log_sigma));
    value = std::clamp(value, 0.0, config_.intensity_max);
    if (config_.integer_intensity)
    {
      value = std::round(value);
    }
    out.cloud.intensity.push_back(static_cast<float>(value));
    if (with_time)
    {
      out.cloud.timestamp.push_back(time_center_s + (time_fraction_[r] - 0.5) * config_.sweep_duration);
    }
    if (hit >= 0)
    {
      ++out.returns[hit];
    }
  }
  return out;
}

}  // namespace sim
}  // namespace dh_vlm
