// Crop -> voxel grid -> ground filter -> Euclidean clusters -> rectangle + size class
// (lidar_detector.h). The voxel grid and the clustering are this package's (clustering.h):
// PCL's VoxelGrid and kd-tree clustering took ~80 % of a sweep.
#include "dh_vlm/perception/lidar_detector.h"

#include "dh_vlm/perception/clustering.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
using Clock = std::chrono::steady_clock;
double msBetween(Clock::time_point a, Clock::time_point b)
{
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

LidarDetector::LidarDetector(const DetectorConfig& config) : config_(config), ground_filter_(config.ground) {}

std::vector<Detection> LidarDetector::detect(const data::PointCloud& cloud, DetectorStats* stats_out,
                                             const BackgroundModel* background) const
{
  const Clock::time_point t0 = Clock::now();
  DetectorStats stats;
  stats.input_points = static_cast<int>(cloud.points.size());
  const RegionOfInterest& roi = config_.roi;
  std::vector<Eigen::Vector3f> cropped;
  cropped.reserve(cloud.points.size());
  for (const Eigen::Vector3f& p : cloud.points)
  {
    if (!p.allFinite())
    {
      ++stats.non_finite_points;
      continue;
    }
    if (p.x() < roi.x_min || p.x() > roi.x_max || p.y() < roi.y_min || p.y() > roi.y_max || p.z() < roi.z_min ||
        p.z() > roi.z_max)
    {
      continue;
    }
    if (p.x() > roi.exclude_x_min && p.x() < roi.exclude_x_max && p.y() > roi.exclude_y_min &&
        p.y() < roi.exclude_y_max)
    {
      continue;
    }
    cropped.push_back(p);
  }
  stats.roi_points = static_cast<int>(cropped.size());
  const Clock::time_point t_crop = Clock::now();
  stats.crop_ms = msBetween(t0, t_crop);
  std::vector<Detection> detections;
  if (cropped.empty())
  {
    stats.total_ms = msBetween(t0, Clock::now());
    if (stats_out)
    {
      *stats_out = stats;
    }
    return detections;
  }

  const std::vector<Eigen::Vector3f> pts = voxelDownsample(cropped, config_.voxel_size);
  stats.voxel_points = static_cast<int>(pts.size());
  const Clock::time_point t_voxel = Clock::now();
  stats.voxel_ms = msBetween(t_crop, t_voxel);

  GroundModel ground;
  const std::vector<std::uint8_t> is_ground = ground_filter_.segment(pts, &ground);
  std::vector<Eigen::Vector3f> objects;
  objects.reserve(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    if (is_ground[i])
    {
      ++stats.ground_points;
    }
    else
    {
      objects.push_back(pts[i]);
    }
  }

  Clock::time_point t_ground = Clock::now();
  stats.ground_ms = msBetween(t_voxel, t_ground);
  if (background)
  {
    const std::size_t before = objects.size();
    objects.erase(std::remove_if(objects.begin(), objects.end(),
                                 [background](const Eigen::Vector3f& p) { return background->isBackground(p); }),
                  objects.end());
    stats.background_points = static_cast<int>(before - objects.size());
    const Clock::time_point t_background = Clock::now();
    stats.background_ms = msBetween(t_ground, t_background);
    t_ground = t_background;
  }

  ClusteringConfig cc;
  cc.tolerance = config_.cluster_tolerance;
  cc.tolerance_per_metre = config_.cluster_tolerance_per_metre;
  cc.min_points = config_.min_cluster_points;
  cc.max_points = config_.max_cluster_points;
  const std::vector<std::vector<int>> clusters = euclideanClusters(objects, cc);
  stats.clusters = static_cast<int>(clusters.size());
  const Clock::time_point t_cluster = Clock::now();
  stats.cluster_ms = msBetween(t_ground, t_cluster);

  std::vector<Eigen::Vector3f> members;
  for (const std::vector<int>& cluster : clusters)
  {
    members.clear();
    Eigen::Vector2d centre = Eigen::Vector2d::Zero();
    float zmin = std::numeric_limits<float>::infinity(), zmax = -zmin;
    for (const int i : cluster)
    {
      const Eigen::Vector3f& p = objects[i];
      members.push_back(p);
      centre += p.head<2>().cast<double>();
      zmin = std::min(zmin, p.z());
      zmax = std::max(zmax, p.z());
    }
    centre /= static_cast<double>(members.size());
    const double ground_z = ground.heightAt(centre.x(), centre.y());
    // Before the (costlier) box fit: tree crowns, signs and overhangs float above the road,
    // facades and poles rise higher than any vehicle.
    if (zmin - ground_z > config_.max_floating_gap)
    {
      ++stats.floating_clusters;
      continue;
    }
    if (zmax - zmin > config_.max_object_height)
    {
      ++stats.tall_clusters;
      continue;
    }
    Detection d;
    // The box bottom goes down to the lower of the ray's ground and the fitted plane: far
    // from the sensor the scan takes the lowest points of a vehicle for ground (ground rings
    // lie metres apart there), which would cut the box short.
    d.box = fitRectangle(members, std::min(ground_z, ground.planeHeightAt(centre.x(), centre.y())), config_.fit);
    d.num_points = static_cast<int>(members.size());
    const double bottom = d.box.center.z() - d.box.h / 2;
    double sum = 0.0, sum2 = 0.0;
    for (const Eigen::Vector3f& p : members)
    {
      const double hz = p.z() - bottom;
      sum += hz;
      sum2 += hz * hz;
    }
    d.height_mean = sum / members.size();
    d.height_std = std::sqrt(std::max(0.0, sum2 / members.size() - d.height_mean * d.height_mean));
    if (!classifyBySize(d, config_.classes))
    {
      ++stats.rejected_clusters;
      continue;
    }
    if (config_.complete_vehicle_boxes)
    {
      completeVehicleBox(d, config_.classes);
    }
    detections.push_back(d);
  }
  stats.detections = static_cast<int>(detections.size());
  const Clock::time_point t_end = Clock::now();
  stats.fit_ms = msBetween(t_cluster, t_end);
  stats.total_ms = msBetween(t0, t_end);
  if (stats_out)
  {
    *stats_out = stats;
  }
  return detections;
}

}  // namespace perception
}  // namespace dh_vlm
