// Analytic LiDAR ray casting with an azimuth-binned broad phase.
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
  for (int i = 0; i < 32; ++i)
  {
    c.elevations.push_back(deg(-25.0 + 40.0 * i / 31.0));
  }
  c.azimuth_min = -M_PI;
  c.azimuth_max = M_PI;
  c.columns = 1800;
  c.max_range = 100.0;
  return c;
}

LidarConfig infrastructureLidarConfig()
{
  LidarConfig c;
  for (int i = 0; i < 80; ++i)
  {
    c.elevations.push_back(deg(-20.0 + 30.0 * i / 79.0));
  }
  c.azimuth_min = deg(-50.0);
  c.azimuth_max = deg(50.0);
  c.columns = 500;
  c.pitch_down = deg(12.0);
  c.max_range = 100.0;
  c.dropout = 0.015;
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
  return true;
}

ScanResult LidarSimulator::scan(const Eigen::Isometry3d& sensor_to_world, const std::vector<RayBox>& boxes, Rng& rng,
                                bool with_time, double time_center_s) const
{
  ScanResult out;
  out.returns.assign(boxes.size(), 0);
  out.visible_rays.assign(boxes.size(), 0);
  out.potential_rays.assign(boxes.size(), 0);
  const Eigen::Matrix3d R = sensor_to_world.rotation();
  const Eigen::Vector3d origin = sensor_to_world.translation();
  const Eigen::Isometry3d world_to_sensor = sensor_to_world.inverse();

  // Broad phase: the azimuth interval (output frame) each box covers, spread over bins.
  std::vector<std::vector<int>> bins(kBins);
  for (std::size_t b = 0; b < boxes.size(); ++b)
  {
    const auto corners = data::boxCorners(boxes[b].box);
    const Eigen::Vector3d centre = world_to_sensor * boxes[b].box.center;
    const double range = centre.head<2>().norm();
    if (range - 0.5 * std::hypot(boxes[b].box.l, boxes[b].box.w) > config_.max_range)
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

  out.cloud.points.reserve(dirs_.size() / 2);
  out.cloud.intensity.reserve(dirs_.size() / 2);
  if (with_time)
  {
    out.cloud.timestamp.reserve(dirs_.size() / 2);
  }
  out.rays = static_cast<int>(dirs_.size());
  for (std::size_t r = 0; r < dirs_.size(); ++r)
  {
    const Eigen::Vector3d d = R * dirs_[r];
    double best = config_.max_range;
    int hit = -1;
    for (int b : bins[bin_[r]])
    {
      double t = 0.0;
      if (intersectBox(origin, d, boxes[b].box, t) && t >= config_.min_range && t <= config_.max_range)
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
    float intensity = 0.0f;
    if (hit >= 0)
    {
      intensity = boxes[hit].intensity;
    }
    else if (d.z() < -1e-9)
    {
      const double t = -origin.z() / d.z();
      if (t < config_.min_range || t > config_.max_range)
      {
        continue;
      }
      best = t;
      intensity = 12.0f;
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
    const Eigen::Vector3d p = dirs_[r] * range;
    out.cloud.points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
    const double jitter = rng.normal(0.0, 4.0);
    out.cloud.intensity.push_back(static_cast<float>(std::clamp(std::round(intensity + jitter), 0.0, 255.0)));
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
