// Crop -> voxel grid -> ground filter -> Euclidean clusters -> rectangle + features -> learned
// class and score, or the size rule (lidar_detector.h). The voxel grid and the clustering are this package's
// (clustering.h): PCL's VoxelGrid and kd-tree clustering took ~80 % of a sweep.
#include "dh_vlm/perception/lidar_detector.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/perception/clustering.h"

#include <algorithm>
#include <cctype>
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

bool isVehicle(data::ObjectClass cls)
{
  const ClassGroup g = classGroup(cls);
  return g == ClassGroup::kVehicle || g == ClassGroup::kLargeVehicle;
}

// True when `p` (BEV) lies in `box` grown by `margin` on each side.
bool insideBev(const Eigen::Vector2d& p, const data::Box3d& box, double margin)
{
  const Eigen::Vector2d d = p - box.center.head<2>();
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  return std::abs(c * d.x() + s * d.y()) <= box.l / 2 + margin &&
         std::abs(-s * d.x() + c * d.y()) <= box.w / 2 + margin;
}

// Drops vehicle detections that are fragments of a better-scored one (DetectorConfig).
int suppressDuplicateVehicles(std::vector<Detection>& detections, double margin)
{
  std::vector<std::size_t> order(detections.size());
  for (std::size_t i = 0; i < order.size(); ++i)
  {
    order[i] = i;
  }
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return detections[a].score > detections[b].score; });
  std::vector<std::uint8_t> keep(detections.size(), 1);
  std::vector<std::size_t> kept_vehicles;
  for (const std::size_t i : order)
  {
    const Detection& d = detections[i];
    if (!isVehicle(d.cls))
    {
      continue;
    }
    for (const std::size_t k : kept_vehicles)
    {
      const Detection& better = detections[k];
      // Only within a group: a queue merged into one "bus" cluster must not hide its cars.
      if (classGroup(better.cls) == classGroup(d.cls) && (insideBev(d.box.center.head<2>(), better.box, margin) ||
                                                          insideBev(better.box.center.head<2>(), d.box, margin)))
      {
        keep[i] = 0;
        break;
      }
    }
    if (keep[i])
    {
      kept_vehicles.push_back(i);
    }
  }
  std::vector<Detection> out;
  out.reserve(detections.size());
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    if (keep[i])
    {
      out.push_back(detections[i]);
    }
  }
  const int dropped = static_cast<int>(detections.size() - out.size());
  detections = std::move(out);
  return dropped;
}

}  // namespace

ClusterClassifierKind parseClusterClassifierKind(const std::string& text, const std::string& field)
{
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (lower == "model")
  {
    return ClusterClassifierKind::kModel;
  }
  if (lower == "size_rules")
  {
    return ClusterClassifierKind::kSizeRules;
  }
  throw Error("", field, "expected 'model' or 'size_rules', got '" + text + "'");
}

const char* clusterClassifierKindName(ClusterClassifierKind kind)
{
  return kind == ClusterClassifierKind::kModel ? "model" : "size_rules";
}

LidarDetector::LidarDetector(const DetectorConfig& config) : LidarDetector(config, nullptr) {}

LidarDetector::LidarDetector(const DetectorConfig& config, std::shared_ptr<const ClusterClassifier> model)
    : config_(config), ground_filter_(config.ground), model_(std::move(model))
{
  if (config_.classifier != ClusterClassifierKind::kModel)
  {
    model_.reset();
    return;
  }
  if (!model_)
  {
    const std::string file = config_.classifier_file.empty()
                                 ? findPackagePath(kDefaultClusterClassifierFile, "DH_VLM_MODELS_DIR")
                                 : config_.classifier_file;
    model_ = std::make_shared<const ClusterClassifier>(ClusterClassifier::load(file));
  }
  if (model_->empty())
  {
    throw Error(config_.classifier_file, "trees", "the cluster classifier has no tree");
  }
}

std::vector<Detection> LidarDetector::detect(const data::PointCloud& cloud, DetectorStats* stats,
                                             const BackgroundModel* background) const
{
  std::vector<Detection> detections;
  run(cloud, true, &detections, nullptr, stats, background);
  return detections;
}

std::vector<ClusterCandidate> LidarDetector::candidates(const data::PointCloud& cloud, DetectorStats* stats,
                                                       const BackgroundModel* background) const
{
  std::vector<ClusterCandidate> out;
  run(cloud, false, nullptr, &out, stats, background);
  return out;
}

void LidarDetector::run(const data::PointCloud& cloud, bool classify, std::vector<Detection>* detections_out,
                        std::vector<ClusterCandidate>* candidates_out, DetectorStats* stats_out,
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
    if (detections_out)
    {
      detections_out->clear();
    }
    if (candidates_out)
    {
      candidates_out->clear();
    }
    return;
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

  // The sensor's height above the ground under it: tells the roof LiDAR from the pole's.
  const double sensor_height = -ground.planeHeightAt(0.0, 0.0);
  std::vector<ClusterCandidate> candidates;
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
    const double bottom_z = std::min(ground_z, ground.planeHeightAt(centre.x(), centre.y()));
    d.box = fitRectangle(members, bottom_z, config_.fit);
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
    const bool use_model = config_.classifier == ClusterClassifierKind::kModel;
    ClusterFeatureVector features{};
    if (use_model || !classify)
    {
      features = clusterFeatures(members, d.box, bottom_z, sensor_height);
    }
    if (!classify)
    {
      candidates.push_back({d, features, members});
      continue;
    }
    if (use_model)
    {
      model_->classify(d, features);
      if (!(d.score >= config_.min_detection_score))
      {
        ++stats.rejected_clusters;
        continue;
      }
    }
    else if (!classifyBySize(d, config_.classes))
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
  if (classify && config_.classifier == ClusterClassifierKind::kModel && config_.duplicate_margin >= 0.0)
  {
    stats.duplicate_detections = suppressDuplicateVehicles(detections, config_.duplicate_margin);
  }
  stats.detections = static_cast<int>(classify ? detections.size() : candidates.size());
  const Clock::time_point t_end = Clock::now();
  stats.fit_ms = msBetween(t_cluster, t_end);
  stats.total_ms = msBetween(t0, t_end);
  if (stats_out)
  {
    *stats_out = stats;
  }
  if (detections_out)
  {
    *detections_out = std::move(detections);
  }
  if (candidates_out)
  {
    *candidates_out = std::move(candidates);
  }
}

}  // namespace perception
}  // namespace dh_vlm
