// Crop -> voxel grid -> ground filter -> Euclidean clusters -> rectangle + size class
// (lidar_detector.h). PCL is used here only, never in a header.
#include "dh_vlm/perception/lidar_detector.h"

#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include <chrono>
#include <cmath>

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

std::vector<Detection> LidarDetector::detect(const data::PointCloud& cloud, DetectorStats* stats_out) const
{
  const Clock::time_point t0 = Clock::now();
  DetectorStats stats;
  stats.input_points = static_cast<int>(cloud.points.size());
  const RegionOfInterest& roi = config_.roi;
  pcl::PointCloud<pcl::PointXYZ>::Ptr cropped(new pcl::PointCloud<pcl::PointXYZ>);
  cropped->reserve(cloud.points.size());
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
    cropped->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  stats.roi_points = static_cast<int>(cropped->size());
  const Clock::time_point t_crop = Clock::now();
  stats.crop_ms = msBetween(t0, t_crop);
  std::vector<Detection> detections;
  if (cropped->empty())
  {
    stats.total_ms = msBetween(t0, Clock::now());
    if (stats_out)
    {
      *stats_out = stats;
    }
    return detections;
  }

  pcl::PointCloud<pcl::PointXYZ>::Ptr voxels(new pcl::PointCloud<pcl::PointXYZ>);
  if (config_.voxel_size > 0.0)
  {
    pcl::VoxelGrid<pcl::PointXYZ> grid;
    grid.setInputCloud(cropped);
    const float leaf = static_cast<float>(config_.voxel_size);
    grid.setLeafSize(leaf, leaf, leaf);
    grid.filter(*voxels);
  }
  else
  {
    voxels = cropped;
  }
  stats.voxel_points = static_cast<int>(voxels->size());
  const Clock::time_point t_voxel = Clock::now();
  stats.voxel_ms = msBetween(t_crop, t_voxel);

  std::vector<Eigen::Vector3f> pts;
  pts.reserve(voxels->size());
  for (const pcl::PointXYZ& p : *voxels)
  {
    pts.emplace_back(p.x, p.y, p.z);
  }
  GroundModel ground;
  const std::vector<std::uint8_t> is_ground = ground_filter_.segment(pts, &ground);
  pcl::PointCloud<pcl::PointXYZ>::Ptr objects(new pcl::PointCloud<pcl::PointXYZ>);
  objects->reserve(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    if (is_ground[i])
    {
      ++stats.ground_points;
    }
    else
    {
      objects->push_back((*voxels)[i]);
    }
  }

  const Clock::time_point t_ground = Clock::now();
  stats.ground_ms = msBetween(t_voxel, t_ground);

  std::vector<pcl::PointIndices> clusters;
  if (!objects->empty())
  {
    pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
    tree->setInputCloud(objects);
    pcl::EuclideanClusterExtraction<pcl::PointXYZ> extraction;
    extraction.setClusterTolerance(config_.cluster_tolerance);
    extraction.setMinClusterSize(config_.min_cluster_points);
    extraction.setMaxClusterSize(config_.max_cluster_points);
    extraction.setSearchMethod(tree);
    extraction.setInputCloud(objects);
    extraction.extract(clusters);
  }
  stats.clusters = static_cast<int>(clusters.size());
  const Clock::time_point t_cluster = Clock::now();
  stats.cluster_ms = msBetween(t_ground, t_cluster);

  std::vector<Eigen::Vector3f> members;
  for (const pcl::PointIndices& cluster : clusters)
  {
    members.clear();
    Eigen::Vector2d centre = Eigen::Vector2d::Zero();
    for (const int i : cluster.indices)
    {
      const pcl::PointXYZ& p = (*objects)[i];
      members.emplace_back(p.x, p.y, p.z);
      centre += Eigen::Vector2d(p.x, p.y);
    }
    centre /= static_cast<double>(members.size());
    Detection d;
    d.box = fitRectangle(members, ground.heightAt(centre.x(), centre.y()), config_.fit);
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
